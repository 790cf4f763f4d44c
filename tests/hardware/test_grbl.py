"""The ``grbl`` robot backend against the GRBL emulator on a pseudo-terminal: protocol, limits, faults.

Every fault test ends the same way: the pose the backend reports is the emulated machine's true position,
and the faulted move's lines reached the controller once.
"""

from __future__ import annotations

import math
import time

import pytest

from modules.backends import robot_backends
from modules.motor_command.grbl import GRBL_ALARMS, GRBL_ERRORS, GrblParams, GrblRobot, parse_status
from tactile_mw.errors import ModuleError
from tactile_mw.testing import MockNode
from tests.conftest import wait_until
from tests.hardware.conftest import Mover, Outcome, quick_params
from tests.hardware.grbl_emulator import GrblEmulator


def assert_true_pose(outcome: Outcome, emulator: GrblEmulator, params: GrblParams) -> None:
    x, y, _ = emulator.position()
    assert outcome.x_mm == pytest.approx(x - params.origin_x_mm, abs=1e-3)
    assert outcome.y_mm == pytest.approx(y - params.origin_y_mm, abs=1e-3)


def xy_line(x: float, y: float, params: GrblParams) -> str:
    return f"G53 G1 X{x + params.origin_x_mm:.3f} Y{y + params.origin_y_mm:.3f} F{params.feed_xy_mm_min:.0f}"


def test_the_backend_is_registered_with_its_params() -> None:
    assert robot_backends.load("grbl") is GrblRobot


def test_status_reports_parse_with_machine_or_work_positions() -> None:
    status, _ = parse_status("<Idle|MPos:1.000,-2.500,3.000|FS:0,0>", None)
    assert status is not None and status.idle and (status.x, status.y, status.z) == (1.0, -2.5, 3.0)
    status, wco = parse_status("<Hold:0|WPos:1.000,1.000,1.000|FS:0,0|WCO:10.000,20.000,0.000>", None)
    assert status is not None and status.held and (status.x, status.y) == (11.0, 21.0)
    status, _ = parse_status("<Run|WPos:0.000,0.000,0.000|FS:500,0>", wco)
    assert status is not None and (status.x, status.y) == (10.0, 20.0)
    assert parse_status("<Run|WPos:0.000,0.000,0.000|FS:500,0>", None)[0] is None  # offset not known yet
    assert parse_status("<Idle|MPos:garbage>", None)[0] is None


def test_the_code_tables_cover_grbl_1_1() -> None:
    assert set(GRBL_ALARMS) == set(range(1, 11))
    assert {*range(1, 18), *range(20, 39)} <= set(GRBL_ERRORS)


