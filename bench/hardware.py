"""The hardware backends on their emulators: their share of a tap's latency, and their idle CPU.

- tap -> SkinTap: from the tactile board emulator sending a tap's last frame to the ``serial`` backend
  delivering the tap (pty, frame parsing, segmentation);
- command -> controller: from motor command's ``start_move`` to the GRBL emulator reading the move's first
  line (``grbl`` backend thread, character counting, pty);
- reflex -> feed hold: from ``withdraw`` to the GRBL emulator receiving ``!``;
- idle CPU: each backend alone in a process of its own (as in its module), for ``IDLE_S``: ``grbl`` between
  moves, ``serial`` reading 50 Hz frames with nothing pressed. Measured from ``/proc/<pid>/stat``.
- the ``yarp`` sensor backend against real YARP (a ``yarpserver`` and a ``BufferedPort<Vector>`` skin in a
  private network namespace, tests/yarp/lab.py): tap -> SkinTap, from writing a tap's last frame on the
  skin port to the backend delivering the tap (YARP's TCP carrier on loopback, the reader thread's poll,
  segmentation); and its idle CPU while the skin sends 50 Hz rest frames (tests/yarp/skin_publisher.py).
  No motor state reaches it here, so its taps go out unmatched; that costs nothing on the way. These rows
  are skipped, with the reason printed, without YARP's bindings (``make install-yarp``) or root.

The emulators run in this process; their 1 ms loop tick is part of the robot-side figures. Targets: each
latency median <= 5 ms, idle CPU <= 2 % of a core per backend. Results: ``bench/results/hardware.json``.
Run alone: ``python -m bench hardware``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from modules.messages import MoveCommand, SkinTap
from modules.motor_command.grbl import GrblParams, GrblRobot
from modules.tactile_sensor.serial_board import SerialBoard, SerialBoardParams
from tactile_mw.testing import MockNode
from tests.hardware.board_emulator import BoardEmulator, TapPlayer
from tests.hardware.grbl_emulator import GrblEmulator
from tests.yarp.lab import Helper, LabError, YarpLab, yarp_unavailable_reason

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results" / "hardware.json"
LATENCY_TARGET_MS = 5.0
IDLE_CPU_TARGET_PERCENT = 2.0
TAPS = 40
MOVES = 40
IDLE_S = 10.0
TIME_SCALE = 10.0
YARP_SKIN = "/bench/skin"


def _median_ms(values: list[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "median_ms": None, "max_ms": None}
    return {
        "n": len(values),
        "median_ms": round(statistics.median(values) * 1e3, 3),
        "max_ms": round(max(values) * 1e3, 3),
    }


def _grbl_params(port: str) -> GrblParams:
    return GrblParams(
        port=port,
        homing="unlock",
        x_min_mm=-100,
        y_min_mm=-100,
        x_max_mm=100,
        y_max_mm=100,
        tap_dwell_s=0.2,
        boot_wait_s=1.0,
    )


class _TimedPlayer(TapPlayer):
    """Notes when the last frame of a tap leaves the source."""

    def __init__(self) -> None:
        super().__init__()
        self.ended_at: list[float] = []

    def frame(self, t_s: float) -> Any:
        was_playing = self.playing
        values = super().frame(t_s)
        if was_playing and not self.playing:
            self.ended_at.append(time.monotonic())
        return values


def measure_sensor_side() -> dict[str, Any]:
    player = _TimedPlayer()
    delivered: list[float] = []
    emulator = BoardEmulator(player, time_scale=TIME_SCALE).start()
    backend = SerialBoard(SerialBoardParams(port=emulator.port, trigger="contact"))
    ready = threading.Event()

    def deliver(tap: SkinTap) -> None:
        delivered.append(time.monotonic())
        ready.set()

    backend.bind(deliver)
    try:
        backend.open(MockNode("bench"), lambda f: f())
        tap = np.zeros((12, 100), np.uint8)
        tap[:, 5:95] = 80  # onset at frame 5: the tap window ends on the last frame
        for _ in range(TAPS):
            ready.clear()
            player.play(tap)
            if not ready.wait(10):
                break
            time.sleep(0.02)  # quiet frames between presses, so the next one is a new onset
    finally:
        backend.close()
        emulator.close()
    return _median_ms([d - e for d, e in zip(delivered, player.ended_at, strict=False)])


def measure_robot_side() -> dict[str, Any]:
    emulator = GrblEmulator(time_scale=TIME_SCALE).start()
    robot = GrblRobot(_grbl_params(emulator.port))
    sent: list[float] = []
    first_line: list[float] = []
    holds: list[float] = []
    try:
        robot.open(MockNode("bench"), lambda f: f())
        for i in range(MOVES):
            finished = threading.Event()
            before = len(emulator.received_lines)
            sent.append(time.monotonic())
            x = float(i % 10)
            command = MoveCommand(command_id=i + 1, to_x_mm=x, to_y_mm=1.0)
            robot.start_move(command, x, 1.0, lambda *_, done=finished: done.set())
            deadline = time.monotonic() + 10
            while len(emulator.received_at) <= before and time.monotonic() < deadline:
                time.sleep(0.0005)  # polling the emulator's log; the figure is in its own timestamps
            if len(emulator.received_at) > before:
                first_line.append(emulator.received_at[before])
            if i % 4 == 3:  # every fourth move: a reflex while it presses
                while emulator.position()[2] >= robot.params.z_surface_mm and not finished.is_set():
                    time.sleep(0.0005)
                hold_count = len(emulator.holds_at)
                asked = time.monotonic()
                robot.withdraw()
                while len(emulator.holds_at) == hold_count and time.monotonic() < deadline:
                    time.sleep(0.0005)
                if len(emulator.holds_at) > hold_count:
                    holds.append(emulator.holds_at[hold_count] - asked)
            finished.wait(10)
    finally:
        robot.close()
        emulator.close()
    return {
        "command_to_controller": _median_ms([f - s for f, s in zip(first_line, sent, strict=False)]),
        "reflex_to_feed_hold": _median_ms(holds),
    }


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, from /proc/<pid>/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _idle_percent(pid: int) -> float:
    """Percent of a core process ``pid`` uses over the next ``IDLE_S``."""
    start_cpu, start = cpu_seconds(pid), time.monotonic()
    time.sleep(IDLE_S)  # the measurement window itself
    used, elapsed = cpu_seconds(pid) - start_cpu, time.monotonic() - start
    return round(100.0 * used / elapsed, 2)


def measure_idle_cpu(kind: str) -> float | None:
    """Percent of a core a backend alone in its process uses while idle."""
    emulator: GrblEmulator | BoardEmulator
    if kind == "grbl":
        emulator = GrblEmulator(time_scale=1.0).start()
    else:
        emulator = BoardEmulator(TapPlayer(), time_scale=1.0).start()
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.hardware", "--idle", kind, emulator.port],
        cwd=REPO,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdin is not None
        if proc.stdout.readline().strip() != "ready":
            return None
        percent = _idle_percent(proc.pid)
        proc.stdin.close()
        proc.wait(timeout=15)
        return percent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
        if proc.stdout is not None:
            proc.stdout.close()
        emulator.close()


def _idle_peer(kind: str, port: str) -> int:
    """The child of :func:`measure_idle_cpu`: one backend, open until stdin closes."""
    backend: GrblRobot | SerialBoard
    if kind == "grbl":
        backend = GrblRobot(_grbl_params(port))
    else:
        backend = SerialBoard(SerialBoardParams(port=port))
        backend.bind(lambda tap: None)
    backend.open(MockNode("bench"), lambda f: f())
    try:
        print("ready", flush=True)
        sys.stdin.read()  # until the parent closes it
    finally:
        backend.close()
    return 0


# -- the yarp sensor backend, against real YARP ----------------------------------------------------------
def _yarp_skin(deliver: Any) -> Any:
    """The yarp sensor backend on the bench's skin port, open and connected (or an error)."""
    from modules.tactile_sensor.yarp_skin import YarpSkin, YarpSkinParams

    backend = YarpSkin(YarpSkinParams(port=YARP_SKIN, local_port="/bench/skin:i", retry_s=0.2))
    backend.bind(deliver)
    backend.open(MockNode("bench"), lambda f: f())  # no motor state comes in the bench
    deadline = time.monotonic() + 30
    while not backend.status()["connected"]:
        if time.monotonic() > deadline:
            backend.close()
            raise LabError(f"the yarp backend did not connect to {YARP_SKIN}: {backend.status()['detail']}")
        time.sleep(0.05)
    return backend


