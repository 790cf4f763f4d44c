"""A whole iCub hand's skin through one tactile sensor: latency, CPU, and the perception it feeds.

The hand's skin is 192 values per frame at 50 Hz (``/icub/skin/right_hand``, modules/hand.py). Rows:

- module: one ``tactile_sensor`` process (``layout: hand``, all five fingertips sliced for perception, the
  ``sim`` backend on a port this bench publishes) on a loopback router. The driver publishes, for each tap,
  the motor state that places it and a 192 x 100 hand tap, **one every 20 ms**: a whole 2 s hand tap at the
  skin's frame rate, 100 times the taps a real hand delivers (one per 2 s). Latency: from the driver
  publishing the hand tap to the driver receiving the sliced 60-row tap (two hops over the router). CPU:
  the module process's share of one core (``/proc/<pid>/stat``) over the flood, and at rest beforehand;
- frames: the yarp backend's own per-frame work for the whole hand, :class:`TapSegmenter` pushing 192-value
  frames (against a 12-taxel fingertip part), and its share of a core at 50 Hz;
- perception: one fused update (:class:`perception.fusion.FusedPerceiver`) of 1, 3 and 5 fingertips.

Targets: hand tap -> sliced tap median <= 5 ms; the module's CPU at 50 hand taps per second under half a
core, so at the real tap rate it is idle; a fused five-fingertip update <= 2 ms. Results:
``bench/results/hand.json``. Run alone: ``python -m bench hand``.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bench.architecture import Launched, _client_node, _free_port, _quantiles
from bench.hardware import cpu_seconds
from modules.hand import FINGERTIP_FIRST_ROW, HAND_TAXELS, assemble_hand
from modules.messages import MotorState, SkinTap, Tap
from modules.tactile_sensor.yarp_skin import TapSegmenter
from perception.defaults import load_default_datasets
from perception.fusion import FusedPerceiver, offsets_along
from perception.model import MeasurementModel
from tactile_mw.discovery import NodeWatcher
from tactile_mw.ports import Fifo, Publisher

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results" / "hand.json"
LATENCY_TARGET_MS = 5.0
CPU_TARGET_PERCENT = 50.0
FUSED_TARGET_MS = 2.0
FLOOD_TAPS = 500
FRAME_PERIOD_S = 0.02
REST_S = 3.0
SKIN_PORT = "/bench/hand_skin"  # the bench's own node, outside the application
STATE_PORT = "/bench/motor_state"  # the motor states that place each tap, from the same node
FINGERS = list(FINGERTIP_FIRST_ROW)

HAND_APP = {
    "name": "hand_bench",
    "network": {},
    "router": {},
    "external": ["bench"],
    "modules": {
        "tactile_sensor": {
            "module": "tactile_sensor",
            "config": {"layout": "hand", "fingers": FINGERS},
            # Each tap waits for the motor state of its command (its pose): unconnected, every tap would
            # wait out pose_wait_s and go with the pose unknown.
            "inputs": {"world_skin": SKIN_PORT.lstrip("/"), "motor_state": STATE_PORT.lstrip("/")},
        }
    },
}


def _module_pid(launcher_pid: int, name: str) -> int:
    """The pid of the launcher's child running module ``name``."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue
        if parent == launcher_pid and name in command:
            return int(entry.name)
    raise RuntimeError(f"no process of module {name} under the launcher (pid {launcher_pid})")


def _hand_taps(n: int) -> list[np.ndarray]:
    """Hand taps with each fingertip pressed (one of the default test set's taps per finger)."""
    _, test = load_default_datasets()
    rng = np.random.default_rng(0)
    taps = []
    for _ in range(n):
        fingertips = {
            finger: test.taps[int(rng.integers(test.n_angles)), int(rng.integers(test.n_taps))]
            for finger in FINGERS
        }
        taps.append(assemble_hand(fingertips, test.n_samples))
    return taps


def measure_module(work: Path, flood_taps: int = FLOOD_TAPS, rest_s: float = REST_S) -> dict[str, Any]:
    endpoint, namespace = f"tcp/127.0.0.1:{_free_port()}", f"bench{uuid.uuid4().hex[:6]}"
    app_file = work / "hand_bench.yaml"
    app_file.write_text(yaml.safe_dump(HAND_APP))
    taps = _hand_taps(flood_taps)
    sent: dict[int, float] = {}
    received: dict[int, float] = {}
    placed: dict[int, float] = {}  # the x_mm each tap came with: its own motor state's, if it was paired
    rows: set[int] = set()
    cond = threading.Condition()
    app = Launched(app_file, endpoint, namespace, work)
    try:
        with _client_node(endpoint, namespace, "_bench_hand") as node:

            def on_tap(tap: Tap) -> None:
                at = time.perf_counter()
                with cond:
                    received[tap.command_id] = at
                    placed[tap.command_id] = tap.x_mm
                    rows.add(tap.taxels.shape[0])
                    cond.notify_all()

            node.subscriber("/tactile_sensor/taps", Tap, Fifo(4096), callback=on_tap)
            skin = node.publisher(SKIN_PORT, SkinTap)
            states = node.publisher(STATE_PORT, MotorState)
            watcher = NodeWatcher(node.session, namespace)
            if not watcher.wait_for(lambda alive: "tactile_sensor" in alive, timeout=60):
                raise RuntimeError(f"the hand application did not come up; see {work / 'launch.log'}")
            watcher.close()
            pid = _module_pid(app.proc.pid, "tactile_sensor")
            # Warm up (the first taps open the route), then the module at rest.
            for command_id in range(1, 6):
                states.publish(MotorState(command_id=command_id, status="tapped", x_mm=0.0, y_mm=0.0))
                skin.publish(SkinTap(taxels=taps[0], command_id=command_id))
            with cond:
                cond.wait_for(lambda: len(received) >= 5, timeout=10.0)
            rest_cpu, rest_wall = cpu_seconds(pid), time.perf_counter()
            time.sleep(rest_s)  # the measurement window of the idle module, not a synchronisation
            rest = (cpu_seconds(pid) - rest_cpu) / (time.perf_counter() - rest_wall)
            flood_cpu, flood_wall = cpu_seconds(pid), time.perf_counter()
            _flood(skin, states, taps, sent)
            with cond:
                cond.wait_for(lambda: all(c in received for c in sent), timeout=10.0)
            flood = (cpu_seconds(pid) - flood_cpu) / (time.perf_counter() - flood_wall)
    finally:
        app.stop()
    latencies = [(received[c] - sent[c]) * 1e3 for c in sent if c in received]
    return {
        "hand_tap_to_sliced_tap": _quantiles(latencies),
        "taps_sent": len(sent),
        "taps_received": len([c for c in sent if c in received]),
        "taps_with_their_pose": len([c for c in sent if placed.get(c) == _pose_of(c)]),
        "sliced_rows": sorted(rows),
        "cpu_percent_of_a_core_at_50_taps_per_s": round(100 * flood, 2),
        "cpu_percent_of_a_core_at_rest": round(100 * rest, 2),
    }


