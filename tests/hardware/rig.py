"""The thesis's rig, emulated: a GRBL gantry and a tactile board on two pseudo-terminals, one world.

``python -m tests.hardware.rig --dir DIR`` creates ``DIR/tmw-gantry`` and ``DIR/tmw-skin`` (stable names,
as the udev rules of docs/hardware.md give), prints one JSON line with them, and runs until SIGTERM or
SIGINT. The board's taxels come from the perception library's world (:mod:`perception.world`): when the
gantry's z axis goes below the object's surface, a tap is made at the true edge under the gantry's (x, y),
from the nearest class of the default test dataset (``--source dataset``, what the simulated world does by
default) or from the synthetic fingertip at the exact pose (``--source sensor``: the physical sensor of the
default datasets, in their test session's conditions), and streamed frame by frame. A press deeper than
``crush_mm`` saturates every taxel (what makes the reflex fire).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from perception.dataset import load_dataset
from perception.defaults import DEFAULT_SEED, default_dataset_paths
from perception.sensor import FingertipSensor, SensorParams
from perception.world import Circle, DatasetTapSource, SensorTapSource, TapSource, World
from tests.hardware.board_emulator import BoardEmulator
from tests.hardware.grbl_emulator import GrblEmulator


class FingertipOnGantry:
    """A board source: the synthetic fingertip's tap, rendered when the gantry's z reaches the surface."""

    def __init__(
        self,
        gantry: GrblEmulator,
        world: World,
        taps: TapSource,
        *,
        origin: tuple[float, float],
        z_surface_mm: float,
        crush_mm: float,
        seed: int,
    ) -> None:
        self.gantry = gantry
        self.world = world
        self.origin = origin
        self.z_surface_mm = z_surface_mm
        self.crush_mm = crush_mm
        self.taps = taps
        self.n_taxels = SensorParams().n_taxels
        self.rng = np.random.default_rng(seed)
        self.columns: deque[npt.NDArray[np.uint8]] = deque()
        self.pressing = False
        self.presses: list[dict[str, float]] = []

    def frame(self, t_s: float) -> npt.NDArray[np.uint8]:
        x, y, z = self.gantry.position()
        depth = self.z_surface_mm - z
        if depth <= 0:
            self.pressing = False
            self.columns.clear()
            return np.zeros(self.n_taxels, dtype=np.uint8)
        if depth > self.crush_mm:
            return np.full(self.n_taxels, 255, dtype=np.uint8)
        if not self.pressing:
            self.pressing = True
            pose = (x - self.origin[0], y - self.origin[1])
            angle, offset = self.world.true_edge(pose)
            self.presses.append({"x_mm": pose[0], "y_mm": pose[1], "angle_deg": angle, "offset_mm": offset})
            tap = self.taps.tap(angle, offset, self.rng)
            self.columns.extend(tap.T)
        if self.columns:
            return self.columns.popleft()
        return np.zeros(self.n_taxels, dtype=np.uint8)


class Skin(Protocol):
    """Where the fingertip's frames go: the board emulator here, a YARP skin port in tests/yarp."""

    @property
    def port(self) -> str: ...

    @property
    def sent(self) -> int: ...

    def start(self) -> object: ...

    def close(self) -> None: ...


def rig_parser(description: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--dir", type=Path, required=True)
    parser.add_argument("--time-scale", type=float, default=10.0)
    parser.add_argument("--radius-mm", type=float, default=22.9)
    parser.add_argument("--origin", type=float, nargs=2, default=(100.0, 100.0))
    parser.add_argument("--z-surface-mm", type=float, default=-10.0)
    parser.add_argument("--crush-mm", type=float, default=4.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--source", choices=("dataset", "sensor"), default="dataset")
    return parser


def run_rig(args: argparse.Namespace, make_skin: Callable[[FingertipOnGantry], Skin]) -> int:
    """The gantry and the skin ``make_skin`` gives on one world; one JSON line, then until SIGTERM/SIGINT."""
    dataset = load_dataset(default_dataset_paths()[1])
    world = World.for_dataset(Circle(args.radius_mm), dataset)
    origin = (args.origin[0], args.origin[1])
    gantry = GrblEmulator(
        time_scale=args.time_scale,
        homing_required=True,
        link=args.dir / "tmw-gantry",
        home=(origin[0], origin[1], 0.0),
        start=(origin[0], origin[1], 0.0),
    )
    taps: TapSource
    if args.source == "dataset":
        taps = DatasetTapSource(dataset)
    else:
        sensor_seq, _, test_seq = np.random.SeedSequence(DEFAULT_SEED).spawn(3)
        sensor = FingertipSensor(SensorParams(), rng=np.random.default_rng(sensor_seq))
        taps = SensorTapSource(sensor, sensor.draw_session(np.random.default_rng(test_seq)))
    source = FingertipOnGantry(
        gantry,
        world,
        taps,
        origin=origin,
        z_surface_mm=args.z_surface_mm,
        crush_mm=args.crush_mm,
        seed=args.seed,
    )
    skin = make_skin(source)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    gantry.start()
    try:
        skin.start()
    except BaseException:
        gantry.close()
        raise
    try:
        print(json.dumps({"event": "ready", "gantry": gantry.port, "skin": skin.port}), flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        skin.close()
        gantry.close()
        summary = {
            "presses": len(source.presses),
            "overflows": gantry.overflows,
            "lines": len(gantry.received_lines),
            "frames": skin.sent,
        }
        (args.dir / "rig.json").write_text(json.dumps({**summary, "pressed_at": source.presses}))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = rig_parser(__doc__.splitlines()[0] if __doc__ else None).parse_args(argv)
    return run_rig(
        args, lambda source: BoardEmulator(source, time_scale=args.time_scale, link=args.dir / "tmw-skin")
    )


if __name__ == "__main__":
    sys.exit(main())
