"""The experiments' results as typed models; their JSON is the layout of docs/perception-library.md.

Every result has ``experiment``, ``config``, ``thesis``, ``elapsed_s`` (filled by
:func:`perception.experiments.registry.run`), ``modes`` (curve name -> one :class:`ThresholdRecord` per
threshold) and ``ours`` (the headline figures, beside ``thesis``). :meth:`ExperimentResult.to_json` gives
the JSON object: a field that was never given (an optional record field an experiment does not measure) is
left out, as before the models existed. :func:`load_result` reads a ``<experiment>.json`` back.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from tactile_mw.errors import DataError

Variant = Literal["non-adaptive", "ideal", "adaptive"]
ThresholdLabel = Literal["low", "high"]


class ResultModel(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ThresholdRecord(ResultModel):
    """The means over one curve's trials at one threshold (and alpha or variant for chapters 5-6)."""

    threshold: float
    alpha: float | Literal["adaptive"] | None = None
    variant: Variant | None = None
    angle_error_deg: float
    position_error_mm: float
    reaction_time_taps: float
    capped_fraction: float
    trials: int
    angle_error_deg_median: float | None = None
    reaction_time_taps_median: float | None = None
    edge_reached_fraction: float | None = None
    offset_error_mm: float | None = None
    on_edge_fraction: float | None = None

    def value(self, key: str) -> float:
        """A measured quantity by name (NaN when this record does not have it): for tables of columns."""
        value = getattr(self, key, None)
        return float("nan") if value is None else float(value)


Curves = dict[str, list[ThresholdRecord]]


class ExperimentResult(ResultModel):
    """What every experiment returns."""

    experiment: str = ""
    config: dict[str, Any] = {}
    modes: Curves
    ours: Any
    thesis: dict[str, Any] = {}
    elapsed_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return self.model_dump(exclude_unset=True)

    def headline(self) -> dict[str, Any]:
        """``ours`` as a plain mapping, for the reports' ours-beside-the-thesis tables."""
        ours: dict[str, Any] = self.model_dump(include={"ours"}, exclude_unset=True)["ours"]
        return ours


# --- passive discrimination --------------------------------------------------------------------------------
class ByPosition(ResultModel):
    """Error and reaction time per start position class (rows: thresholds), and the best of them."""

    angle_error_deg: list[list[float]]
    reaction_time_taps: list[list[float]]
    best_angle_error_deg: list[float]
    best_threshold: list[float]
    best_position_mm: float
    best_position_index: int
    best_position_error_deg: float
    best_position_threshold: float
    best_position_taps: float


class ClassMap(ResultModel):
    threshold: float
    angle_error_deg: list[list[float]]


class PassiveOurs(ResultModel):
    best_position_mm: float
    best_angle_error_deg: float
    at_threshold: float
    reaction_time_taps: float


class PassiveDiscriminationResult(ExperimentResult):
    by_position: dict[str, ByPosition]
    class_map: dict[str, ClassMap]
    position_centres_mm: list[float]
    angles_deg: list[float]
    trials_per_class: int
    ours: PassiveOurs


# --- active discrimination ---------------------------------------------------------------------------------
class PassiveAgainstActive(ResultModel):
    """The best errors of passive and active perception over the thresholds."""

    passive_angle_error_deg: float
    active_angle_error_deg: float
    passive_position_error_mm: float
    active_position_error_mm: float


class ActiveOurs(PassiveAgainstActive):
    taps_to_minimum_error: float


class ActiveDiscriminationResult(ExperimentResult):
    ours: ActiveOurs


# --- edge detection ----------------------------------------------------------------------------------------
class EdgeExample(ResultModel):
    threshold: float
    paths_mm: list[list[float]]
    edge_reached_fraction: float
    reaction_time_taps: float


class EdgeOurs(ResultModel):
    low_threshold_taps: dict[str, float]
    high_threshold_taps: dict[str, float]
    edge_reached_high: dict[str, float]
    edge_reached_low: dict[str, float]


def panel_key(mode: str, label: ThresholdLabel) -> str:
    """The JSON key of a (mode, low/high threshold) panel: written and read here only."""
    return f"{mode}-{label}"


class EdgeDetectionResult(ExperimentResult):
    examples: dict[str, EdgeExample]
    edge_region_mm: list[float]
    position_centres_mm: list[float]
    ours: EdgeOurs

    def example(self, mode: str, label: ThresholdLabel) -> EdgeExample:
        return self.examples[panel_key(mode, label)]


