"""Motor command's safety logic on the grbl backend, in memory, against the GRBL emulator."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from modules.messages import MotorState, MoveCommand, Reflex
from modules.motor_command import MotorCommand
from tactile_mw.module import build_module
from tactile_mw.testing import MockRuntime
from tests.conftest import wait_until
from tests.hardware.conftest import quick_params
from tests.hardware.grbl_emulator import GrblEmulator


def motor_on(emulator: GrblEmulator, **grbl: Any) -> MockRuntime:
    params = quick_params(emulator.port, **grbl).model_dump()
    return MockRuntime(build_module(MotorCommand, {"backend": {"id": "grbl", "params": params}}))


def settle(runtime: MockRuntime, predicate: Callable[[], bool], timeout: float = 15.0) -> None:
    assert wait_until(lambda: runtime.pump() >= 0 and predicate(), timeout)


def states(runtime: MockRuntime) -> list[MotorState]:
    return runtime.outputs("state")


def test_moves_run_on_the_gantry_and_report_its_pose(emulators) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    runtime = motor_on(emulator)
    try:
        runtime.feed("commands", MoveCommand(command_id=1, to_x_mm=4.0, to_y_mm=-3.0))
        runtime.feed("commands", MoveCommand(command_id=2, distance_mm=2.0, direction_deg=90.0, tap=False))
        settle(runtime, lambda: [s.status for s in states(runtime)][-1:] == ["arrived"])
        assert [(s.status, s.x_mm, s.y_mm) for s in states(runtime)] == [
            ("moving", 0.0, 0.0),
            ("tapped", 4.0, -3.0),
            ("moving", 4.0, -3.0),
            ("arrived", 4.0, -1.0),
        ]
        status = runtime.command("status").data
        assert status["backend"]["moves"] == 2 and status["backend"]["grbl"] == "1.1h"
    finally:
        runtime.stop()


def test_a_reflex_during_a_tap_withdraws_the_fingertip_at_once(emulators) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    runtime = motor_on(emulator, tap_dwell_s=5.0)
    robot = runtime.module.robot
    try:
        runtime.feed("commands", MoveCommand(command_id=1, to_x_mm=2.0, to_y_mm=2.0))
        runtime.feed("commands", MoveCommand(command_id=2, to_x_mm=9.0, to_y_mm=9.0))
        assert wait_until(lambda: emulator.position()[2] < robot.params.z_surface_mm, timeout=10)
        runtime.feed("reflexes", Reflex(pressure=255.0, taxel=3, command_id=1))
        assert states(runtime)[-1].status == "withdrawn"
        assert wait_until(lambda: emulator.position()[2] == robot.params.z_travel_mm and not robot.busy, 10)
        settle(runtime, lambda: not robot.busy)
        assert emulator.state == "Idle" and emulator.alarm is None
        assert emulator.position()[:2] == (2.0, 2.0)
        # The queued command was dropped with the reflex: it never reached the controller.
        assert not any("X9.000" in line for line in emulator.received_lines)
    finally:
        runtime.stop()


def test_an_alarm_stops_the_command_with_the_true_pose(emulators) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    runtime = motor_on(emulator)
    try:
        emulator.faults.alarm_at_fraction = 0.5
        runtime.feed("commands", MoveCommand(command_id=1, to_x_mm=40.0, to_y_mm=0.0))
        settle(runtime, lambda: states(runtime)[-1].status == "stopped")
        stopped = states(runtime)[-1]
        x, y, _ = emulator.position()
        # As the status report gives it: three decimals.
        assert (stopped.x_mm, stopped.y_mm) == (round(x, 3), round(y, 3)) and 10.0 < x < 30.0
        assert "ALARM:1 (hard limit triggered" in stopped.detail
        assert runtime.command("status").data["x_mm"] == stopped.x_mm  # motor command adopted it
    finally:
        runtime.stop()


def test_a_reflex_mid_move_leaves_the_true_pose_in_the_status(emulators) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    runtime = motor_on(emulator)
    robot = runtime.module.robot
    try:
        runtime.feed("commands", MoveCommand(command_id=1, to_x_mm=40.0, to_y_mm=0.0))
        assert wait_until(lambda: emulator.position()[0] > 5.0, timeout=10)
        runtime.feed("reflexes", Reflex(pressure=255.0, taxel=0, command_id=1))
        assert states(runtime)[-1].status == "withdrawn"
        settle(runtime, lambda: not robot.busy and runtime.command("status").data["x_mm"] != 0.0)
        x, y, _ = emulator.position()
        assert 5.0 < x < 40.0, "the reflex did not stop the travel"
        status = runtime.command("status").data
        # As the status report gives it: three decimals.
        assert (status["x_mm"], status["y_mm"]) == (round(x, 3), round(y, 3))
    finally:
        runtime.stop()
