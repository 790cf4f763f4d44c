"""The sensorimotor loop live: per-tap latency, reflex latency, and the wall time of a full circle.

Every module runs as its own process (``tmw launch``), with simulated taps as fast as possible.

- tap -> command: from the world's publication of a tap (``/sim_world/skin``) to the publication of the
  motor command it causes (``/action_generation/moves``, the next command id), through tactile sensor,
  active perception, action generation (and the controller, for exploration steps);
- reflex -> motor: from tactile sensor's reflex to motor command's ``withdrawn`` state, with every tap
  made dangerous (``safety_limit`` below any contact);
- the wall time of following the whole circle, launch to results.

Stamps are the publishers' wall clocks on this one machine. Targets: tap -> command median <= 5 ms,
reflex -> motor median <= 2 ms. Results: ``bench/results/architecture.json``.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import yaml
import zenoh

from modules.messages import MotorState, MoveCommand, Reflex, SkinTap
from tactile_mw.discovery import NodeWatcher
from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo, Latest

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results" / "architecture.json"
TAP_TARGET_MS = 5.0
REFLEX_TARGET_MS = 2.0
REFLEX_TAPS = 200


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _quantiles(values: list[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "median_ms": None, "p99_ms": None}
    ordered = sorted(values)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return {"n": len(values), "median_ms": round(statistics.median(ordered), 3), "p99_ms": round(p99, 3)}


class Launched:
    """A ``tmw launch`` process, ended by PID in :meth:`stop`."""

    def __init__(self, app: Path, endpoint: str, namespace: str, out: Path, *sets: str) -> None:
        args = [
            "--set",
            f"router.listen=[{endpoint}]",
            "--set",
            f"network.namespace={namespace}",
            "--out",
            str(out),
        ]
        for item in sets:
            args += ["--set", item]
        self.log = (out / "launch.log").open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(app), *args],
            cwd=REPO,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()


def _client_node(endpoint: str, namespace: str, name: str) -> Node:
    deadline = time.monotonic() + 30
    while True:
        try:
            return Node(name, NetworkConfig(connect=[endpoint], namespace=namespace), announce=False)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)  # the launcher's router is still starting


def _flood(node: Node, index: int, stop: threading.Event, sent: list[int]) -> None:
    payload = encode(Tick(count=index, values=[float(index)] * 64))
    publisher = node.session.declare_publisher(
        node.key(f"/load/p{index}"), congestion_control=zenoh.CongestionControl.DROP
    )
    deadline = time.monotonic() + 300
    while not stop.is_set() and time.monotonic() < deadline:
        publisher.put(payload)
        sent[index] += 1
    publisher.undeclare()


def measure_circle(work: Path, flooders: int = 0) -> dict[str, Any]:
    """Run the demo application once, watching taps and commands from outside (beside a flood, if asked)."""
    endpoint, namespace = f"tcp/127.0.0.1:{_free_port()}", f"bench{uuid.uuid4().hex[:6]}"
    skins: dict[int, float] = {}
    moves: dict[int, tuple[float, str]] = {}
    lock = threading.Lock()
    started = time.monotonic()
    app = Launched(REPO / "configs" / "contour_following.yaml", endpoint, namespace, work)
    try:
        with _client_node(endpoint, namespace, "_bench_watch") as node:

            def on_skin(tap: SkinTap) -> None:
                with lock:
                    skins[tap.command_id] = tap.stamp

            def on_move(move: MoveCommand) -> None:
                with lock:
                    moves[move.command_id] = (move.stamp, move.purpose)

            node.subscriber("/sim_world/skin", SkinTap, Fifo(4096), callback=on_skin)
            node.subscriber("/action_generation/moves", MoveCommand, Fifo(4096), callback=on_move)
            stop = threading.Event()
            sent = [0] * flooders
            floods = [
                threading.Thread(target=_flood, args=(node, i, stop, sent), daemon=True)
                for i in range(flooders)
            ]
            for index, thread in enumerate(floods):
                node.subscriber(f"/load/p{index}", Tick, Latest(1))
                thread.start()
            try:
                code = app.wait(timeout=300)
            finally:
                stop.set()
                for thread in floods:
                    thread.join(timeout=10)
        wall_s = time.monotonic() - started
    finally:
        app.stop()
    results = json.loads((work / "results.json").read_text())
    local: list[float] = []
    explore: list[float] = []
    for command_id, tap_stamp in skins.items():
        caused = moves.get(command_id + 1)
        if caused is None:
            continue
        latency = (caused[0] - tap_stamp) * 1e3
        (explore if caused[1] == "explore" else local).append(latency)
    return {
        "exit_code": code,
        "completed": results["completed"],
        "reason": results["reason"],
        "taps": results["total_taps"],
        "steps": len(results["steps"]),
        "tap_to_command_all": _quantiles(local + explore),
        "tap_to_command_reposition": _quantiles(local),
        "tap_to_command_explore": _quantiles(explore),
        "flood_messages_sent": sum(sent),
        "circle_wall_s": round(wall_s, 2),
        "circle_experiment_s": results["duration_s"],
    }


REFLEX_APP = {
    "name": "reflex_bench",
    "network": {},
    "router": {},
    "external": ["bench"],  # the bench's driver node gives the motor commands
    "modules": {
        "sim_world": {"module": "sim_world", "config": {"object": {"kind": "line", "angle_deg": 0.0}}},
        "motor_command": {"module": "motor_command", "inputs": {"commands": "bench/commands"}},
        "tactile_sensor": {
            "module": "tactile_sensor",
            "config": {"contact_threshold": 0.0, "safety_limit": 0.5},
        },
    },
}


def measure_reflex(work: Path) -> dict[str, Any]:
    """Tap on the flat with a safety limit every contact exceeds; time reflex -> withdrawn."""
    endpoint, namespace = f"tcp/127.0.0.1:{_free_port()}", f"bench{uuid.uuid4().hex[:6]}"
    app_file = work / "reflex_bench.yaml"
    app_file.write_text(yaml.safe_dump(REFLEX_APP))
    reflexes: dict[int, float] = {}
    withdrawn: dict[int, float] = {}
    cond = threading.Condition()
    app = Launched(app_file, endpoint, namespace, work)
    try:
        with _client_node(endpoint, namespace, "_bench_driver") as node:

            def on_reflex(reflex: Reflex) -> None:
                with cond:
                    reflexes[reflex.command_id] = reflex.stamp

            def on_state(state: MotorState) -> None:
                if state.status == "withdrawn":
                    with cond:
                        withdrawn[state.command_id] = state.stamp
                        cond.notify_all()

            node.subscriber("/tactile_sensor/reflex", Reflex, Fifo(1024), callback=on_reflex)
            node.subscriber("/motor_command/state", MotorState, Fifo(4096), callback=on_state)
            commands = node.publisher("/bench/commands", MoveCommand)
            watcher = NodeWatcher(node.session, namespace)
            modules = set(REFLEX_APP["modules"])
            if not watcher.wait_for(lambda alive: modules <= alive, timeout=60):
                raise RuntimeError(f"the reflex application did not come up; see {work / 'launch.log'}")
            watcher.close()
            for command_id in range(1, REFLEX_TAPS + 1):
                commands.publish(MoveCommand(command_id=command_id, to_x_mm=-5.0, to_y_mm=0.0, tap=True))
                with cond:
                    cond.wait_for(lambda cid=command_id: cid in withdrawn, timeout=5.0)  # type: ignore[misc]
    finally:
        app.stop()
    latencies = [(withdrawn[c] - reflexes[c]) * 1e3 for c in withdrawn if c in reflexes]
    return {
        "reflex_to_motor": _quantiles(latencies),
        "reflexes_seen": len(reflexes),
        "withdrawals": len(withdrawn),
    }


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="tmw-bench-") as tmp:
        work = Path(tmp)
        (work / "circle").mkdir()
        (work / "reflex").mkdir()
        circle = measure_circle(work / "circle")
        (work / "loaded").mkdir()
        loaded = measure_circle(work / "loaded", flooders=10)
        reflex = measure_reflex(work / "reflex")
    tap = circle["tap_to_command_all"]
    ref = reflex["reflex_to_motor"]
    print("sensorimotor loop, every module a process, taps as fast as possible")
    print(f"  circle: {circle['reason']}; {circle['steps']} steps, {circle['taps']} taps")
    for label, key in (("all", "tap_to_command_all"), ("reposition/tap", "tap_to_command_reposition"),
                       ("explore (via controller)", "tap_to_command_explore")):  # fmt: skip
        q = circle[key]
        print(f"  tap -> command, {label:<24} median {q['median_ms']} ms  p99 {q['p99_ms']} ms  (n={q['n']})")
    q = loaded["tap_to_command_all"]
    ratio = q["median_ms"] / tap["median_ms"] if q["median_ms"] and tap["median_ms"] else None
    print(
        f"  beside 10 flooding publishers ({loaded['flood_messages_sent']} msgs): tap -> command median "
        f"{q['median_ms']} ms p99 {q['p99_ms']} ms; loaded/unloaded {ratio and round(ratio, 2)}; "
        f"{loaded['reason']}"
    )
    print(f"  reflex -> motor{'':<24} median {ref['median_ms']} ms  p99 {ref['p99_ms']} ms  (n={ref['n']})")
    print(
        f"  full circle: {circle['circle_wall_s']} s wall (launch to results), "
        f"{circle['circle_experiment_s']} s of experiment"
    )
    verdict = {
        "tap_to_command_median_ms": (tap["median_ms"], TAP_TARGET_MS),
        "reflex_to_motor_median_ms": (ref["median_ms"], REFLEX_TARGET_MS),
    }
    for name, (value, target) in verdict.items():
        met = value is not None and value <= target
        print(f"  {name}: {value} (target <= {target}) {'target met' if met else 'target missed'}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "circle": circle,
                "reflex": reflex,
                "targets_ms": {"tap": TAP_TARGET_MS, "reflex": REFLEX_TARGET_MS},
            },
            indent=2,
        )
    )
    print(f"  wrote {RESULTS.relative_to(REPO)}")


if __name__ == "__main__":
    main()
