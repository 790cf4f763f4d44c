"""Many experiments at once over three hosts: contour following, each launch through the hosts' daemons.

Three network namespaces stand in for machines (``tests/network/lab.py``): the hub router and a daemon on
A, daemons on B and C. From C, N ``tmw launch`` of ``contour_following.yaml`` start at the same instant,
each with its own seed, its modules spread over A, B and C (the placement of ``tests/network/apps.py``),
its own namespace on the shared hub; nothing is configured by hand. Measured:

- completed: every run wrote its results; equal: its steps (decisions, taps, poses) are those of the same
  seed run alone on one host (loopback, one after the other, before); both with the controller's
  ``stall_s`` at 60 s (see ``STALL_S``); a run that differs has its first differing step in the results;
- lost: on every command port whose publishers are all still alive at the end (decisions to action
  generation, motor state to tactile sensor, taps to active perception, and moves to motor command, of
  which action generation's are counted), samples published and not received, plus any dropped or
  rejected on every input of every module (target 0);
- idle CPU: once every controller has finished, the other modules of every launch stay up, idle; their
  CPU over a window, per module, in % of one core (target under 5 %); the daemons' and launchers' too;
- wall time of the N at once against the sum of the N alone (a ratio; the machine has 2 cores).

``python -m bench scale`` runs 3 experiments (quick); ``python -m bench.scale --full`` (or
``TMW_BENCH_SCALE=full``) runs 10. Needs root and ``ip`` (network namespaces): it says why it skips
otherwise. Results: ``bench/results/scale.json``.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from tactile_mw.launcher import free_endpoint
from tests.conftest import REPO
from tests.network.apps import APP, PLACEMENT3, lab_profiles, start_daemons, three_host_app
from tests.network.lab import Lab, NetnsUnavailable, netns_unavailable_reason

RESULTS = REPO / "bench" / "results" / "scale.json"
QUICK, FULL = 3, 10
STEPS = 6
IDLE_WINDOW_S = 10.0
IDLE_CPU_TARGET = 0.05
RUN_TIMEOUT_S = 900.0
#: The controller's end does not end the launch: the other modules stay up, idle, to be measured.
KEEP_MODULES = "modules.controller.ends_application=false"
#: Command ports checked end to end: (port, subscriber module, its input, publishers counted, all of them).
COMMAND_PORTS = [
    ("/active_perception/decision", "action_generation", "decisions", ["active_perception"], True),
    ("/motor_command/state", "tactile_sensor", "motor_state", ["motor_command"], True),
    ("/tactile_sensor/taps", "active_perception", "taps", ["tactile_sensor"], True),
    ("/motor_command/commands", "motor_command", "commands", ["action_generation"], False),  # + controller's
]


#: The controller takes a step with no progress for ``stall_s`` (5 s by default) for a lost message and
#: retries it, which changes the taps that follow. Sixty processes starting at once on two cores can starve a
#: first step that long (4-6 of 10 runs at the default, each with ``stalls_recovered: 1`` at step 0), so
#: solo and concurrent runs alike get a minute: the bench compares the middleware, not the recovery.
STALL_S = 60.0


def sets(seed: int) -> list[str]:
    return [
        f"params.seed={seed}",
        f"params.max_steps={STEPS}",
        f"modules.controller.config.stall_s={STALL_S}",
    ]


def solo_run(out: Path, seed: int) -> dict[str, Any]:
    """The experiment alone on this machine (loopback), on a router port and namespace of its own."""
    out.mkdir(parents=True)
    args = ["--out", str(out), "--set", f"router.listen=[{free_endpoint('tcp/127.0.0.1:0')}]"]
    args += ["--set", f"network.namespace=solo{seed}", *(a for s in sets(seed) for a in ("--set", s))]
    with (out / "launch.log").open("w") as log:
        subprocess.run(
            [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(APP), *args],
            cwd=REPO,
            stdout=log,
            stderr=subprocess.STDOUT,
            timeout=RUN_TIMEOUT_S,
            check=True,
        )
    results: dict[str, Any] = json.loads((out / "results.json").read_text())
    return results


def cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def resident_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def cpu_share(pids: list[int], window_s: float) -> dict[int, float]:
    """Each process's CPU over ``window_s``, as a fraction of one core (processes that ended are left out)."""
    before = {pid: cpu_seconds(pid) for pid in pids}
    time.sleep(window_s)  # a measurement window, not a synchronisation
    shares = {}
    for pid, start in before.items():
        end = cpu_seconds(pid)
        if start is not None and end is not None:
            shares[pid] = (end - start) / window_s
    return shares


