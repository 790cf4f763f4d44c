"""The yarp robot backend against a small Cartesian controller on a real YARP RPC port.

Motor command runs with the real backend in a probe process (tests/yarp/module_probe.py); the controller
is tests/yarp/cartesian_server.py, which logs every request it answers.
"""

from __future__ import annotations

import json
from typing import Any

import pytest

from tests.yarp.lab import Helper, YarpLab

pytestmark = [pytest.mark.yarp, pytest.mark.slow]

RPC = "/cartesian/rpc"


def controller(lab: YarpLab, log: str = "controller.log", reach: float = 50.0) -> Helper:
    helper = lab.helper(log, "tests.yarp.cartesian_server", "--port", RPC, "--reach", str(reach))
    helper.wait("ready", timeout=30)
    return helper


def motor(lab: YarpLab, **params: Any) -> Helper:
    backend = {
        "rpc_port": RPC,
        "travel_z_mm": 5.0,
        "tap_z_mm": 0.0,
        "speed_mm_s": 100.0,
        "tap_speed_mm_s": 50.0,
        "poll_s": 0.01,
        "margin_s": 10.0,
        **params,
    }
    config = {"watchdog_s": 60.0, "backend": {"id": "yarp", "params": backend}}
    helper = lab.helper("motor.log", "tests.yarp.module_probe", "motor_command", json.dumps(config))
    helper.wait("started", timeout=60)
    return helper


def move(helper: Helper, command_id: int, x: float, y: float, tap: bool = True) -> None:
    helper.send(
        deliver="/action_generation/moves",  # what motor command reads by default
        type="motor.Move",
        msg={"command_id": command_id, "to_x_mm": x, "to_y_mm": y, "tap": tap},
    )


def moves(server: Helper) -> list[list[Any]]:
    return [e["words"] for e in server.of("request") if e["words"][:1] == ["move"]]


def test_a_tap_command_moves_across_then_down_and_up(yarp_lab: YarpLab) -> None:
    server = controller(yarp_lab)
    robot = motor(yarp_lab)
    move(robot, 1, 10.0, -5.0)
    robot.wait("out", attr="state", command_id=1, status="moving")
    done = robot.wait("out", timeout=30, attr="state", command_id=1)
    assert (done["status"], done["x_mm"], done["y_mm"]) == ("tapped", 10.0, -5.0), done
    assert moves(server) == [
        ["move", 10.0, -5.0, 5.0, 100.0],
        ["move", 10.0, -5.0, 0.0, 50.0],
        ["move", 10.0, -5.0, 5.0, 50.0],
    ]
    move(robot, 2, 12.0, -5.0, tap=False)
    assert robot.wait("out", timeout=30, attr="state", command_id=2, status="arrived")["x_mm"] == 12.0
    assert moves(server)[-1] == ["move", 12.0, -5.0, 5.0, 100.0]


def test_a_refused_move_stops_the_command_with_the_controllers_reason(yarp_lab: YarpLab) -> None:
    controller(yarp_lab, reach=20.0)
    robot = motor(yarp_lab)
    move(robot, 1, 30.0, 0.0)
    robot.wait("out", attr="state", command_id=1, status="moving")
    stopped = robot.wait("out", timeout=30, attr="state", command_id=1, status="stopped")
    assert "refused the move to (30, 0, 5) mm: out of reach" in stopped["detail"]


def test_a_reflex_stops_the_motion_and_lifts_the_fingertip(yarp_lab: YarpLab) -> None:
    server = controller(yarp_lab)
    robot = motor(yarp_lab, speed_mm_s=2.0)  # 20 mm at 2 mm/s: 10 s, time for the reflex to land
    move(robot, 1, 20.0, 0.0)
    robot.wait("out", attr="state", command_id=1, status="moving")
    server.wait("request", timeout=30, words=["done"])
    robot.send(
        deliver="/tactile_sensor/reflex",
        type="tactile.Reflex",
        msg={"pressure": 255.0, "taxel": 3, "command_id": 1},
    )
    withdrawn = robot.wait("out", timeout=30, attr="state", command_id=1, status="withdrawn")
    assert "reflex" in withdrawn["detail"]
    server.wait("request", timeout=30, words=["stop"])
    lift = moves(server)[-1]
    assert lift[3] == 5.0 and lift[1] < 20.0, f"the fingertip should lift where it stopped: {lift}"


def test_a_controller_that_is_gone_ends_the_command_saying_so(yarp_lab: YarpLab) -> None:
    server = controller(yarp_lab)
    robot = motor(yarp_lab)
    move(robot, 1, 1.0, 1.0, tap=False)
    robot.wait("out", timeout=30, attr="state", command_id=1, status="arrived")
    yarp_lab.stop(server.proc)
    move(robot, 2, 2.0, 2.0, tap=False)
    stopped = robot.wait("out", timeout=30, attr="state", command_id=2, status="stopped")
    assert f"the Cartesian controller {RPC}" in stopped["detail"]
    controller(yarp_lab, log="controller-again.log")
    move(robot, 3, 3.0, 3.0, tap=False)
    robot.wait("out", attr="state", command_id=3, status="moving")
    after = robot.wait("out", timeout=30, attr="state", command_id=3)
    assert (after["status"], after["x_mm"]) == ("arrived", 3.0), after
