"""Calibration from the training set: the model's hyper-parameters chosen by cross-validation.

A lab's own fingertip differs from the synthetic one in noise, range and contact shape, so the defaults
(100 histogram bins, a 1e-6 floor, the fixation point nearest the edge-under-the-centre offset, a cap of 20
taps) need not suit it. :func:`calibrate` picks them from the **training session alone**: its taps are split
into folds by their index within each class (every class keeps the same share of taps in every fold), the
model is trained on all folds but one and active perception is simulated on the one held out, at the
threshold the lab intends to run. The test session is never read.

The search is in three stages, each keeping the choices of the one before:

1. the histogram (bins, then floor at the best bins), with the default fixation point and a generous cap;
2. the fixation point, over every position class;
3. the tap cap: the smallest that loses nothing against the largest tried.

A candidate replaces the default only when it beats it by more than one paired standard error over the
same held-out trials (every candidate sees the same starts and the same tap draws), so noise alone never
moves a value. The chosen values, the default's score and every candidate's are written to a small JSON
file (:func:`save_calibration`) that ``tmw experiment --calibration`` and the live ``active_perception``
module read.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from perception.dataset import TactileDataset
from perception.exploration import DEFAULT_MAX_TAPS, fixation_target_mm
from perception.model import DEFAULT_BINS, DEFAULT_FLOOR, MeasurementModel
from perception.montecarlo import Decisions, Trajectories, decisions_at, random_starts, simulate_trajectories
from tactile_mw.errors import ConfigError, DataError

CALIBRATION_FORMAT: Literal["tmw-calibration/1"] = "tmw-calibration/1"
BIN_CANDIDATES = (25, 50, 100, 200)
FLOOR_CANDIDATES = (1e-8, 1e-6, 1e-4, 1e-3)
CAP_CANDIDATES = (DEFAULT_MAX_TAPS, 30, 50)
DEFAULT_FOLDS = 5
DEFAULT_TRIALS = 2000


Stage = Literal["histogram", "target", "cap"]


class CalibrationScore(BaseModel):
    """Active perception on the held-out folds: means over every held-out trial."""

    model_config = ConfigDict(extra="forbid")

    angle_error_deg: float
    position_error_mm: float
    taps: float
    capped: float = Field(description="share of trials that reached the tap cap")


class Candidate(BaseModel):
    """One setting tried, with its held-out score."""

    model_config = ConfigDict(extra="forbid")

    stage: Stage
    n_bins: int
    floor: float
    target_position_mm: float
    max_taps: int
    score: CalibrationScore


class Calibration(BaseModel):
    """The chosen hyper-parameters and how they were found (the file ``tmw dataset calibrate`` writes)."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["tmw-calibration/1"] = CALIBRATION_FORMAT
    n_bins: int = Field(ge=1, le=256)
    floor: float = Field(gt=0.0, lt=1.0)
    target_position_mm: float
    max_taps: int = Field(ge=1)
    threshold: float = Field(ge=0.0, le=1.0, description="the belief threshold it was calibrated at")
    train: str = Field(description="the training file, as given")
    train_sha256: str = Field(description="digest of the training taps, to notice a different session")
    folds: int
    trials: int
    seed: int
    held_out: CalibrationScore = Field(description="the chosen values, on the held-out folds")
    default: CalibrationScore = Field(description="today's defaults, on the same held-out trials")
    taps_budget: float | None = Field(description="the held-out mean taps the search could spend; null: any")
    searched: list[Candidate]

    def build_model(self, train: TactileDataset) -> MeasurementModel:
        """The measurement model with the calibrated histogram."""
        return MeasurementModel.from_dataset(train, n_bins=self.n_bins, floor=self.floor)


@dataclass(frozen=True)
class Setting:
    n_bins: int
    floor: float
    target_position_mm: float
    max_taps: int


def taps_digest(dataset: TactileDataset) -> str:
    return hashlib.sha256(np.ascontiguousarray(dataset.taps).tobytes()).hexdigest()


# --- folds --------------------------------------------------------------------------------------------------
def fold_of_taps(train: TactileDataset, folds: int) -> npt.NDArray[np.int64]:
    """The fold of every tap: its index within its position class, modulo ``folds``."""
    tpp = train.taps_per_position
    if tpp < 2:
        raise ConfigError(
            "train: calibration holds taps out within each class, so it needs at least 2 taps per position "
            f"class; this session has {tpp}. Collect more taps per class, or keep the defaults"
        )
    if isinstance(folds, bool) or not isinstance(folds, int) or not 2 <= folds <= tpp:
        raise ConfigError(f"folds: must be an integer in 2..{tpp} (taps per position class), got {folds!r}")
    return np.tile(np.arange(tpp), train.n_positions) % folds


