"""The thesis modules connected from outside: ports under their configured names, backends fed by the
module's own inputs."""

from __future__ import annotations

import numpy as np
import pytest

from modules.messages import MotorState, RobotReply, RobotRequest, SkinTap
from modules.sim_world.module import SimWorld
from modules.tactile_sensor import TactileSensor
from tactile_mw.errors import ModuleError
from tactile_mw.messages import encode
from tactile_mw.module import build_module
from tactile_mw.testing import MockBus, MockRuntime


def test_sim_world_serves_its_robot_under_its_configured_name() -> None:
    bus = MockBus()
    MockRuntime(
        build_module(SimWorld, {"name": "left_world", "object": {"kind": "line", "angle_deg": 0.0}}), bus
    )
    assert "/left_world/robot" in bus.rpc and "/sim_world/robot" not in bus.rpc
    reply = bus.rpc["/left_world/robot"](RobotRequest(command_id=1, to_x_mm=0.0, to_y_mm=0.0, tap=True))
    bus.pump()
    assert isinstance(reply, RobotReply) and reply.tapped
    assert len(bus.frames["/left_world/skin"]) == 1


def test_the_sim_sensor_reads_the_skin_it_is_connected_to() -> None:
    """tactile_sensor's world_skin input, connected to left_world/skin, hands each tap to the sim
    backend; nothing arrives from the default /sim_world/skin."""
    bus = MockBus()
    config = {"inputs": {"world_skin": "left_world/skin", "motor_state": None}}
    sensor = MockRuntime(build_module(TactileSensor, config), bus)
    taxels = np.zeros((12, 100), np.uint8)
    taxels[3, 40] = 50
    bus.deliver("/sim_world/skin", encode(SkinTap(taxels=taxels), seq=1, stamp=1.0))
    bus.deliver("/left_world/skin", encode(SkinTap(taxels=taxels), seq=1, stamp=1.0))
    sensor.pump()
    (tap,) = sensor.outputs("taps")
    assert tap.max_pressure == 50.0 and tap.contact
    with pytest.raises(ModuleError, match="'motor_state' is not an input"):
        sensor.feed("motor_state", MotorState(command_id=1, status="tapped", x_mm=0.0, y_mm=0.0))