def _yarp_latency_peer() -> int:
    """In the namespace: a skin port and the backend reading it; tap -> SkinTap for ``TAPS`` taps, as JSON."""
    import yarp

    from tests.yarp.sim_skin import write_frame

    pressed, rest = np.full(12, 80.0), np.zeros(12)
    yarp.Network.init()
    port = yarp.BufferedPortVector()
    if not port.open(YARP_SKIN):
        print(json.dumps({"event": "result", "error": f"cannot open {YARP_SKIN}"}), flush=True)
        return 1
    delivered: list[float] = []
    last_frame: list[float] = []
    ready = threading.Event()

    def deliver(tap: SkinTap) -> None:
        delivered.append(time.monotonic())
        ready.set()

    backend = None
    try:
        backend = _yarp_skin(deliver)
        period = 1.0 / (50.0 * TIME_SCALE)  # the serial row's pace: 50 Hz frames, ten times faster
        for _ in range(TAPS):
            ready.clear()
            for i in range(110):  # frames 5-94 pressed: the tap window ends on frame 99; then rest
                if i == 99:
                    last_frame.append(time.monotonic())
                write_frame(port, pressed if 5 <= i < 95 else rest)
                time.sleep(period)
            if not ready.wait(10):
                break
    finally:
        if backend is not None:
            backend.close()
        port.close()
        yarp.Network.fini()
    figures = _median_ms([d - e for d, e in zip(delivered, last_frame, strict=False)])
    print(json.dumps({"event": "result", **figures}), flush=True)
    return 0