def subset(dataset: TactileDataset, taps: npt.NDArray[np.bool_]) -> TactileDataset:
    """The taps selected by ``taps`` (the same number in every position class)."""
    per_class = int(taps.sum()) // dataset.n_positions
    return TactileDataset(
        taps=np.ascontiguousarray(dataset.taps[:, taps]),
        angles_deg=dataset.angles_deg.copy(),
        offsets_mm=dataset.offsets_mm[taps].copy(),
        taps_per_position=per_class,
        sample_rate_hz=dataset.sample_rate_hz,
        meta=dict(dataset.meta),
    )


def out_of_fold_table(
    train: TactileDataset, fold: npt.NDArray[np.int64], n_bins: int, floor: float
) -> npt.NDArray[np.float32]:
    """The likelihood of every training tap under a model trained without its fold.

    Every tap is then scored as unseen data, while the simulation still draws from every tap of a class, as
    a test session would: holding one fold out as the only taps to draw from would repeat the same few taps
    and reward models that are merely smooth.
    """
    table = np.empty((train.n_angles, train.n_taps, train.n_classes), dtype=np.float32)
    for f in np.unique(fold):
        held = fold == f
        model = MeasurementModel.from_dataset(subset(train, ~held), n_bins=n_bins, floor=floor)
        table[:, held] = model.log_likelihood_table(subset(train, held))
    return table


# --- scoring ------------------------------------------------------------------------------------------------
def _capped(trajectories: Trajectories, cap: int) -> Trajectories:
    """The trials as if stopped after ``cap`` taps."""
    return replace(
        trajectories,
        belief=trajectories.belief[:, :cap],
        angle_index=trajectories.angle_index[:, :cap],
        position_index=trajectories.position_index[:, :cap],
        true_position=trajectories.true_position[:, :cap],
        last_tap=np.minimum(trajectories.last_tap, cap - 1),
    )


class Scorer:
    """Held-out decisions of a setting: tables cached by histogram, trajectories by (histogram, target).

    Every setting sees the same starts and tap draws, so settings are compared trial by trial.
    """

    def __init__(
        self,
        train: TactileDataset,
        fold: npt.NDArray[np.int64],
        threshold: float,
        trials: int,
        max_cap: int,
        seed: int,
    ) -> None:
        self.train = train
        self.fold = fold
        self.threshold = threshold
        self.geometry = MeasurementModel.from_dataset(train)
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        self.start_angle, self.start_position, self.uniforms = random_starts(
            self.geometry, rng, trials, max_cap
        )
        self._tables: dict[tuple[int, float], npt.NDArray[np.float32]] = {}
        self._runs: dict[tuple[int, float, float], Trajectories] = {}
        self._decisions: dict[Setting, Decisions] = {}

    def table(self, n_bins: int, floor: float) -> npt.NDArray[np.float32]:
        if (n_bins, floor) not in self._tables:
            self._tables[(n_bins, floor)] = out_of_fold_table(self.train, self.fold, n_bins, floor)
        return self._tables[(n_bins, floor)]

    def decisions(self, setting: Setting) -> Decisions:
        if setting not in self._decisions:
            self._decisions[setting] = self._decide(setting)
        return self._decisions[setting]

    def _decide(self, setting: Setting) -> Decisions:
        key = (setting.n_bins, setting.floor, setting.target_position_mm)
        if key not in self._runs:
            self._runs[key] = simulate_trajectories(
                self.geometry,
                self.table(setting.n_bins, setting.floor),
                self.train,
                self.start_angle,
                self.start_position,
                uniforms=self.uniforms,
                mode="active",
                target_position_mm=setting.target_position_mm,
                stop_threshold=self.threshold,
            )
        capped = _capped(self._runs[key], setting.max_taps)
        return decisions_at(capped, self.threshold, self.geometry, self.train)

    def errors(self, setting: Setting) -> npt.NDArray[np.float64]:
        """Every held-out trial's angle error (paired across settings)."""
        return np.asarray(self.decisions(setting).angle_error_deg, dtype=np.float64)

    def score(self, setting: Setting) -> CalibrationScore:
        decisions = self.decisions(setting)
        return CalibrationScore(
            angle_error_deg=float(decisions.angle_error_deg.mean()),
            position_error_mm=float(decisions.position_error_mm.mean()),
            taps=float(decisions.taps.mean()),
            capped=float(decisions.capped.mean()),
        )


def clearly_better(candidate: npt.NDArray[np.float64], incumbent: npt.NDArray[np.float64]) -> bool:
    """Lower mean error by more than one paired standard error."""
    difference = candidate - incumbent
    standard_error = (
        float(difference.std(ddof=1)) / math.sqrt(difference.size) if difference.size > 1 else 0.0
    )
    return float(difference.mean()) < -standard_error


