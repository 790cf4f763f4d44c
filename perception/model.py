"""The measurement model (thesis eq. 3.4) and the log likelihood of a tap (eq. 3.5).

For every class c = (angle, position) and taxel k, a histogram of the training samples over ``n_bins``
uniform bins of the 0..255 range, normalised to P(b | c, k). The log likelihood of a tap z is the *mean*
over its taxels and samples of log P(b_k(j) | c, k) (eq. 3.5 divides by N_samples x N_taxels): the thesis's
likelihood is a geometric mean per sample, which tempers each tap's evidence and is why decisions take a
handful of taps rather than one.

Histogram floor. Eq. 3.4 leaves empty bins at probability 0, whose log is -inf: one unseen value would rule a
class out for ever. We add a small floor of probability to every bin and renormalise:
``P = (h / n + floor) / (1 + n_bins * floor)``. The default floor, 1e-6 per bin (log = -13.8), keeps the
evidence of the histograms; a large one (a pseudo-count of 1 per bin, about 2e-3 with 500 samples) flattens
the likelihood and slows decisions several-fold (the calibration report measures this).

Binning. Value v in 0..255 falls in bin ``v * n_bins // 256``: ``n_bins`` equal-width bins over the 256
possible values (with 100 bins, each holds 2 or 3 values), computed exactly in integers.

Speed. A tap has only a few distinct (taxel, bin) pairs (about 175 of 1200), so its log likelihood over all
classes is a dot product of those pairs' counts with the matching rows of log P stored (taxel x bin,
class): one small gather and product, not a loop over classes. The rows are stored as float32, which halves
the gather; the result is good to about 1e-6 nats, far below any difference a decision turns on, and is the
float32 belief arithmetic of :mod:`perception.bayes` anyway.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from perception.dataset import TactileDataset, class_spacing_mm
from tactile_mw.errors import ConfigError, DataError

FloatArray = npt.NDArray[np.float64]

DEFAULT_BINS = 100
DEFAULT_FLOOR = 1e-6


def bin_lookup(n_bins: int) -> npt.NDArray[np.int64]:
    """The bin of every 8-bit value: ``v * n_bins // 256``."""
    if isinstance(n_bins, bool) or not isinstance(n_bins, int) or not 1 <= n_bins <= 256:
        raise ConfigError(f"n_bins: must be an integer in 1..256, got {n_bins!r}")
    return (np.arange(256, dtype=np.int64) * n_bins) // 256