def audit(statuses: dict[str, Any]) -> dict[str, int]:
    """Samples lost on the command ports of one launch, and dropped or rejected on any input."""
    lost = dropped = rejected = checked = 0
    for _port, subscriber, attr, publishers, complete in COMMAND_PORTS:
        inbound = statuses.get(subscriber, {}).get("ports", {}).get(attr)
        sent = [statuses.get(p, {}).get("ports", {}) for p in publishers]
        if inbound is None or any(not s for s in sent):
            lost += 1  # a module that should be up is not: counted as a loss
            continue
        published = sum(
            port["published"] for s in sent for port in s.values() if port["port"] == inbound["port"]
        )
        shortfall = published - inbound["received"]
        lost += max(0, shortfall) if not complete else abs(shortfall)
        checked += 1
    for status in statuses.values():
        for port in status.get("ports", {}).values():
            if port.get("direction") == "in":
                dropped += port["dropped"]
                rejected += sum(port["rejected"].values())
    return {"lost": lost, "dropped": dropped, "rejected": rejected, "ports_checked": checked}


def differences(results: dict[str, Any], reference: dict[str, Any]) -> dict[str, Any]:
    """Where a run parted from its solo run: its first differing step's fields, and its recoveries."""
    first: dict[str, Any] = {}
    for live, ref in zip(results["steps"], reference["steps"], strict=False):
        if live != ref:
            first = {k: [live.get(k), ref.get(k)] for k in sorted({*live, *ref}) if live.get(k) != ref.get(k)}
            first["step"] = ref.get("step")
            break
    keys = ("stalls_recovered", "outages", "gaps", "restarts", "reason")
    return {"first_step": first, "steps": len(results["steps"]), **{k: results.get(k) for k in keys}}


