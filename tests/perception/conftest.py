"""Shared helpers for the perception tests: small datasets, so the suite stays fast on two cores."""

from __future__ import annotations

import numpy as np
import pytest

from perception.dataset import TactileDataset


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