@dataclass(frozen=True, eq=False)
class MeasurementModel:
    """Histogram likelihoods of every class, trained from one dataset.

    ``log_prob`` has shape (n_angles, n_positions, n_taxels, n_bins). The class grid (angles, position
    centres) is kept so that decisions can be reported in degrees and millimetres.
    """

    log_prob: FloatArray
    angles_deg: FloatArray
    position_centres_mm: FloatArray
    n_samples: int
    floor: float
    _rows: npt.NDArray[np.float32] = field(init=False, repr=False)
    _lookup: npt.NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.log_prob.ndim != 4:
            raise DataError("log_prob: shape must be (n_angles, n_positions, n_taxels, n_bins)")
        n_angles, n_positions, n_taxels, n_bins = self.log_prob.shape
        if self.angles_deg.shape != (n_angles,) or self.position_centres_mm.shape != (n_positions,):
            raise DataError("angles_deg/position_centres_mm: must match log_prob's first two axes")
        # (taxel * n_bins + bin, class): the rows a tap's (taxel, bin) pairs select, contiguous per row.
        table = self.log_prob.reshape(n_angles * n_positions, n_taxels * n_bins).T
        object.__setattr__(self, "_rows", np.ascontiguousarray(table, dtype=np.float32))
        object.__setattr__(self, "_lookup", bin_lookup(n_bins))

    # --- construction --------------------------------------------------------------------------------
    @classmethod
    def from_dataset(
        cls, train: TactileDataset, *, n_bins: int = DEFAULT_BINS, floor: float = DEFAULT_FLOOR
    ) -> MeasurementModel:
        """Train eq. 3.4 from every tap of ``train``: one histogram per class and taxel."""
        if not (isinstance(floor, int | float) and np.isfinite(floor) and floor > 0.0):
            raise ConfigError(f"floor: must be a positive probability per bin, got {floor!r}")
        lookup = bin_lookup(n_bins)
        n_angles, n_positions = train.n_angles, train.n_positions
        n_taxels = train.n_taxels
        # (angle, position, tap-in-class, taxel, sample) -> counts per (angle, position, taxel, bin)
        taps = train.taps.reshape(n_angles, n_positions, train.taps_per_position, n_taxels, train.n_samples)
        bins = lookup[taps]
        cell = (
            np.arange(n_angles * n_positions).reshape(n_angles, n_positions, 1, 1, 1) * n_taxels
        ) + np.arange(n_taxels).reshape(1, 1, 1, n_taxels, 1)
        flat = (cell * n_bins + bins).ravel()
        counts = np.bincount(flat, minlength=n_angles * n_positions * n_taxels * n_bins).astype(np.float64)
        counts = counts.reshape(n_angles, n_positions, n_taxels, n_bins)
        samples = train.taps_per_position * train.n_samples
        prob = (counts / samples + floor) / (1.0 + n_bins * floor)
        return cls(
            log_prob=np.log(prob),
            angles_deg=train.angles_deg.copy(),
            position_centres_mm=train.position_centres_mm,
            n_samples=train.n_samples,
            floor=float(floor),
        )

    # --- sizes -----------------------------------------------------------------------------------------
    @property
    def n_angles(self) -> int:
        return int(self.log_prob.shape[0])

    @property
    def n_positions(self) -> int:
        return int(self.log_prob.shape[1])

    @property
    def n_taxels(self) -> int:
        return int(self.log_prob.shape[2])

    @property
    def n_bins(self) -> int:
        return int(self.log_prob.shape[3])

    @property
    def class_shape(self) -> tuple[int, int]:
        return (self.n_angles, self.n_positions)

    @property
    def position_width_mm(self) -> float:
        """Spacing of the position classes; 0 with a single position class."""
        return class_spacing_mm(self.position_centres_mm)

    @property
    def nbytes(self) -> int:
        """Memory held by the model's tables."""
        return int(self.log_prob.nbytes + self._rows.nbytes)

    # --- likelihood ------------------------------------------------------------------------------------
    def check_tap(self, tap: npt.ArrayLike) -> npt.NDArray[np.uint8]:
        """Validate one tap: uint8 (or integers in 0..255) of shape (n_taxels, n_samples)."""
        array = np.asarray(tap)
        expected = (self.n_taxels, self.n_samples)
        if array.shape != expected:
            raise DataError(f"tap: shape must be {expected} (taxels, samples), got {array.shape}")
        if array.dtype != np.uint8:
            if array.dtype.kind not in "iu" or (array.size and (array.min() < 0 or array.max() > 255)):
                raise DataError(f"tap: values must be uint8 counts 0..255, got dtype {array.dtype}")
            array = array.astype(np.uint8)
        return array

    def log_likelihood(self, tap: npt.ArrayLike) -> FloatArray:
        """Eq. 3.5 for one tap over every class: shape (n_angles, n_positions)."""
        array = self.check_tap(tap)
        keys = (self._lookup[array] + (np.arange(self.n_taxels) * self.n_bins)[:, None]).ravel()
        counts = np.bincount(keys, minlength=self.n_taxels * self.n_bins)
        present = np.flatnonzero(counts)
        total = counts[present].astype(np.float32) @ self._rows[present]
        return np.asarray(total, dtype=np.float64).reshape(self.class_shape) / array.size

    def log_likelihood_table(self, dataset: TactileDataset) -> npt.NDArray[np.float32]:
        """Eq. 3.5 for every tap of ``dataset`` against every class: (n_angles, n_taps, n_classes), float32.

        This is the fixed table a Monte Carlo over a test set reads instead of recomputing likelihoods.
        Each row is :meth:`log_likelihood` itself rounded to float32, the belief type of
        :mod:`perception.bayes`, so the table and the stepwise path agree to the last bit.
        """
        if (dataset.n_taxels, dataset.n_samples) != (self.n_taxels, self.n_samples):
            raise DataError(
                f"taps: the dataset's taps are {dataset.n_taxels} x {dataset.n_samples} but the model was "
                f"trained on {self.n_taxels} x {self.n_samples}"
            )
        table = np.empty(
            (dataset.n_angles, dataset.n_taps, self.n_angles * self.n_positions), dtype=np.float32
        )
        for angle in range(dataset.n_angles):
            for tap in range(dataset.n_taps):
                table[angle, tap] = self.log_likelihood(dataset.taps[angle, tap]).ravel()
        return table