def test_start_homes_when_told_and_reports_the_homed_pose(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(homing_required=True, start=(40.0, 30.0, 0.0), home=(0.0, 0.0, 0.0))
    robot = robots(quick_params(emulator.port, homing="home"))
    assert emulator.received_lines[0] == "$H"
    assert robot.link.version == "1.1h"
    # Homed, then lifted to travel height; the backend's idea of the machine is the controller's.
    assert emulator.position() == (0.0, 0.0, robot.params.z_travel_mm)
    assert robot.machine == emulator.position()


def test_start_unlocks_an_alarm_without_homing(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(homing_required=True, start=(5.0, 6.0, -7.0))
    robots(quick_params(emulator.port, homing="unlock"))
    assert "$X" in emulator.received_lines and "$H" not in emulator.received_lines
    assert emulator.position()[:2] == (5.0, 6.0)


def test_an_alarm_at_start_without_homing_or_unlock_says_which_param_to_set(emulators) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(homing_required=True)
    robot = GrblRobot(quick_params(emulator.port, homing="none"))
    with pytest.raises(ModuleError, match=r"alarm \(homing required\); set the backend's params.homing"):
        robot.open(MockNode("test"), lambda f: f())
    assert not (robot.link._reader and robot.link._reader.is_alive())


def test_a_wrong_baud_rate_gets_no_banner_and_says_what_to_check(emulators) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(baud=115200)
    robot = GrblRobot(quick_params(emulator.port, baud=9600, boot_wait_s=0.3, banner_timeout_s=0.5))
    with pytest.raises(ModuleError, match=r"no GRBL banner at 9600 baud .*check params.baud"):
        robot.open(MockNode("test"), lambda f: f())
    assert not (robot.link._reader and robot.link._reader.is_alive())  # the port was closed again


def test_a_missing_device_says_to_plug_it_in(tmp_path) -> None:  # type: ignore[no-untyped-def]
    robot = GrblRobot(quick_params(str(tmp_path / "ttyUSB9")))
    with pytest.raises(ModuleError, match=r"ttyUSB9: no such device; is the device plugged in"):
        robot.open(MockNode("test"), lambda f: f())


def test_a_move_and_tap_runs_at_the_feed_rate_and_ends_idle_at_the_target(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port, origin_x_mm=20.0, origin_y_mm=10.0)
    robot = robots(params)
    mover = Mover(robot)
    before = len(emulator.received_lines)
    began = time.monotonic()
    outcome = mover.move(12.0, -4.0)
    elapsed = time.monotonic() - began
    assert outcome == Outcome(12.0, -4.0, True, "")
    assert emulator.position() == (32.0, 6.0, params.z_travel_mm)
    sent = emulator.received_lines[before:]
    assert sent == [
        f"G53 G1 Z{params.z_travel_mm:.3f} F600",
        xy_line(12.0, -4.0, params),
        f"G53 G1 Z{params.z_press_mm:.3f} F600",
        "G4 P0.500",
        f"G53 G1 Z{params.z_travel_mm:.3f} F600",
        "G4 P0",
    ]
    # Travel at 3000 mm/min, the press and lift at 600 mm/min, the dwell: all in the emulator's clock.
    machine_s = (
        math.hypot(32.0, 6.0) / 50.0 + 2 * (params.lift_mm + params.tap_depth_mm) / 10.0 + params.tap_dwell_s
    )
    assert elapsed >= 0.9 * machine_s / emulator.time_scale
    assert robot.status()["moves"] == 1


def test_a_move_without_tap_leaves_z_alone(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port)
    mover = Mover(robots(params))
    before = len(emulator.received_lines)
    assert mover.move(3.0, 4.0, tap=False) == Outcome(3.0, 4.0, False, "")
    assert not any(f"Z{params.z_press_mm:.3f}" in line for line in emulator.received_lines[before:])


def test_streaming_never_overflows_grbls_receive_buffer(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    # A 40-byte buffer and long dwells: lines queue behind each G4 and the counting must hold them back.
    emulator = emulators(rx_buffer=40)
    # A 2 s dwell (0.2 s on the emulator's clock): time enough, even on a loaded machine, to queue behind it.
    params = quick_params(emulator.port, rx_buffer_bytes=40, tap_dwell_s=2.0)
    mover = Mover(robots(params))
    for i in range(4):
        assert mover.move(float(i), 2.0 * i).problem == ""
    assert emulator.overflows == 0, emulator.received_lines
    assert emulator.max_rx_fill <= 39
    assert emulator.max_rx_fill > 20, emulator.max_rx_fill  # the buffer was used, not trickled into


def test_the_emulator_detects_a_host_that_overflows_its_buffer(emulators) -> None:  # type: ignore[no-untyped-def]
    """The negative control of the test above: writing without counting overflows a busy GRBL."""
    import serial

    emulator = emulators()
    with serial.Serial(emulator.port, 115200, timeout=0.1) as port:
        assert wait_until(lambda: emulator.resets >= 1, timeout=5)
        port.write(b"$X\nG4 P5\n" + b"G53 G1 X1.000 Y1.000 F3000\n" * 8)
        assert wait_until(lambda: emulator.overflows > 0, timeout=5)


def test_a_target_outside_the_work_area_is_refused_and_nothing_is_sent(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port, x_max_mm=50.0)
    mover = Mover(robots(params))
    before = len(emulator.received_lines)
    outcome = mover.move(60.0, 0.0)
    assert "outside the gantry's work area (x -100..50" in outcome.problem
    assert "nothing was sent" in outcome.problem
    assert not outcome.tapped and (outcome.x_mm, outcome.y_mm) == (0.0, 0.0)
    assert emulator.received_lines[before:] == []


def test_an_error_reply_names_the_code_and_its_meaning(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port)
    mover = Mover(robots(params))
    emulator.faults.error_for = "G53 G1 X"
    outcome = mover.move(5.0, 5.0, tap=False)
    assert "error:33 (the motion command has an invalid target)" in outcome.problem
    assert_true_pose(outcome, emulator, params)


def test_an_alarm_mid_move_reports_the_true_pose_and_refuses_further_moves(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port)
    mover = Mover(robots(params))
    emulator.faults.alarm_at_fraction = 0.5
    outcome = mover.move(40.0, 0.0)
    assert "ALARM:1 (hard limit triggered" in outcome.problem and "not resent" in outcome.problem
    assert not outcome.tapped
    assert_true_pose(outcome, emulator, params)
    assert 10.0 < outcome.x_mm < 30.0  # stopped about halfway
    assert emulator.received_lines.count(xy_line(40.0, 0.0, params)) == 1
    before = len(emulator.received_lines)
    again = mover.move(0.0, 0.0)
    assert "GRBL is in ALARM:1" in again.problem and "restart motor_command" in again.problem
    assert emulator.received_lines[before:] == []


@pytest.mark.parametrize("lost", [r"G53 G1 X", r"G4 P0\.", r"G4 P0$"], ids=["travel", "dwell", "last"])
def test_a_dropped_ok_is_recovered_and_the_move_completes_once(emulators, robots, lost) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port)
    robot = robots(params)
    mover = Mover(robot)
    emulator.faults.drop_ok_for = lost
    outcome = mover.move(8.0, 3.0)
    assert emulator.faults.fired, "the fault did not fire"
    assert outcome == Outcome(8.0, 3.0, True, "")
    assert robot.status()["lost_acks"] == 1
    assert emulator.received_lines.count(xy_line(8.0, 3.0, params)) == 1
    assert "$G" in emulator.received_lines  # the count was resynchronised, not guessed
    assert mover.move(0.0, 0.0).problem == ""  # and streaming goes on


def test_a_stalled_controller_is_halted_and_its_true_pose_reported(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port)
    robot = robots(params)
    mover = Mover(robot)
    emulator.faults.stall_s = 1.0
    outcome = mover.move(30.0, -20.0)
    assert "stopped answering status requests" in outcome.problem
    assert not outcome.tapped
    assert_true_pose(outcome, emulator, params)
    assert emulator.received_lines.count(xy_line(30.0, -20.0, params)) == 1
    assert emulator.state == "Idle" and emulator.alarm is None  # held, then reset: no position lost
    assert robot.status()["resets"] >= 1
    assert mover.move(0.0, 0.0).problem == ""


def test_a_disconnect_mid_move_reconnects_and_reports_the_true_pose(emulators, robots, link_path) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(link=link_path)
    params = quick_params(str(link_path))
    robot = robots(params)
    mover = Mover(robot)
    emulator.faults.disconnect_s = 0.5
    outcome = mover.move(-30.0, 25.0)
    assert "failed" in outcome.problem and "reconnected, the move was not resent" in outcome.problem
    assert emulator.ptys == 2  # it came back as another device
    assert_true_pose(outcome, emulator, params)
    assert emulator.received_lines.count(xy_line(-30.0, 25.0, params)) == 1
    assert robot.status()["reconnects"] == 1
    assert mover.move(1.0, 1.0) == Outcome(1.0, 1.0, True, "")


def test_a_port_lost_while_idle_is_reopened_before_the_next_move(emulators, robots, link_path) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(link=link_path)
    params = quick_params(str(link_path))
    robot = robots(params)
    emulator.unplug(0.3)
    assert wait_until(lambda: bool(robot.link.lost), timeout=5)
    assert Mover(robot).move(2.0, 2.0) == Outcome(2.0, 2.0, True, "")
    assert robot.status()["reconnects"] == 1


def test_a_port_that_never_comes_back_fails_the_move_with_what_to_do(emulators, robots, link_path) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(link=link_path)
    params = quick_params(str(link_path), recover_timeout_s=0.5)
    robot = robots(params)
    emulator.unplug(60.0)
    assert wait_until(lambda: bool(robot.link.lost), timeout=5)
    outcome = Mover(robot).move(2.0, 2.0)
    assert "no such device" in outcome.problem and "check the cable" in outcome.problem


def test_withdraw_during_a_tap_holds_resets_and_lifts_without_alarm(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators()
    params = quick_params(emulator.port, tap_dwell_s=5.0)
    robot = robots(params)
    wait = Mover(robot).start(5.0, 5.0)
    assert wait_until(lambda: emulator.position()[2] < params.z_surface_mm, timeout=10)  # pressing
    robot.withdraw()
    outcome = wait(10)
    assert outcome.problem.startswith("reflex: withdrawn") and not outcome.tapped
    assert_true_pose(outcome, emulator, params)
    assert emulator.position()[2] == params.z_travel_mm  # lifted off
    assert emulator.state == "Idle" and emulator.alarm is None
    assert robot.status()["holds"] == 1 and robot.status()["resets"] == 1


def test_stop_halts_travel_where_it_is(emulators, robots) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(time_scale=1.0)  # real speed: 60 mm at 50 mm/s takes over a second
    params = quick_params(emulator.port)
    robot = robots(params)
    wait = Mover(robot).start(60.0, 0.0, tap=False)
    assert wait_until(lambda: emulator.position()[0] > 5.0, timeout=10)
    robot.stop()
    outcome = wait(10)
    assert outcome.problem.startswith("stopped")
    assert_true_pose(outcome, emulator, params)
    assert 5.0 < outcome.x_mm < 60.0
    assert emulator.state == "Idle" and emulator.alarm is None
    assert emulator.received_lines.count(xy_line(60.0, 0.0, params)) == 1


def test_close_while_moving_stops_the_machine(emulators) -> None:  # type: ignore[no-untyped-def]
    emulator = emulators(time_scale=1.0)
    robot = GrblRobot(quick_params(emulator.port))
    robot.open(MockNode("test"), lambda f: f())
    Mover(robot).start(60.0, 0.0, tap=False)
    assert wait_until(lambda: emulator.position()[0] > 2.0, timeout=10)
    robot.close()
    stopped_at = emulator.position()
    assert stopped_at[0] < 60.0 and emulator.state == "Idle"
    assert not robot.busy
    assert robot.link._reader is not None and not robot.link._reader.is_alive()
