"""Shared helpers for the perception tests: small datasets, so the suite stays fast on two cores."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perception.dataset import TactileDataset
from perception.model import MeasurementModel
from perception.sensor import SensorParams, synthesize_pair

#: Another fingertip (the chapter 5-6 findings' second data set): noisier depth and counts, wider receptive
#: fields, a blunter edge, a shallower press.
SECOND_SENSOR = replace(
    SensorParams(),
    depth_jitter_mm=0.045,
    receptive_field_mm=1.4,
    edge_concentration=1.6,
    noise_counts=1.5,
    press_depth_mm=2.3,
)
SECOND_SEED = 7

#: A coarse fingertip world (12 angles x 6 positions): the engines' tests run in seconds on it.
SMALL = replace(SensorParams(), angle_step_deg=30.0, n_positions=6, taps_per_position=3)


def small_setup(seed: int = 3) -> tuple[MeasurementModel, TactileDataset, np.ndarray]:
    """A model fitted on SMALL's training set, its test set, and the test set's likelihood table."""
    train, test = synthesize_pair(SMALL, seed=seed)
    model = MeasurementModel.from_dataset(train)
    return model, test, model.log_likelihood_table(test)


@pytest.fixture
def small_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Chunks of 4 trials, so the engines' tests cross chunk boundaries."""
    monkeypatch.setattr("perception.montecarlo.CHUNK", 4)


@pytest.fixture(scope="module")
def setup() -> tuple[MeasurementModel, TactileDataset, np.ndarray]:
    """:func:`small_setup`, made once per test module."""
    return small_setup()


class ReplayRng:
    """Stands in for a Generator whose ``random()`` draws are given (the engine's pre-drawn uniforms)."""

    def __init__(self, values: np.ndarray) -> None:
        self.values = iter(values.tolist())

    def random(self) -> float:
        return next(self.values)


def random_dataset(
    *,
    n_angles: int = 4,
    n_positions: int = 3,
    taps_per_position: int = 2,
    n_taxels: int = 3,
    n_samples: int = 5,
    seed: int = 0,
) -> TactileDataset:
    """A dataset of uniform random counts: valid by the format, meaningless as touch."""
    rng = np.random.default_rng(seed)
    n_taps = n_positions * taps_per_position
    return TactileDataset(
        taps=rng.integers(0, 256, size=(n_angles, n_taps, n_taxels, n_samples), dtype=np.uint8),
        angles_deg=np.linspace(0.0, 360.0, n_angles, endpoint=False),
        offsets_mm=np.arange(n_taps, dtype=np.float64) * 0.5,
        taps_per_position=taps_per_position,
        sample_rate_hz=50.0,
        meta={"source": "random test data"},
    )


@pytest.fixture
def small_dataset() -> TactileDataset:
    return random_dataset()
