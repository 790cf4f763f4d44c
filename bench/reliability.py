"""Crash recovery live: every module killed (``kill -9``) in turn during one contour-following run.

All six modules run as processes under ``restart: on-failure``; the run never closes its contour, so it
lasts as long as the kills take. For each kill:

- announce: from the kill to the module announced alive again (its liveliness token back);
- recovery: from the kill to the next step completing through the restarted module: active perception's
  next decision on a tap commanded after the module came back (for the controller: its next step control);
  ``after announce`` is the part of it after the announcement, the part the restored state and the
  controller's recovery decide (the announcement itself is mostly the process's start-up: Python, imports,
  the Zenoh session; it grows with the machine's load, printed with the table).

Over the whole run, from the recording and the results: commands executed twice (a command id the robot
reported tapped twice, or the world tapped twice for one id, or ids out of order), and steps lost (a step
missing from the controller's trace, or decided by active perception but not in the trace). Commands that
were in flight at a kill and asked again by the recovery are counted too, for information.

Targets: recovery median under 2 s per module; zero commands duplicated, zero steps lost.
Results: ``bench/results/reliability.json``.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.architecture import REPO, Launched, _client_node, _free_port
from modules.messages import Decision, MoveCommand, StepControl
from tactile_mw.discovery import NodeWatcher
from tactile_mw.launcher import load_application
from tactile_mw.ports import Fifo
from tactile_mw.recording import read_messages

RESULTS = REPO / "bench" / "results" / "reliability.json"
APP = REPO / "configs" / "contour_following.yaml"
MODULES = list(load_application(APP).modules)  # killed in the application's order
KILLS_PER_MODULE = 2  # 12 kills in one run
RECOVERY_TARGET_S = 2.0
WAIT_S = 30.0
#: Extra kill targets beside the modules: name -> how to find its pid in the launcher's log. The launcher
#: restarts its router; its recovery is measured like a module's, from the kill to the next step, with no
#: announcement to wait for.
EXTRA_TARGETS: dict[str, Callable[[str], int | None]] = {}


class RecordedLaunch(Launched):
    """The demo application with every port recorded (``--record``); stopped by PID like :class:`Launched`."""

    def __init__(self, work: Path, endpoint: str, namespace: str, recording: Path, sets: list[str]) -> None:
        app = APP
        args = [f"router.listen=[{endpoint}]", f"network.namespace={namespace}", *sets]
        command = [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(app), "--out", str(work)]
        command += [*(a for item in args for a in ("--set", item)), "--record", str(recording)]
        self.log = (work / "launch.log").open("w")
        self.proc = subprocess.Popen(
            command,
            cwd=REPO,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )


def _module_pid(log: str, name: str) -> int | None:
    found = re.findall(rf"\b{name} alive \(pid (\d+)\)", log)
    return int(found[-1]) if found else None


def _router_pid(log: str) -> int | None:
    found = re.findall(r"router started on .* \(pid (\d+)\)", log)
    return int(found[-1]) if found else None


EXTRA_TARGETS["router"] = _router_pid


@dataclass
class Watch:
    """What the bench sees of the run from outside, stamped on arrival (monotonic)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    cond: threading.Condition = field(init=False)
    decisions: list[tuple[float, Decision]] = field(default_factory=list)
    controls: list[tuple[float, StepControl]] = field(default_factory=list)
    commands: list[tuple[float, int]] = field(default_factory=list)
    announced: list[tuple[float, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.cond = threading.Condition(self.lock)

    def add(self, where: list[Any], item: Any) -> None:
        with self.cond:
            where.append((time.monotonic(), item))
            self.cond.notify_all()

    def wait_for(self, predicate: Callable[[], Any], timeout: float) -> Any:
        with self.cond:
            return self.cond.wait_for(predicate, timeout=timeout)


def _kill_and_measure(app: Launched, log_path: Path, watch: Watch, target: str) -> dict[str, Any]:
    # Steady state first: the loop turned over since the last recovery.
    with watch.lock:
        seen = len(watch.decisions)
    watch.wait_for(lambda: len(watch.decisions) >= seen + 3, WAIT_S)
    log = log_path.read_text()
    pid = EXTRA_TARGETS[target](log) if target in EXTRA_TARGETS else _module_pid(log, target)
    if pid is None:
        return {"target": target, "error": "no pid in the launcher's log"}
    killed = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    back: float | None = killed
    if target not in EXTRA_TARGETS:
        found = watch.wait_for(
            lambda: next((t for t, name in watch.announced if name == target and t > killed), None), WAIT_S
        )
        back = found
    if back is None:
        return {"target": target, "pid": pid, "error": f"not announced again within {WAIT_S:g} s"}
    with watch.lock:
        last_commanded = max((cid for t, cid in watch.commands if t <= back), default=0)

    def next_step() -> float | None:
        if target == "controller":
            return next((t for t, _ in watch.controls if t > back), None)
        return next((t for t, d in watch.decisions if t > back and d.command_id > last_commanded), None)

    done = watch.wait_for(next_step, WAIT_S)
    return {
        "target": target,
        "pid": pid,
        "announce_s": round(back - killed, 3),
        "recovery_s": round(done - killed, 3) if done is not None else None,
    }


def _audit(recording: Path, results: dict[str, Any]) -> dict[str, Any]:
    records = list(read_messages(recording))
    tapped = [
        r.frame.fields["command_id"]
        for r in records
        if r.port == "/motor_command/state" and r.frame.fields["status"] == "tapped"
    ]
    skins = Counter(r.frame.fields["command_id"] for r in records if r.port == "/sim_world/skin")
    commanded = {r.frame.fields["command_id"] for r in records if r.port == "/action_generation/moves"}
    decided = {
        r.frame.fields["step"]
        for r in records
        if r.port == "/active_perception/decision" and r.frame.fields["kind"] == "decided"
    }
    steps = [s["step"] for s in results["steps"]]
    last = max(steps, default=-1)
    tapped_twice = sum(n - 1 for n in Counter(tapped).values() if n > 1)
    return {
        "commands_executed": len(tapped),
        "duplicated": {
            "tapped_twice": tapped_twice,
            "world_tapped_twice": sum(n - 1 for n in skins.values() if n > 1),
            "out_of_order": sum(1 for a, b in itertools.pairwise(tapped) if b <= a),
            "steps_recorded_twice": len(steps) - len(set(steps)),
        },
        "lost": {
            "gaps_in_trace": len(results.get("gaps", [])),
            "decided_not_in_trace": len({s for s in decided if s < last} - set(steps)),
        },
        "commands_asked_again": len(commanded - set(tapped)),
        "steps": len(steps),
    }


def measure(work: Path, kills_per_module: int = KILLS_PER_MODULE) -> dict[str, Any]:
    endpoint, namespace = f"tcp/127.0.0.1:{_free_port()}", f"rel{uuid.uuid4().hex[:6]}"
    recording = work / "run.mcap"
    targets = [*MODULES, *EXTRA_TARGETS]
    sets = [f"modules.{m}.restart=on-failure" for m in MODULES]
    sets += [f"modules.{m}.max_restarts={kills_per_module + 1}" for m in MODULES]
    sets += [
        "modules.motor_command.config.backend={id: sim, params: {tap_duration_s: 0.05}}",
        "modules.controller.config.min_path_mm=1000000",  # never closes: the run lasts the kills
        "params.max_steps=100000",
    ]
    app = RecordedLaunch(work, endpoint, namespace, recording, sets)
    kills: list[dict[str, Any]] = []
    watch = Watch()
    try:
        with _client_node(endpoint, namespace, "_bench_reliability") as node:

            def on_change(name: str, alive: bool) -> None:
                if alive:
                    watch.add(watch.announced, name)

            watcher = NodeWatcher(node.session, namespace, on_change)
            node.subscriber(
                "/active_perception/decision",
                Decision,
                Fifo(4096),
                callback=lambda d: watch.add(watch.decisions, d),
            )
            node.subscriber(
                "/controller/control",
                StepControl,
                Fifo(4096),
                callback=lambda c: watch.add(watch.controls, c),
            )
            node.subscriber(
                "/action_generation/moves",
                MoveCommand,
                Fifo(4096),
                callback=lambda m: watch.add(watch.commands, m.command_id),
            )
            try:
                if not watch.wait_for(lambda: len(watch.controls) >= 1, 90):
                    raise RuntimeError("the experiment did not start; see " + str(work / "launch.log"))
                for _, target in itertools.product(range(kills_per_module), targets):
                    kills.append(_kill_and_measure(app, work / "launch.log", watch, target))
                    print(f"  killed {target}: {kills[-1]}", flush=True)
            finally:
                watcher.close()
    finally:
        app.stop()  # SIGINT: the controller writes what it has, marked incomplete
    results = json.loads((work / "results.json").read_text())
    return {
        "kills": kills,
        "audit": _audit(recording, results),
        "results_restarts": results.get("restarts"),
        "load_average": os.getloadavg(),
    }


def _median(values: list[float]) -> float | None:
    return round(statistics.median(values), 3) if values else None


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="tmw-bench-") as tmp:
        run = measure(Path(tmp))
    rows: dict[str, dict[str, Any]] = {}
    for kill in run["kills"]:
        row = rows.setdefault(
            kill["target"],
            {"kills": 0, "announce_s": [], "recovery_s": [], "after_announce_s": [], "failed": 0},
        )
        row["kills"] += 1
        if kill.get("recovery_s") is None:
            row["failed"] += 1
            continue
        row["announce_s"].append(kill["announce_s"])
        row["recovery_s"].append(kill["recovery_s"])
        row["after_announce_s"].append(round(kill["recovery_s"] - kill["announce_s"], 3))
    audit = run["audit"]
    duplicated = sum(audit["duplicated"].values())
    lost = sum(audit["lost"].values())
    load = run["load_average"]
    print("crash recovery: kill -9 of each module in turn, one contour-following run, restart: on-failure")
    print(f"  machine load average over the run: {load[0]:.1f} (1 min), {os.cpu_count()} cores")
    header = (
        f"{'killed':<18} {'kills':>5} {'announce':>10} {'after announce':>15} {'recovery':>10} {'max':>7}"
    )
    print(f"  {header}  target (medians)")
    for target, row in rows.items():
        median = _median(row["recovery_s"])
        met = median is not None and median < RECOVERY_TARGET_S and not row["failed"]
        row.update(
            announce_median_s=_median(row["announce_s"]),
            after_announce_median_s=_median(row["after_announce_s"]),
            recovery_median_s=median,
            target_met=met,
        )
        worst = max(row["recovery_s"], default=None)
        print(
            f"  {target:<18} {row['kills']:>5} {row['announce_median_s']!s:>8} s "
            f"{row['after_announce_median_s']!s:>13} s {median!s:>8} s {worst!s:>5} s"
            f"  < {RECOVERY_TARGET_S:g} s {'met' if met else 'MISSED'}"
            + (f" ({row['failed']} not recovered)" if row["failed"] else "")
        )
    print(
        f"  across {len(run['kills'])} kills, {audit['commands_executed']} commands, {audit['steps']} steps: "
        f"duplicated {duplicated} (target 0) {'met' if duplicated == 0 else 'MISSED'}, "
        f"lost {lost} (target 0) {'met' if lost == 0 else 'MISSED'}; "
        f"{audit['commands_asked_again']} commands in flight at a kill, asked again"
    )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "recovery_target_s": RECOVERY_TARGET_S,
                "load_average_1min": round(run["load_average"][0], 2),
                "rows": rows,
                "audit": audit,
                "duplicated": duplicated,
                "lost": lost,
                "kills": run["kills"],
                "restarts_in_results": run["results_restarts"],
            },
            indent=2,
        )
        + "\n"
    )
    print(f"  results: {RESULTS.relative_to(REPO)}")


if __name__ == "__main__":
    main()
