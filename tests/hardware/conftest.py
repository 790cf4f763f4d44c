"""Fixtures for the hardware backends: emulators on pseudo-terminals, backends with quick timeouts."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from modules.messages import MoveCommand
from modules.motor_command.grbl import GrblParams, GrblRobot
from tactile_mw.testing import MockNode
from tests.hardware.grbl_emulator import GrblEmulator

#: The emulated machine runs ten times faster than a real one, so a 2 s tap takes 0.2 s.
TIME_SCALE = 10.0


def quick_params(port: str, **overrides: Any) -> GrblParams:
    """GRBL params for the emulator: timeouts scaled to its clock, a work area around the origin."""
    values: dict[str, Any] = {
        "port": port,
        "homing": "unlock",
        "x_min_mm": -100.0,
        "x_max_mm": 100.0,
        "y_min_mm": -100.0,
        "y_max_mm": 100.0,
        "tap_dwell_s": 0.5,
        "boot_wait_s": 1.0,
        "banner_timeout_s": 2.0,
        "ack_timeout_s": 0.3,
        "status_timeout_s": 0.3,
        "recover_timeout_s": 8.0,
        "poll_interval_s": 0.02,
    }
    values.update(overrides)
    return GrblParams(**values)


@dataclass
class Outcome:
    x_mm: float
    y_mm: float
    tapped: bool
    problem: str


class Mover:
    """Runs one motion on a backend and waits, bounded, for its ``done``."""

    def __init__(self, robot: GrblRobot) -> None:
        self.robot = robot
        self.next_id = 1

    def start(self, x: float, y: float, tap: bool = True) -> Callable[[float], Outcome]:
        finished = threading.Event()
        result: list[Outcome] = []

        def done(x_mm: float, y_mm: float, tapped: bool, problem: str) -> None:
            result.append(Outcome(x_mm, y_mm, tapped, problem))
            finished.set()

        command = MoveCommand(command_id=self.next_id, to_x_mm=x, to_y_mm=y, tap=tap)
        self.next_id += 1
        self.robot.start_move(command, x, y, done)

        def wait(timeout: float) -> Outcome:
            assert finished.wait(timeout), "the backend never reported the end of the motion"
            assert len(result) == 1, f"done was called {len(result)} times"
            return result[0]

        return wait

    def move(self, x: float, y: float, tap: bool = True, timeout: float = 20.0) -> Outcome:
        return self.start(x, y, tap)(timeout)


@pytest.fixture
def emulators() -> Iterator[Callable[..., GrblEmulator]]:
    started: list[GrblEmulator] = []

    def make(**kwargs: Any) -> GrblEmulator:
        kwargs.setdefault("time_scale", TIME_SCALE)
        emulator = GrblEmulator(**kwargs).start()
        started.append(emulator)
        return emulator

    yield make
    for emulator in started:
        emulator.close()


@pytest.fixture
def robots() -> Iterator[Callable[[GrblParams], GrblRobot]]:
    opened: list[GrblRobot] = []

    def make(params: GrblParams) -> GrblRobot:
        robot = GrblRobot(params)
        robot.open(MockNode("test"), lambda f: f())
        opened.append(robot)
        return robot

    yield make
    for robot in opened:
        robot.close()


@pytest.fixture
def link_path(tmp_path: Path) -> Path:
    """A stable name for the emulated device, re-pointed when it comes back (as a udev rule does)."""
    return tmp_path / "tmw-gantry"