def _flood(
    skin: Publisher[SkinTap], states: Publisher[MotorState], taps: list[np.ndarray], sent: dict[int, float]
) -> None:
    """Each hand tap after the motor state that places it, at the skin's 50 Hz; when each went: ``sent``."""
    next_at = time.perf_counter()
    for index, hand in enumerate(taps):
        command_id = 100 + index
        # A pose of its own for every tap, so that a tap paired with another's state would show.
        states.publish(
            MotorState(command_id=command_id, status="tapped", x_mm=_pose_of(command_id), y_mm=0.0)
        )
        sent[command_id] = time.perf_counter()
        skin.publish(SkinTap(taxels=hand, command_id=command_id))
        next_at += FRAME_PERIOD_S
        pause = next_at - time.perf_counter()
        if pause > 0:
            time.sleep(pause)  # the 50 Hz pace of the skin


def _pose_of(command_id: int) -> float:
    return command_id / 10


def _median_s(run: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        run()
        times.append(time.perf_counter() - began)
    return statistics.median(times)


def measure_frames() -> dict[str, Any]:
    rng = np.random.default_rng(1)
    results: dict[str, Any] = {}
    for label, n_taxels in (("fingertip_12", 12), ("hand_192", HAND_TAXELS)):
        segmenter = TapSegmenter(n_taxels, samples=100, pre_samples=5, start_threshold=5.0)
        frames = rng.integers(0, 60, size=(2000, n_taxels)).astype(np.float64)
        frames[::150] = 0.0  # releases, so taps keep being cut
        index = iter(range(10**9))

        def push(seg: TapSegmenter = segmenter, fr: np.ndarray = frames, it: Any = index) -> None:
            seg.push(fr[next(it) % len(fr)])

        per_frame = _median_s(push, 4000)
        results[label] = {
            "per_frame_us": round(per_frame * 1e6, 2),
            "cpu_percent_of_a_core_at_50_hz": round(100 * per_frame / FRAME_PERIOD_S, 3),
        }
    return results


def measure_perception() -> dict[str, Any]:
    train, test = load_default_datasets()
    model = MeasurementModel.from_dataset(train)
    results: dict[str, Any] = {}
    for count in (1, 3, 5):
        perceiver = FusedPerceiver(model, offsets_along([0.0, -2.0, 2.0, -4.0, 4.0][:count]))
        stacked = np.vstack([test.taps[10, 40 + k] for k in range(count)])

        def update(p: FusedPerceiver = perceiver, tap: np.ndarray = stacked) -> None:
            p.update(tap)
            if p.taps >= 20:
                p.reset()

        results[f"fingertips_{count}"] = {"fused_update_ms": round(_median_s(update, 200) * 1e3, 3)}
    return results


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="tmw-bench-") as tmp:
        module = measure_module(Path(tmp))
    frames = measure_frames()
    perception = measure_perception()
    latency = module["hand_tap_to_sliced_tap"]
    print("whole iCub hand (192 taxels) through one tactile_sensor, five fingertips sliced for perception")
    print(
        f"  hand tap -> sliced tap: median {latency['median_ms']} ms, p99 {latency['p99_ms']} ms "
        f"({module['taps_received']}/{module['taps_sent']} taps, {module['taps_with_their_pose']} with their "
        f"own pose, rows {module['sliced_rows']}; "
        f"target median <= {LATENCY_TARGET_MS} ms)"
    )
    print(
        f"  module CPU: {module['cpu_percent_of_a_core_at_50_taps_per_s']} % of a core at 50 hand taps/s, "
        f"{module['cpu_percent_of_a_core_at_rest']} % at rest (target < {CPU_TARGET_PERCENT} % at 50/s)"
    )
    for label, row in frames.items():
        print(
            f"  segmenter, {label} frames: median {row['per_frame_us']} us per frame, "
            f"{row['cpu_percent_of_a_core_at_50_hz']} % of a core at 50 Hz"
        )
    for label, row in perception.items():
        print(f"  fused update, {label.replace('_', ' ')}: median {row['fused_update_ms']} ms")
    results = {
        "module": module,
        "frames": frames,
        "perception": perception,
        "targets": {
            "latency_median_ms": LATENCY_TARGET_MS,
            "cpu_percent_at_50_taps_per_s": CPU_TARGET_PERCENT,
            "fused_update_ms": FUSED_TARGET_MS,
        },
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    print(f"  wrote {RESULTS.relative_to(REPO)}")


if __name__ == "__main__":
    main()
