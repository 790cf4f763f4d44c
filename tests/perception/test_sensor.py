"""The synthetic fingertip: shapes, determinism, and the physics the calibration relies on."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perception.sensor import FingertipSensor, SensorParams, SessionCondition, synthesize_pair
from tactile_mw.errors import ConfigError

SMALL = replace(SensorParams(), angle_step_deg=60.0, n_positions=6, taps_per_position=2)


@pytest.fixture(scope="module")
def sensor() -> FingertipSensor:
    return FingertipSensor(rng=np.random.default_rng(3))


def _hold(taps: np.ndarray) -> np.ndarray:
    """Mean of each taxel over the hold phase (samples 20..80 of a default tap)."""
    return taps[..., 20:80].astype(np.float64).mean(axis=-1)


def test_pair_has_the_documented_shapes_and_ranges() -> None:
    train, test = synthesize_pair(SMALL, seed=1)
    for dataset in (train, test):
        assert dataset.taps.shape == (6, 12, 12, 100)
        assert dataset.taps.dtype == np.uint8
        np.testing.assert_allclose(dataset.angles_deg, [0, 60, 120, 180, 240, 300])
        np.testing.assert_allclose(dataset.offsets_mm, np.arange(12) * 1.5)
        assert dataset.taps_per_position == 2
        assert dataset.sample_rate_hz == 50.0
        assert dataset.meta["edge_offset_mm"] == pytest.approx(np.mean([9.0, 10.5]))
    assert train.meta["session"] == "train"
    assert test.meta["session"] == "test"
    assert not np.array_equal(train.taps, test.taps)


def test_default_protocol_is_the_thesis_collection() -> None:
    params = SensorParams()
    assert params.angles_deg.size == 72
    assert params.offsets_mm.size == 90
    assert params.offsets_mm[1] == pytest.approx(0.2)
    assert params.resolved_edge_offset_mm == pytest.approx(9.4)
    assert params.n_samples / params.sample_rate_hz == pytest.approx(2.0)


def test_same_seed_same_data_other_seed_other_data() -> None:
    first, _ = synthesize_pair(SMALL, seed=5)
    again, _ = synthesize_pair(SMALL, seed=5)
    other, _ = synthesize_pair(SMALL, seed=6)
    np.testing.assert_array_equal(first.taps, again.taps)
    assert not np.array_equal(first.taps, other.taps)


def test_single_tap_follows_the_documented_draw_order(sensor: FingertipSensor) -> None:
    one = sensor.tap(30.0, 9.4, np.random.default_rng(11))
    batch = sensor.taps([30.0], [9.4], np.random.default_rng(11))
    np.testing.assert_array_equal(one, batch[0])
    assert one.shape == (12, 100)


def test_tap_is_press_hold_release(sensor: FingertipSensor) -> None:
    tap = sensor.tap(0.0, 0.0, np.random.default_rng(0)).astype(np.float64)
    total = tap.sum(axis=0)
    assert total[:2].max() < 12 * 4  # before contact only noise
    assert total[-1] < 0.15 * total.max()  # released: the foam's lag decays in the last samples
    assert total[15:88].min() > 0.9 * total.max()  # held at depth


def test_flat_looks_the_same_at_every_angle_and_the_air_reads_zero(sensor: FingertipSensor) -> None:
    angles = np.arange(0.0, 360.0, 30.0)
    flat = _hold(sensor.taps(angles, 0.0, np.random.default_rng(0)))
    air = sensor.taps(angles, 17.8, np.random.default_rng(1))
    edge = _hold(sensor.taps(angles, 9.4, np.random.default_rng(2)))
    spread_flat = np.abs(flat - flat.mean(axis=0)).max()
    spread_edge = np.abs(edge - edge.mean(axis=0)).max()
    assert spread_flat < 8.0  # noise and depth jitter only
    assert spread_edge > 10 * spread_flat  # the edge's angle changes the pattern
    assert air.max() <= 6  # noise rarely reaches a few counts


def test_deeper_press_reads_more(sensor: FingertipSensor) -> None:
    shallow = SessionCondition(depth_bias_mm=-0.3)
    deep = SessionCondition(depth_bias_mm=0.3)
    low = _hold(sensor.taps([0.0], [0.0], np.random.default_rng(0), shallow))
    high = _hold(sensor.taps([0.0], [0.0], np.random.default_rng(0), deep))
    assert np.all(high[0, [1, 6, 9]] > low[0, [1, 6, 9]] + 5)


def test_session_condition_draws_are_reproducible(sensor: FingertipSensor) -> None:
    a = sensor.draw_session(np.random.default_rng(4))
    b = sensor.draw_session(np.random.default_rng(4))
    assert a == b
    assert len(a.sensitivity_drift) == 12


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("press_depth_mm", -1.0),
        ("noise_counts", -0.1),
        ("n_positions", 0),
        ("angle_step_deg", 7.0),
        ("relaxation_fraction", 1.0),
        ("hold_time_s", 5.0),
    ],
)
def test_bad_parameters_are_rejected(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match="sensor"):
        replace(SensorParams(), **{field: value})


def test_params_round_trip_through_dict() -> None:
    params = replace(SensorParams(), noise_counts=2.0)
    assert SensorParams.from_dict(params.to_dict()) == params
    with pytest.raises(ConfigError, match="unknown parameter"):
        SensorParams.from_dict({"bogus": 1})