# --- contour following -------------------------------------------------------------------------------------
class ContourPanel(ResultModel):
    """One traced run (Fig. 4.7/4.8): the poses of every tap, of every decision, and its means."""

    threshold: float
    taps: list[list[list[float]]]
    decisions: list[list[float]]
    angle_error_deg: float
    reaction_time_taps: float


class ContourPaths(ResultModel):
    outline: list[list[float]]
    band_mm: list[float]
    shape: str
    line_angle_deg: float | None
    panels: dict[str, ContourPanel]

    def panel(self, mode: str, label: ThresholdLabel) -> ContourPanel:
        return self.panels[panel_key(mode, label)]


class ContourObject(ResultModel):
    modes: Curves
    runs: int


class ContourOurs(PassiveAgainstActive):
    active_best_angle_taps: float


class ContourFollowingResult(ExperimentResult):
    objects: dict[str, ContourObject]
    paths: dict[str, ContourPaths]
    step_mm: float
    circle_radius_mm: float
    ours: ContourOurs


# --- chapters 5-6 ------------------------------------------------------------------------------------------
class StrategyObjectFields(ResultModel):
    """Where the chapter 5-6 runs happened."""

    object: str
    landing: str | None
    circle_radius_mm: float
    step_mm: float
    delta_classes: int
    runs: int


class SweepOurs(ResultModel):
    best_angle_error_deg: float
    best_alpha: float
    best_threshold: float
    best_reaction_time_taps: float
    best_position_error_mm: float
    chapter4_angle_error_deg: float
    chapter4_position_error_mm: float
    mean_reaction_time_taps_by_alpha: dict[str, float]
    best_angle_error_deg_by_alpha: dict[str, float]


class SweepResult(ExperimentResult, StrategyObjectFields):
    """``smc1`` and ``smc2``: ``modes.active``, one record per (alpha, threshold), alpha-major."""

    strategy: str
    alphas: list[float]
    ours: SweepOurs

    def curve(self, alpha: float) -> list[ThresholdRecord]:
        return [record for record in self.modes["active"] if record.alpha == alpha]


class AlongExploration(ResultModel):
    """Per threshold (rows) and exploration step (columns): means over the runs."""

    thresholds: list[float]
    forward_model_error_deg: list[list[float]]
    alpha: list[list[float]]
    delta_correct_at_end: list[float]
    delta_correct_late: list[float]
    working_thresholds: list[float]


class AdaptiveOurs(ResultModel):
    angle_error_deg: float
    at_threshold: float
    reaction_time_taps: float
    position_error_mm: float
    ideal_alpha: float
    ideal_angle_error_deg: float
    non_adaptive_angle_error_deg: float
    delta_correct_at_end: float
    delta_correct_late: float
    alpha_at_step_10: float
    alpha_at_end: float


class AdaptiveResult(ExperimentResult, StrategyObjectFields):
    """``modes.smc1`` and ``modes.smc2``: one record per (variant, threshold)."""

    late_fraction: float
    angle_step_deg: float
    along_exploration: dict[str, AlongExploration]
    ours: dict[str, AdaptiveOurs]

    def curve(self, strategy: str, variant: Variant) -> list[ThresholdRecord]:
        return [record for record in self.modes[strategy] if record.variant == variant]


# --- information gain --------------------------------------------------------------------------------------
class TapPositions(ResultModel):
    mean_tap_position_mm: float
    tap_position_sd_mm: float


class PolicyPair(ResultModel):
    fixation: float
    infogain: float


class InfogainOurs(ResultModel):
    """The best errors, and reaction times and errors at thresholds 0.5, 0.9, 0.99 (those studied), as
    ``reaction_time_taps_at_<t>`` and ``angle_error_deg_at_<t>``."""

    model_config = ConfigDict(extra="allow")

    fixation_best_angle_error_deg: float
    infogain_best_angle_error_deg: float


class InfogainResult(ExperimentResult):
    tap_positions: dict[str, TapPositions]
    fixation_mm: float
    ours: InfogainOurs


RESULT_MODELS: dict[str, type[ExperimentResult]] = {
    "passive-discrimination": PassiveDiscriminationResult,
    "active-discrimination": ActiveDiscriminationResult,
    "edge-detection": EdgeDetectionResult,
    "contour-following": ContourFollowingResult,
    "smc1": SweepResult,
    "smc2": SweepResult,
    "adaptive": AdaptiveResult,
    "infogain": InfogainResult,
}


def load_result(path: Path) -> ExperimentResult:
    """A ``<experiment>.json`` written by ``tmw experiment``, as its model."""
    try:
        data = json.loads(path.read_text())
        model = RESULT_MODELS[data["experiment"]]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise DataError(f"{path}: not an experiment result ({error})") from None
    return model.model_validate(data)
