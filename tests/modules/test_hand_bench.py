"""The hand benchmark's application, run small: a whole hand's taps through one tactile_sensor process come
back sliced, each with the pose of its own command, well within the pose wait. Its motor-state input was
once left unconnected, and every tap waited out ``pose_wait_s`` unseen (bench/hand.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.hand import FINGERS, measure_module
from modules.tactile_sensor.module import TactileSensorConfig

TAPS = 20


@pytest.mark.slow
def test_every_hand_tap_comes_back_sliced_with_its_own_pose(tmp_path: Path) -> None:
    measured = measure_module(tmp_path, flood_taps=TAPS, rest_s=0.2)
    assert measured["taps_received"] == measured["taps_sent"] == TAPS
    assert measured["taps_with_their_pose"] == TAPS
    assert measured["sliced_rows"] == [12 * len(FINGERS)]
    # A tap that waited for a pose that never came would take the whole wait.
    pose_wait_ms = TactileSensorConfig().pose_wait_s * 1000
    assert measured["hand_tap_to_sliced_tap"]["median_ms"] < pose_wait_ms / 4