def _yarp_idle_peer() -> int:
    """In the namespace: the backend alone, connected to the skin port, until SIGINT."""
    backend = _yarp_skin(lambda tap: None)
    try:
        print(json.dumps({"event": "ready"}), flush=True)
        threading.Event().wait(IDLE_S * 10)  # the parent ends it by PID well before
    except KeyboardInterrupt:
        pass
    finally:
        backend.close()
    return 0


def measure_yarp(workdir: Path) -> dict[str, Any]:
    """The yarp backend's rows, or ``{"skipped": reason}``."""
    reason = yarp_unavailable_reason()
    if reason is not None:
        return {"skipped": reason}
    lab = YarpLab(workdir)
    try:
        lab.make()
        lab.yarpserver()
        latency: Helper = lab.helper("latency.log", "bench.hardware", "--yarp-latency")
        result = latency.wait("result", timeout=120)
        lab.stop(latency.proc)
        lab.helper("skin.log", "tests.yarp.skin_publisher", "--port", YARP_SKIN).wait("ready", timeout=30)
        idle = lab.helper("idle.log", "bench.hardware", "--yarp-idle")
        idle.wait("ready", timeout=60)
        percent = _idle_percent(idle.proc.pid)
    except (LabError, AssertionError) as exc:
        return {"skipped": f"the YARP lab failed: {str(exc).splitlines()[0]}"}
    finally:
        lab.close()
    result.pop("event")
    result.pop("_claimed", None)
    if "error" in result:
        return {"skipped": result["error"]}
    return {"tap_to_skintap": result, "idle_cpu_percent": percent}


def main() -> None:
    sensor = measure_sensor_side()
    robot = measure_robot_side()
    idle: dict[str, float | None] = {kind: measure_idle_cpu(kind) for kind in ("grbl", "serial")}
    with tempfile.TemporaryDirectory(prefix="bench-yarp-") as workdir:
        yarp_rows = measure_yarp(Path(workdir))
    print("hardware backends on their emulators (pseudo-terminals), the yarp skin on real YARP")
    figures = {
        "tap -> SkinTap (serial)": sensor,
        "command -> controller (grbl)": robot["command_to_controller"],
        "reflex -> feed hold (grbl)": robot["reflex_to_feed_hold"],
    }
    if "skipped" in yarp_rows:
        print(f"  yarp skin rows skipped: {yarp_rows['skipped']}")
    else:
        figures["tap -> SkinTap (yarp)"] = yarp_rows["tap_to_skintap"]
        idle["yarp"] = yarp_rows["idle_cpu_percent"]
    verdicts = []
    for label, q in figures.items():
        met = q["median_ms"] is not None and q["median_ms"] <= LATENCY_TARGET_MS
        verdicts.append(met)
        print(
            f"  {label:<30} median {q['median_ms']} ms  max {q['max_ms']} ms  (n={q['n']}; target <= "
            f"{LATENCY_TARGET_MS} ms) {'target met' if met else 'target missed'}"
        )
    for kind, percent in idle.items():
        met = percent is not None and percent <= IDLE_CPU_TARGET_PERCENT
        print(
            f"  idle CPU, {kind:<6} backend {percent} % of a core over {IDLE_S:g} s (target <= "
            f"{IDLE_CPU_TARGET_PERCENT} %) {'target met' if met else 'target missed'}"
        )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "tap_to_skintap": sensor,
                **robot,
                "yarp_skin": yarp_rows,
                "idle_cpu_percent": idle,
                "targets": {"latency_ms": LATENCY_TARGET_MS, "idle_cpu_percent": IDLE_CPU_TARGET_PERCENT},
            },
            indent=2,
        )
    )
    print(f"  wrote {RESULTS.relative_to(REPO)}")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--idle":
        sys.exit(_idle_peer(sys.argv[2], sys.argv[3]))
    if sys.argv[1:] == ["--yarp-latency"]:
        sys.exit(_yarp_latency_peer())
    if sys.argv[1:] == ["--yarp-idle"]:
        sys.exit(_yarp_idle_peer())
    main()
