"""Tactile sensor in memory: reflex before feedback, contact detection, poses by command, segmentation."""

from __future__ import annotations

import numpy as np
import pytest

from modules.messages import MotorState, SkinTap
from modules.tactile_sensor import TactileSensor
from modules.tactile_sensor.yarp_skin import TapSegmenter
from tactile_mw.errors import ConfigError
from tactile_mw.messages import encode
from tactile_mw.module import build_module
from tactile_mw.testing import MockRuntime
from tests.conftest import wait_until


def skin(peak: int, command_id: int = 0) -> SkinTap:
    taxels = np.zeros((12, 100), np.uint8)
    taxels[4, 50] = peak
    return SkinTap(taxels=taxels, command_id=command_id)


def sensor(**config: object) -> MockRuntime:
    return MockRuntime(build_module(TactileSensor, config))


def deliver(runtime: MockRuntime, tap: SkinTap, expected_taps: int) -> None:
    runtime.bus.deliver("/sim_world/skin", encode(tap, seq=1, stamp=1.0))
    assert wait_until(lambda: runtime.pump() >= 0 and len(runtime.outputs("taps")) == expected_taps, 5.0)


def test_contact_and_pose_by_command() -> None:
    runtime = sensor(contact_threshold=20)
    runtime.feed("motor_state", MotorState(command_id=7, status="moving", x_mm=0.0, y_mm=0.0))
    runtime.feed("motor_state", MotorState(command_id=7, status="tapped", x_mm=1.0, y_mm=2.0))
    deliver(runtime, skin(15, command_id=7), 1)
    runtime.bus.deliver("/sim_world/skin", encode(skin(30, command_id=8), seq=2, stamp=1.0))
    assert wait_until(lambda: runtime.pump() >= 0 and len(runtime.module.waiting) == 1, 5.0)
    assert len(runtime.outputs("taps")) == 1, "a tap waits for the pose the robot reports after it"
    runtime.feed("motor_state", MotorState(command_id=8, status="tapped", x_mm=3.0, y_mm=4.0))
    first, second = runtime.outputs("taps")
    assert (first.x_mm, first.y_mm, first.contact, first.max_pressure) == (1.0, 2.0, False, 15.0)
    assert (second.x_mm, second.y_mm, second.contact) == (3.0, 4.0, True)
    assert np.array_equal(second.taxels, skin(30).taxels)
    assert runtime.outputs("reflex") == []
    assert runtime.command("status").data["pose_unknown"] == 0


def test_a_tap_whose_pose_never_comes_goes_out_after_the_wait() -> None:
    runtime = sensor(pose_wait_s=0.0)
    runtime.feed("motor_state", MotorState(command_id=1, status="tapped", x_mm=5.0, y_mm=6.0))
    runtime.bus.deliver("/sim_world/skin", encode(skin(40, command_id=9), seq=1, stamp=1.0))
    assert wait_until(lambda: (runtime.tick(), len(runtime.outputs("taps")) == 1)[1], 5.0)
    (tap,) = runtime.outputs("taps")
    assert (tap.x_mm, tap.y_mm) == (5.0, 6.0) and runtime.command("status").data["pose_unknown"] == 1


def test_dangerous_pressure_sends_the_reflex_before_the_feedback() -> None:
    runtime = sensor(safety_limit=200)
    runtime.bus.deliver("/sim_world/skin", encode(skin(250, command_id=3), seq=1, stamp=1.0))
    assert wait_until(lambda: runtime.pump() >= 0 and len(runtime.outputs("reflex")) == 1, 5.0)
    assert runtime.outputs("taps") == [], "the reflex does not wait for the tap's pose"
    runtime.feed("motor_state", MotorState(command_id=3, status="tapped", x_mm=0.0, y_mm=0.0))
    (reflex,) = runtime.outputs("reflex")
    assert reflex.taxel == 4 and reflex.pressure == 250 and reflex.command_id == 3
    order = [p for p in runtime.bus.order if p.startswith("/tactile_sensor/")]
    assert order == ["/tactile_sensor/reflex", "/tactile_sensor/taps"]


def test_thresholds_are_checked_at_load() -> None:
    with pytest.raises(ConfigError, match="safety_limit must be above contact_threshold"):
        build_module(TactileSensor, {"contact_threshold": 100, "safety_limit": 50})
    with pytest.raises(
        ConfigError, match=r"sensor backend 'skin' doesn't exist.*Known: replay, serial, sim, yarp"
    ):
        build_module(TactileSensor, {"backend": {"id": "skin"}})


def test_segmenter_cuts_a_50hz_stream_into_taps_from_contact_onset() -> None:
    segmenter = TapSegmenter(n_taxels=3, samples=10, pre_samples=2, start_threshold=5)
    frames = [np.zeros(3)] * 5 + [np.array([i, 0, 0], float) + 6 for i in range(12)] + [np.zeros(3)] * 3
    taps = [tap for frame in frames if (tap := segmenter.push(frame)) is not None]
    assert len(taps) == 1
    (tap,) = taps
    assert tap.shape == (3, 10) and tap.dtype == np.uint8
    assert tap[0, :2].tolist() == [0, 0] and tap[0, 2:].tolist() == [6, 7, 8, 9, 10, 11, 12, 13]