def measure(tmp: Path, runs: int, window_s: float) -> dict[str, Any]:
    seeds = list(range(1, runs + 1))
    solo: dict[int, dict[str, Any]] = {}
    solo_s: dict[int, float] = {}
    for seed in seeds:
        started = time.monotonic()
        solo[seed] = solo_run(tmp / "solo" / str(seed), seed)
        solo_s[seed] = time.monotonic() - started
        print(f"  solo run seed {seed}: {solo_s[seed]:.1f} s", flush=True)
    lab = Lab(tmp / "lab", ("A", "B", "C"))
    (tmp / "lab").mkdir()
    try:
        lab.make()
        network = lab_profiles(tmp / "lab")
        daemons = start_daemons(lab, network)
        app = three_host_app(tmp / "lab")
        outs = {seed: tmp / "runs" / str(seed) for seed in seeds}
        started = time.monotonic()
        launchers = {
            seed: lab.tmw(
                "C",
                "launch",
                str(app),
                "--out",
                str(outs[seed]),
                "--network",
                str(network),
                *(a for s in [*sets(seed), KEEP_MODULES] for a in ("--set", s)),
                log=f"launch-{seed}.log",
            )
            for seed in seeds
        }
        done: dict[int, float] = {}
        deadline = started + RUN_TIMEOUT_S
        while len(done) < runs and time.monotonic() < deadline:
            for seed in seeds:
                if seed not in done and (
                    (outs[seed] / "results.json").is_file() or launchers[seed].poll() is not None
                ):
                    done[seed] = time.monotonic() - started
            time.sleep(0.5)
        wall_s = time.monotonic() - started
        logs = {seed: lab.log(proc) for seed, proc in launchers.items()}
        namespaces = {
            seed: m.group(1) for seed, log in logs.items() if (m := re.search(r"namespace ([^\s,]+)", log))
        }
        probed = subprocess.run(
            [
                "ip",
                "netns",
                "exec",
                lab.netns["C"],
                sys.executable,
                "-m",
                "bench._scale_probe",
                str(network),
                *namespaces.values(),
            ],
            cwd=REPO,
            env=lab.env(),
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        statuses = json.loads(probed.stdout) if probed.returncode == 0 else {}
        alive = re.compile(r"alive on \w+ \(pid (\d+)\)")
        modules = {seed: [int(p) for p in alive.findall(log)] for seed, log in logs.items()}
        idle = [pid for seed in seeds for pid in modules[seed]]
        others = [p.pid for p in daemons.values()] + [p.pid for p in launchers.values()]
        shares = cpu_share(idle + others, window_s)
        memory = [mb for pid in idle if (mb := resident_mb(pid)) is not None]
        codes = {seed: lab.stop(proc, timeout=60) for seed, proc in launchers.items()}
    except NetnsUnavailable as exc:
        return {"skipped": f"network namespaces unavailable here: {exc}"}
    finally:
        lab.close()
    per_run = []
    for seed in seeds:
        results_file = outs[seed] / "results.json"
        results = json.loads(results_file.read_text()) if results_file.is_file() else None
        equal = results is not None and results["steps"] == solo[seed]["steps"]
        found: dict[str, Any] = audit(statuses.get(namespaces.get(seed, ""), {}))
        if results is not None and not equal:
            found["differences"] = differences(results, solo[seed])
        per_run.append(
            {
                "seed": seed,
                "completed": results is not None and results.get("reason") == f"step budget of {STEPS} spent",
                "equal_to_solo": equal,
                "exit_code": codes[seed],
                "seconds": round(done.get(seed, wall_s), 1),
                "solo_seconds": round(solo_s[seed], 1),
                **found,
            }
        )
    idle_shares = [shares[p] for p in idle if p in shares]
    daemon_shares = [shares[p.pid] for p in daemons.values() if p.pid in shares]
    launcher_shares = [shares[p.pid] for p in launchers.values() if p.pid in shares]
    return {
        "experiments": runs,
        "steps": STEPS,
        "hosts": 3,
        "placement": PLACEMENT3,
        "runs": per_run,
        "wall_s": round(max(done.values(), default=wall_s), 1),
        "solo_sum_s": round(sum(solo_s.values()), 1),
        "idle_window_s": window_s,
        "idle_modules": len(idle_shares),
        "idle_cpu_median": statistics.median(idle_shares) if idle_shares else None,
        "idle_cpu_max": max(idle_shares, default=None),
        "daemon_cpu_median": statistics.median(daemon_shares) if daemon_shares else None,
        "idle_module_rss_mb_median": round(statistics.median(memory), 1) if memory else None,
        "launcher_cpu_median": statistics.median(launcher_shares) if launcher_shares else None,
        "load_average": os.getloadavg(),
    }


def main(argv: list[str] | None = None) -> None:
    full = "--full" in (argv or []) or os.environ.get("TMW_BENCH_SCALE") == "full"
    reason = netns_unavailable_reason()
    if reason is not None:
        print(f"scale: skipped: {reason}")
        return
    runs = FULL if full else QUICK
    print(f"scale: {runs} contour-following experiments at once over 3 namespace hosts ({STEPS} steps each)")
    keep = os.environ.get("TMW_BENCH_SCALE_KEEP")  # a folder to keep the runs' files in, to read after
    with tempfile.TemporaryDirectory(prefix="tmw-bench-scale-") as tmp:
        found = measure(Path(keep) if keep else Path(tmp), runs, IDLE_WINDOW_S)
    if "skipped" in found:
        print(f"scale: skipped: {found['skipped']}")
        return
    rows = found["runs"]
    completed = sum(r["completed"] for r in rows)
    equal = sum(r["equal_to_solo"] for r in rows)
    lost = sum(r["lost"] + r["dropped"] + r["rejected"] for r in rows)
    idle = found["idle_cpu_median"]
    met = {
        "completed": completed == runs,
        "equal": equal == runs,
        "lost": lost == 0,
        "idle_cpu": idle is not None and (found["idle_cpu_max"] or 0) < IDLE_CPU_TARGET,
    }
    found["targets_met"] = met
    print(f"  {'seed':>4} {'done':>5} {'= solo':>6} {'exit':>4} {'s at once':>9} {'s alone':>7} {'lost':>4}")
    for r in rows:
        print(
            f"  {r['seed']:>4} {r['completed']!s:>5} {r['equal_to_solo']!s:>6} {r['exit_code']:>4} "
            f"{r['seconds']:>9} {r['solo_seconds']:>7} {r['lost'] + r['dropped'] + r['rejected']:>4}"
        )
    print(f"  completed {completed}/{runs} (target {runs}/{runs}) {_met(met['completed'])}")
    print(f"  equal to their solo runs {equal}/{runs} (target {runs}/{runs}) {_met(met['equal'])}")
    print(f"  samples lost on command ports, dropped or rejected: {lost} (target 0) {_met(met['lost'])}")
    print(
        f"  CPU per idle module over {found['idle_window_s']:g} s ({found['idle_modules']} modules): median "
        f"{_pct(idle)}, max {_pct(found['idle_cpu_max'])} of a core (target < {IDLE_CPU_TARGET:.0%}) "
        f"{_met(met['idle_cpu'])}; daemon {_pct(found['daemon_cpu_median'])}, "
        f"launcher {_pct(found['launcher_cpu_median'])}; resident memory per module (median) "
        f"{found['idle_module_rss_mb_median']} MB"
    )
    ratio = found["wall_s"] / found["solo_sum_s"] if found["solo_sum_s"] else None
    print(
        f"  {runs} at once took {found['wall_s']} s, {ratio:.2f} x the {found['solo_sum_s']} s of the "
        f"{runs} alone one after the other ({os.cpu_count()} cores; "
        f"load average {found['load_average'][0]:.1f})"
    )
    RESULTS.parent.mkdir(exist_ok=True)
    previous = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
    previous["full" if full else "quick"] = found  # the quick run keeps the last full figures beside it
    RESULTS.write_text(json.dumps(previous, indent=2, default=str))


def _met(held: bool) -> str:
    return "met" if held else "MISSED"


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.1%}"


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
