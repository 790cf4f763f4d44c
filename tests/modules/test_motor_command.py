"""Motor command's safety logic with the sim robot, in memory: limits, reflexes, duplicates, watchdog."""

from __future__ import annotations

import math
from typing import Any

import pytest

from modules.messages import MotorState, MoveCommand, Reflex, RobotReply, RobotRequest
from modules.motor_command import MotorCommand
from tactile_mw.errors import ConfigError
from tactile_mw.module import build_module
from tactile_mw.testing import MockBus, MockRuntime
from tests.conftest import wait_until


class FakeWorld:
    """Stands in for sim_world's robot RPC; records what was executed."""

    def __init__(self) -> None:
        self.executed: list[RobotRequest] = []
        self.x = self.y = 0.0

    def __call__(self, request: RobotRequest) -> RobotReply:
        self.executed.append(request)
        if request.to_x_mm is not None and request.to_y_mm is not None:
            self.x, self.y = request.to_x_mm, request.to_y_mm
        else:
            theta = math.radians(request.direction_deg)
            self.x += request.distance_mm * math.cos(theta)
            self.y += request.distance_mm * math.sin(theta)
        return RobotReply(x_mm=self.x, y_mm=self.y, tapped=request.tap)


def motor(**config: Any) -> tuple[MockRuntime, FakeWorld]:
    world = FakeWorld()
    bus = MockBus()
    bus.rpc["/sim_world/robot"] = world
    return MockRuntime(build_module(MotorCommand, config), bus), world


def states(runtime: MockRuntime) -> list[MotorState]:
    return runtime.outputs("state")


def settle(runtime: MockRuntime, predicate) -> None:  # type: ignore[no-untyped-def]
    assert wait_until(lambda: runtime.pump() >= 0 and predicate(), 5.0)


def test_moves_are_executed_in_order_and_reported() -> None:
    runtime, world = motor()
    runtime.feed("commands", MoveCommand(command_id=1, to_x_mm=1.0, to_y_mm=2.0))
    runtime.feed("commands", MoveCommand(command_id=2, distance_mm=1.0, direction_deg=0.0, tap=False))
    settle(runtime, lambda: len(world.executed) == 2 and states(runtime)[-1].status == "arrived")
    assert [(r.to_x_mm, r.distance_mm, r.tap) for r in world.executed] == [
        (1.0, 0.0, True),
        (None, 1.0, False),
    ]
    assert [s.status for s in states(runtime)] == ["moving", "tapped", "moving", "arrived"]
    assert (states(runtime)[-1].x_mm, states(runtime)[-1].y_mm) == (2.0, 2.0)


def test_a_move_outside_the_workspace_is_refused_not_executed() -> None:
    runtime, world = motor(workspace={"x_min_mm": -5, "x_max_mm": 5, "y_min_mm": -5, "y_max_mm": 5})
    runtime.feed("commands", MoveCommand(command_id=1, distance_mm=6.0, direction_deg=90.0))
    runtime.feed("commands", MoveCommand(command_id=2, to_x_mm=50.0, to_y_mm=50.0))
    settle(runtime, lambda: len(states(runtime)) == 2)
    assert world.executed == []
    refused = states(runtime)
    assert [s.status for s in refused] == ["refused", "refused"]
    assert "outside the workspace" in refused[0].detail and "not executed" in refused[0].detail
    assert runtime.command("status").data["refused"] == 2


def test_repeated_command_ids_are_not_executed_twice() -> None:
    runtime, world = motor()
    for cid in (1, 1, 2, 1):
        runtime.feed("commands", MoveCommand(command_id=cid, distance_mm=1.0))
    settle(runtime, lambda: len(world.executed) == 2 and not runtime.module.robot.busy)
    assert runtime.command("status").data["duplicates"] == 2


def test_a_reflex_preempts_a_move_in_flight_and_drops_the_queue() -> None:
    runtime, world = motor(backend={"id": "sim", "params": {"tap_duration_s": 30.0}})
    runtime.feed("commands", MoveCommand(command_id=1, distance_mm=1.0))
    runtime.feed("commands", MoveCommand(command_id=2, distance_mm=1.0))
    assert runtime.module.robot.busy
    runtime.feed("reflexes", Reflex(pressure=255.0, taxel=3, command_id=1))
    settle(runtime, lambda: not runtime.module.robot.busy)
    assert world.executed == [], "the tap in flight never reached the world"
    assert states(runtime)[-1].status == "withdrawn" and "taxel 3" in states(runtime)[-1].detail
    runtime.feed("commands", MoveCommand(command_id=3, distance_mm=0.5, tap=False))
    settle(runtime, lambda: len(world.executed) == 1)
    assert states(runtime)[-1].x_mm == 0.5, "the aborted move did not change the pose"


def test_the_watchdog_stops_a_motion_when_commands_cease() -> None:
    runtime, world = motor(watchdog_s=0.05, backend={"id": "sim", "params": {"tap_duration_s": 30.0}})
    runtime.feed("commands", MoveCommand(command_id=1, distance_mm=1.0))
    assert wait_until(lambda: (runtime.tick(), states(runtime)[-1].status == "stopped")[1], 5.0)
    assert "watchdog" in states(runtime)[-1].detail and world.executed == []
    settle(runtime, lambda: not runtime.module.robot.busy)


def test_unknown_backend_fails_at_load_with_the_known_names() -> None:
    with pytest.raises(
        ConfigError, match=r"robot backend 'gantry' doesn't exist.*Known: grbl, kinematic, sim"
    ):
        build_module(MotorCommand, {"backend": {"id": "gantry"}})
    with pytest.raises(ConfigError, match=r"speed_mm_s"):
        build_module(MotorCommand, {"backend": {"id": "sim", "params": {"speed_mm_s": -1}}})
    with pytest.raises(ConfigError, match="workspace"):
        build_module(MotorCommand, {"workspace": {"x_min_mm": 5, "x_max_mm": 1}})