# --- the search ---------------------------------------------------------------------------------------------
class Search:
    """The staged search: each stage keeps the incumbent unless a candidate within the taps budget clearly
    beats it."""

    def __init__(self, scorer: Scorer, taps_budget: float | None) -> None:
        self.scorer = scorer
        self.taps_budget = taps_budget
        self.tried: list[Candidate] = []

    def affordable(self, setting: Setting) -> bool:
        return self.taps_budget is None or self.scorer.score(setting).taps <= self.taps_budget

    def best(self, incumbent: Setting, candidates: Sequence[Setting], stage: Stage) -> Setting:
        for setting in candidates:
            self.tried.append(Candidate(stage=stage, **vars(setting), score=self.scorer.score(setting)))
        within = [s for s in candidates if self.affordable(s)]
        if not within:
            return incumbent
        best = min(within, key=lambda s: float(self.scorer.errors(s).mean()))
        if not self.affordable(incumbent):
            return best
        return best if clearly_better(self.scorer.errors(best), self.scorer.errors(incumbent)) else incumbent

    def smallest_lossless_cap(self, chosen: Setting, caps: Sequence[int]) -> Setting:
        """The smallest cap not clearly less accurate than the best affordable one: taps beyond it buy
        nothing."""
        settings = [replace(chosen, max_taps=cap) for cap in sorted(caps)]
        best = self.best(chosen, settings, "cap")
        return next(
            s for s in settings if not clearly_better(self.scorer.errors(best), self.scorer.errors(s))
        )


def calibrate(
    train: TactileDataset,
    *,
    threshold: float = 0.9,
    folds: int | None = None,
    trials: int = DEFAULT_TRIALS,
    seed: int = 0,
    taps_budget: float | Literal["default"] | None = "default",
    train_name: str = "",
    progress: Callable[[str], None] | None = None,
) -> Calibration:
    """Choose bins, floor, fixation point and tap cap by cross-validation within ``train`` (see the module).

    ``taps_budget`` bounds the held-out mean taps to decision: ``"default"`` (no slower than the defaults),
    a number, or ``None`` (accuracy alone: smoother models then win by deciding later).
    """
    if not 0.0 <= threshold < 1.0:
        raise ConfigError(f"threshold: must be in [0, 1) (1 is never crossed), got {threshold!r}")
    if trials < 10:
        raise ConfigError(f"trials: at least 10 are needed, got {trials!r}")
    n_folds = folds if folds is not None else min(DEFAULT_FOLDS, train.taps_per_position)
    say = progress or (lambda _message: None)
    scorer = Scorer(train, fold_of_taps(train, n_folds), threshold, trials, max(CAP_CANDIDATES), seed)
    default_target = fixation_target_mm(scorer.geometry, train.edge_offset_mm)
    default = Setting(DEFAULT_BINS, DEFAULT_FLOOR, default_target, DEFAULT_MAX_TAPS)
    budget = scorer.score(default).taps if taps_budget == "default" else taps_budget
    if budget is not None and not budget >= 1.0:
        raise ConfigError(f"taps_budget: must be at least 1 tap, got {budget!r}")
    search = Search(scorer, budget)
    say("histogram bins")
    chosen = search.best(default, [replace(default, n_bins=b) for b in BIN_CANDIDATES], "histogram")
    say("histogram floor")
    chosen = search.best(chosen, [replace(chosen, floor=f) for f in FLOOR_CANDIDATES], "histogram")
    say("fixation point")
    targets = [replace(chosen, target_position_mm=float(c)) for c in train.position_centres_mm]
    chosen = search.best(chosen, targets, "target")
    say("tap cap")
    chosen = search.smallest_lossless_cap(chosen, CAP_CANDIDATES)
    return Calibration(
        n_bins=chosen.n_bins,
        floor=chosen.floor,
        target_position_mm=chosen.target_position_mm,
        max_taps=chosen.max_taps,
        threshold=threshold,
        train=train_name,
        train_sha256=taps_digest(train),
        folds=n_folds,
        trials=trials,
        seed=seed,
        held_out=scorer.score(chosen),
        default=scorer.score(default),
        taps_budget=budget,
        searched=search.tried,
    )


# --- the file -----------------------------------------------------------------------------------------------
def save_calibration(calibration: Calibration, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(calibration.model_dump_json(indent=2) + "\n")
    return path


def load_calibration(path: Path, train: TactileDataset | None = None) -> Calibration:
    """Read a calibration file; with ``train``, refuse one made from a different training session."""
    path = Path(path)
    try:
        calibration = Calibration.model_validate(json.loads(path.read_text()))
    except FileNotFoundError:
        raise ConfigError(
            f"calibration: no file {path}; make one with `tmw dataset calibrate TRAIN`"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DataError(
            f"calibration: {path} is not JSON ({error}); make it again with `tmw dataset calibrate`"
        ) from None
    except ValidationError as error:
        first = error.errors()[0]
        field = ".".join(str(part) for part in first["loc"]) or "file"
        raise DataError(
            f"calibration: {path}: {field}: {first['msg']}; make it again with `tmw dataset calibrate`"
        ) from None
    if train is not None and calibration.train_sha256 != taps_digest(train):
        raise ConfigError(
            f"calibration: {path} was made from another training session ({calibration.train or 'unnamed'}); "
            "calibrate this one with `tmw dataset calibrate TRAIN`"
        )
    return calibration
