"""What every experiment needs, prepared once (datasets, trained model, likelihood table), and the
summaries they share."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from perception.bayes import DecisionVariable
from perception.calibration import Calibration
from perception.dataset import TactileDataset
from perception.episode import fixation_target_mm
from perception.experiments.options import ExperimentOptions
from perception.experiments.results import ThresholdRecord
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.montecarlo import Decisions, Trajectories, simulate_trajectories
from perception.policies import Mode
from tactile_mw.errors import ConfigError


class Progress(Protocol):
    """Where experiments report progress (the CLI draws a rich progress bar)."""

    def start(self, description: str, total: int) -> None: ...

    def advance(self, amount: int) -> None: ...


class Silent:
    """Progress that goes nowhere."""

    def start(self, description: str, total: int) -> None:
        return None

    def advance(self, amount: int) -> None:
        return None


@dataclass
class Context:
    """What every experiment needs, prepared once: datasets, trained model, likelihood table."""

    train: TactileDataset
    test: TactileDataset
    model: MeasurementModel
    table: npt.NDArray[np.float32]
    target_mm: float
    sources: dict[str, str] = field(default_factory=dict)
    calibration: Calibration | None = None
    """The hyper-parameters from ``tmw dataset calibrate`` the model and target were made with, if any."""
    sweeps: dict[tuple[str, ExperimentOptions], list[ThresholdRecord]] = field(default_factory=dict)
    """Chapter 5's alpha sweeps by strategy and options, kept for the adaptive experiment's reference
    curves (it runs them itself when ``smc1``/``smc2`` did not run first in the same process)."""

    def simulate(
        self,
        start_angle: npt.NDArray[np.int64],
        start_position: npt.NDArray[np.int64],
        *,
        uniforms: npt.NDArray[np.floating[Any]],
        mode: Mode,
        stop_threshold: float,
        progress: Callable[[int], None],
        decide_on: DecisionVariable = "angle",
        policy: InformationGainPolicy | None = None,
    ) -> Trajectories:
        """:func:`simulate_trajectories` on this context's model, likelihood table, test set and target."""
        return simulate_trajectories(
            self.model,
            self.table,
            self.test,
            start_angle,
            start_position,
            uniforms=uniforms,
            mode=mode,
            target_position_mm=self.target_mm,
            decide_on=decide_on,
            stop_threshold=stop_threshold,
            policy=policy,
            progress=progress,
        )

    @property
    def memory_bytes(self) -> int:
        return int(self.model.nbytes + self.table.nbytes + self.train.taps.nbytes + self.test.taps.nbytes)

    def edge_region(self) -> tuple[int, int]:
        """The thesis's edge region: position classes 8 to 11 mm around the 9 mm fixation class."""
        target = int(np.argmin(np.abs(self.model.position_centres_mm - self.target_mm)))
        return max(target - 1, 0), min(target + 2, self.model.n_positions - 1)

    def config(self, options: ExperimentOptions) -> dict[str, Any]:
        """The ``config`` of a result: the options and what was prepared."""
        return {
            **{key: value for key, value in asdict(options).items() if key != "thresholds"},
            "thresholds": list(options.thresholds),
            "target_position_mm": self.target_mm,
            "edge_offset_mm": self.test.edge_offset_mm,
            "datasets": self.sources,
            "classes": {"angles": self.model.n_angles, "positions": self.model.n_positions},
            "histogram_floor": self.model.floor,
            "histogram_bins": self.model.n_bins,
            **({"calibration": self._calibration_record()} if self.calibration is not None else {}),
        }

    def _calibration_record(self) -> dict[str, Any]:
        calibration = self.calibration
        if calibration is None:
            return {}
        keys = ("n_bins", "floor", "target_position_mm", "max_taps", "threshold", "train")
        return {key: getattr(calibration, key) for key in keys}


def prepare(
    train: TactileDataset,
    test: TactileDataset,
    sources: dict[str, str] | None = None,
    calibration: Calibration | None = None,
) -> Context:
    """Train the model on ``train`` (with ``calibration``'s histogram and fixation point, if given) and
    tabulate the likelihood of every tap of ``test``."""
    if (train.n_taxels, train.n_samples) != (test.n_taxels, test.n_samples):
        raise ConfigError("train and test: taps must have the same taxels and samples")
    if calibration is None:
        model = MeasurementModel.from_dataset(train)
        target = fixation_target_mm(model, test.edge_offset_mm)
    else:
        model = calibration.build_model(train)
        target = calibration.target_position_mm
    table = model.log_likelihood_table(test)
    return Context(train, test, model, table, target, dict(sources or {}), calibration)


def summarise(decisions: Decisions, on_edge: npt.NDArray[np.bool_] | None = None) -> ThresholdRecord:
    """The record of one threshold's decisions (chapters 3 and 4's Algorithm 1)."""
    record = ThresholdRecord(
        threshold=decisions.threshold,
        angle_error_deg=float(decisions.angle_error_deg.mean()),
        position_error_mm=float(decisions.position_error_mm.mean()),
        reaction_time_taps=float(decisions.taps.mean()),
        angle_error_deg_median=float(np.median(decisions.angle_error_deg)),
        reaction_time_taps_median=float(np.median(decisions.taps)),
        capped_fraction=float(decisions.capped.mean()),
        trials=int(decisions.taps.size),
    )
    if on_edge is not None:
        record.edge_reached_fraction = float(on_edge.mean())
    return record


def best(records: list[ThresholdRecord], key: str = "angle_error_deg") -> ThresholdRecord:
    """The record with the lowest ``key`` (the first of equals)."""
    return min(records, key=lambda record: record.value(key))


def best_errors(modes: dict[str, list[ThresholdRecord]]) -> dict[str, float]:
    """The lowest angle and position errors over the thresholds of the passive and active curves (the
    fields of :class:`perception.experiments.results.PassiveAgainstActive`)."""
    return {
        f"{mode}_{key}": best(modes[mode], key).value(key)
        for mode in ("passive", "active")
        for key in ("angle_error_deg", "position_error_mm")
    }
