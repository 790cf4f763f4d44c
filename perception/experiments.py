"""The offline experiments of thesis chapters 3 to 6 (and one beyond), as functions returning JSON.

=========================  ==============================================================  =============
name                       what                                                            thesis
=========================  ==============================================================  =============
passive-discrimination     passive perception over every class, error by position class    Fig. 3.12
active-discrimination      passive vs active against threshold and reaction time           Fig. 3.14-15
edge-detection             Algorithm 1, passive vs active, low and high threshold           Fig. 4.2-4.3
contour-following          Algorithm 2 on a line and a circle                               Fig. 4.7-4.9
smc1, smc2                 the weighted prior / posterior on a circle, alpha 0 to 1         Fig. 5.5, 5.6
adaptive                   learned Delta and alpha_t against alpha 0 and the ideal          Fig. 6.2-6.5
infogain                   repositioning by information gain against eq. 3.12              (beyond)
=========================  ==============================================================  =============

Each result holds ``modes``: for ``passive`` and ``active``, one record per threshold with at least the
means of ``angle_error_deg``, ``position_error_mm`` and ``reaction_time_taps``, so other tools can read them.
The chapter 5-6 results add the strategy's ``alpha`` to each record (one curve per alpha or variant). They
run on :attr:`ExperimentOptions.strategy_object`: by default the thesis's circle "constructed with real
tactile data", which turns by whole angle classes (:class:`perception.world.ClassContour`, each step landing
at a random offset as Algorithm 2's perception begins), or contour-following's geometric circle, whose runs
they then reuse, so that alpha 0 is its active curve exactly. The information-gain experiment reuses
active-discrimination's trials (its stream and draws), so its fixation curve is that experiment's exactly.
(docs/perception-library.md, "Chapters 5 and 6", gives the figures of both objects and both landings.)

Monte Carlo design. A *trial* is one perception ending in a decision. Chapter 3 trials start at a random
test class (``passive-discrimination`` visits every class equally often instead, to map the error per
class); every threshold and both modes see the same start classes and tap draws (common random numbers),
which is exact and lets one trajectory per trial serve every threshold (see :mod:`perception.montecarlo`).
In contour following a trial is one exploration step; the ``trials`` steps of each mode and threshold are
split evenly between the line and the circle, in runs of ``contour_steps`` steps, each run starting at a
random point of the object at a random offset. Randomness: ``SeedSequence(seed)`` is split into one stream
per experiment, drawn in a fixed order documented in each function.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import numpy.typing as npt

from perception.bayes import DecisionVariable
from perception.dataset import TactileDataset
from perception.exploration import (
    DEFAULT_MAX_TAPS,
    ContourFollower,
    PerceptionSettings,
    check_same_classes,
    fixation_target_mm,
)
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.montecarlo import (
    ContourBatch,
    Decisions,
    LineBundle,
    SharedWorld,
    Trajectories,
    decisions_at,
    random_starts,
    simulate_contours,
    simulate_trajectories,
)
from perception.policies import MODES, Mode
from perception.strategies import ADAPTIVE, RunStrategies, StrategyConfig, StrategyName, circle_delta_classes
from perception.world import LANDINGS, Circle, ClassContour, DatasetTapSource, Landing, Line, World
from tactile_mw.errors import ConfigError

StrategyObject = Literal["class-circle", "circle"]
#: The objects the chapter 5-6 experiments run on (:attr:`ExperimentOptions.strategy_object`).
STRATEGY_OBJECTS: tuple[StrategyObject, ...] = ("class-circle", "circle")

#: The thesis's belief thresholds: 0, 0.05, ..., 0.95 and 0.99.
THRESHOLDS: tuple[float, ...] = (*(round(0.05 * i, 2) for i in range(20)), 0.99)

#: Headline numbers of the thesis (real iCub data), for the reports.
THESIS: dict[str, dict[str, Any]] = {
    "passive-discrimination": {
        "best_position_mm": 9,
        "best_angle_error_deg": 3.7,
        "at_threshold": 0.45,
        "reaction_time_taps": 5,
    },
    "active-discrimination": {
        "passive_angle_error_deg": 12.2,
        "active_angle_error_deg": 3.3,
        "passive_position_error_mm": 0.8,
        "active_position_error_mm": 0.2,
        "taps_to_minimum_error": 5,
    },
    "edge-detection": {
        "low_threshold_taps": {"passive": 1, "active": 2},
        "high_threshold_taps": {"active": 4},
        "high_threshold_active": "edge reached in most trials",
        "passive": "edge not reached in most trials",
    },
    "smc1": {
        "best_angle_error_deg": 2.6,
        "best_alpha": "0.1-1",
        "best_threshold": 0.5,
        "best_reaction_time_taps": "~1",
        "best_position_error_mm": 0.15,
        "chapter4_angle_error_deg": 4,
        "chapter4_position_error_mm": 0.2,
    },
    "smc2": {
        "best_angle_error_deg": 1.4,
        "best_alpha": "> 0",
        "best_threshold": 0.45,
        "best_reaction_time_taps": "2-3",
        "best_position_error_mm": 0.04,
        "chapter4_angle_error_deg": 4,
        "chapter4_position_error_mm": 0.2,
    },
    "adaptive": {
        "smc1": {
            "angle_error_deg": 2.8,
            "at_threshold": 0.5,
            "reaction_time_taps": "~1",
            "position_error_mm": 0.18,
            "alpha": "rises along the exploration",
            "delta": "largest error in the first ~10 taps, then small",
        },
        "smc2": {
            "angle_error_deg": 4.1,
            "reaction_time_taps": "not faster than chapter 4",
            "position_error_mm": 0.16,
            "alpha": "falls along the exploration",
            "delta": "small error after ~14 taps",
        },
    },
    "infogain": {"note": "beyond the thesis: no thesis figures"},
    "fingertips": {"note": "future work (chapter 7): several fingertips, no figures"},
    "contour-following": {
        "passive_angle_error_deg": 20,
        "active_angle_error_deg": 4,
        "passive_position_error_mm": 4,
        "active_position_error_mm": 0.2,
        "active_best_angle_taps": "2-3",
        "passive_best_taps": 10,
    },
}


class Progress(Protocol):
    """Where experiments report progress (the CLI draws a rich progress bar)."""

    def start(self, description: str, total: int) -> None: ...

    def advance(self, amount: int) -> None: ...


class _Silent:
    def start(self, description: str, total: int) -> None:
        return None

    def advance(self, amount: int) -> None:
        return None


@dataclass(frozen=True)
class ExperimentOptions:
    """Options shared by every experiment."""

    trials: int = 10_000
    seed: int = 0
    thresholds: tuple[float, ...] = THRESHOLDS
    max_taps: int = DEFAULT_MAX_TAPS
    low_threshold: float = 0.0
    """The thesis's "low" threshold (chapter 4)."""
    high_threshold: float = 0.99
    """The thesis's "high" threshold: 1 in simulation, 0.9 on the robot; 1 never crosses (eq. 3.10 is
    strict), so the highest studied threshold is used."""
    circle_radius_mm: float = 20.0
    """The simulated circle: the thesis's real objects were 2 and 4 cm discs."""
    contour_steps: int = 72
    """Exploration steps per contour run: one lap of the circle at one angle class (5 degrees) per step."""
    step_mm: float | None = None
    """Exploration step along the edge; None: the arc of one angle class on the circle (1.75 mm)."""
    examples: int = 30
    """Trials drawn in the trajectory figures."""
    strategy_object: StrategyObject = "class-circle"
    """The object of the chapter 5-6 experiments: ``class-circle``, the thesis's circle "constructed with real
    tactile data" (:class:`perception.world.ClassContour`: one angle class per step), or ``circle``, the
    geometric circle of ``contour-following`` (its runs, so alpha 0 is that experiment's active curve)."""
    class_landing: Landing = "random"
    """Where each exploration step on the class-built circle lands: ``random``, a random offset (Algorithm
    2's "initial random location" of every perception), or ``carried``, the previous step's offset moved
    by the exploration move (see :class:`perception.world.ClassContour`)."""
    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    """The chapter 5-6 strategy of ``contour-following`` (both modes, both objects); a known forward model
    without a ``delta`` shifts 0 classes per step on the line and :func:`known_delta_classes` on the circle.
    The ``smc1``, ``smc2`` and ``adaptive`` experiments choose their own."""

    def __post_init__(self) -> None:
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 1:
            raise ConfigError(f"trials: must be a positive integer, got {self.trials!r}")
        if not self.thresholds or any(not 0.0 <= t <= 1.0 for t in self.thresholds):
            raise ConfigError("thresholds: need one or more values in [0, 1]")
        if self.max_taps < 1 or self.contour_steps < 1:
            raise ConfigError("max_taps and contour_steps: must be positive")
        if not self.circle_radius_mm > 0.0:
            raise ConfigError(f"circle_radius_mm: must be positive, got {self.circle_radius_mm}")
        if self.class_landing not in LANDINGS:
            raise ConfigError(f"landing: must be one of {', '.join(LANDINGS)}, got {self.class_landing!r}")
        if self.strategy_object not in STRATEGY_OBJECTS:
            raise ConfigError(
                f"object: must be one of {', '.join(STRATEGY_OBJECTS)}, got {self.strategy_object!r}"
            )

    @property
    def stop_threshold(self) -> float:
        return max(*self.thresholds, self.high_threshold, self.low_threshold)


@dataclass
class Context:
    """What every experiment needs, prepared once: datasets, trained model, likelihood table."""

    train: TactileDataset
    test: TactileDataset
    model: MeasurementModel
    table: npt.NDArray[np.float32]
    target_mm: float
    sources: dict[str, str] = field(default_factory=dict)
    sweeps: dict[tuple[str, ExperimentOptions], list[dict[str, Any]]] = field(default_factory=dict)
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


def prepare(train: TactileDataset, test: TactileDataset, sources: dict[str, str] | None = None) -> Context:
    """Train the model on ``train`` and tabulate the likelihood of every tap of ``test``."""
    if (train.n_taxels, train.n_samples) != (test.n_taxels, test.n_samples):
        raise ConfigError("train and test: taps must have the same taxels and samples")
    model = MeasurementModel.from_dataset(train)
    table = model.log_likelihood_table(test)
    target = fixation_target_mm(model, test.edge_offset_mm)
    return Context(train, test, model, table, target, dict(sources or {}))


# --- summaries ----------------------------------------------------------------------------------------------
def _summary(decisions: Decisions, on_edge: npt.NDArray[np.bool_] | None = None) -> dict[str, float]:
    record = {
        "threshold": decisions.threshold,
        "angle_error_deg": float(decisions.angle_error_deg.mean()),
        "position_error_mm": float(decisions.position_error_mm.mean()),
        "reaction_time_taps": float(decisions.taps.mean()),
        "angle_error_deg_median": float(np.median(decisions.angle_error_deg)),
        "reaction_time_taps_median": float(np.median(decisions.taps)),
        "capped_fraction": float(decisions.capped.mean()),
        "trials": int(decisions.taps.size),
    }
    if on_edge is not None:
        record["edge_reached_fraction"] = float(on_edge.mean())
    return record


def _config(ctx: Context, options: ExperimentOptions) -> dict[str, Any]:
    return {
        **{key: value for key, value in asdict(options).items() if key != "thresholds"},
        "thresholds": list(options.thresholds),
        "target_position_mm": ctx.target_mm,
        "edge_offset_mm": ctx.test.edge_offset_mm,
        "datasets": ctx.sources,
        "classes": {"angles": ctx.model.n_angles, "positions": ctx.model.n_positions},
        "histogram_floor": ctx.model.floor,
    }


def _streams(seed: int, experiment: str) -> np.random.SeedSequence:
    """An independent stream per experiment, so running one alone gives the same numbers as in `all`."""
    index = list(EXPERIMENTS).index(experiment)
    return np.random.SeedSequence(seed).spawn(len(EXPERIMENTS))[index]


def _edge_region(ctx: Context) -> tuple[int, int]:
    """The thesis's edge region: position classes 8 to 11 mm around the 9 mm fixation class."""
    target = int(np.argmin(np.abs(ctx.model.position_centres_mm - ctx.target_mm)))
    return max(target - 1, 0), min(target + 2, ctx.model.n_positions - 1)


# --- 1. passive discrimination over every class (Fig. 3.12) -----------------------------------------------
def passive_discrimination(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> dict[str, Any]:
    """Every class is the start of ``ceil(trials / n_classes)`` trials; passive and active perception.

    Draws, from the experiment's stream: the tap variates, (n_trials, max_taps) uniforms.
    """
    progress = progress or _Silent()
    check_same_classes(ctx.model, ctx.test)
    n_angles, n_positions = ctx.model.class_shape
    per_class = max(1, math.ceil(options.trials / (n_angles * n_positions)))
    angle, position = np.meshgrid(np.arange(n_angles), np.arange(n_positions), indexing="ij")
    start_angle = np.repeat(angle.ravel(), per_class)
    start_position = np.repeat(position.ravel(), per_class)
    rng = np.random.default_rng(_streams(options.seed, "passive-discrimination"))
    uniforms = rng.random((start_angle.size, options.max_taps))
    result: dict[str, Any] = {"modes": {}, "by_position": {}, "class_map": {}}
    for mode in MODES:
        progress.start(f"{mode} perception over {n_angles * n_positions} classes", start_angle.size)
        trajectories = ctx.simulate(
            start_angle,
            start_position,
            uniforms=uniforms,
            mode=mode,
            stop_threshold=options.stop_threshold,
            progress=progress.advance,
        )
        records, by_position_error, by_position_taps, maps = [], [], [], []
        for threshold in options.thresholds:
            decisions = decisions_at(trajectories, threshold, ctx.model, ctx.test)
            records.append(_summary(decisions))
            per_class_error = decisions.angle_error_deg.reshape(n_angles, n_positions, per_class).mean(axis=2)
            by_position_error.append(per_class_error.mean(axis=0).tolist())
            taps = decisions.taps.reshape(n_angles, n_positions, per_class).mean(axis=(0, 2))
            by_position_taps.append(taps.tolist())
            maps.append(per_class_error)
        errors = np.asarray(by_position_error)  # (thresholds, positions)
        best_threshold = errors.argmin(axis=0)
        best_position = int(errors.min(axis=0).argmin())
        chosen = int(best_threshold[best_position])
        result["modes"][mode] = records
        result["by_position"][mode] = {
            "angle_error_deg": by_position_error,
            "reaction_time_taps": by_position_taps,
            "best_angle_error_deg": errors.min(axis=0).tolist(),
            "best_threshold": [options.thresholds[i] for i in best_threshold],
            "best_position_mm": float(ctx.model.position_centres_mm[best_position]),
            "best_position_index": best_position,
            "best_position_error_deg": float(errors[chosen, best_position]),
            "best_position_threshold": options.thresholds[chosen],
            "best_position_taps": float(by_position_taps[chosen][best_position]),
        }
        result["class_map"][mode] = {
            "threshold": options.thresholds[chosen],
            "angle_error_deg": maps[chosen].tolist(),
        }
    result["position_centres_mm"] = ctx.model.position_centres_mm.tolist()
    result["angles_deg"] = ctx.model.angles_deg.tolist()
    result["trials_per_class"] = per_class
    passive = result["by_position"]["passive"]
    result["ours"] = {
        "best_position_mm": passive["best_position_mm"],
        "best_angle_error_deg": passive["best_position_error_deg"],
        "at_threshold": passive["best_position_threshold"],
        "reaction_time_taps": passive["best_position_taps"],
    }
    return result


# --- 2. passive vs active discrimination (Fig. 3.14, 3.15) ------------------------------------------------
def _random_start_trials(
    ctx: Context,
    options: ExperimentOptions,
    experiment: str,
    decide_on: DecisionVariable,
    progress: Progress,
) -> dict[Mode, Any]:
    """Trials from random test classes. Draws: start angles, start positions (n_trials integers each), then
    the tap variates ((n_trials, max_taps) uniforms)."""
    check_same_classes(ctx.model, ctx.test)
    rng = np.random.default_rng(_streams(options.seed, experiment))
    start_angle, start_position, uniforms = random_starts(ctx.model, rng, options.trials, options.max_taps)
    trajectories = {}
    for mode in MODES:
        progress.start(f"{experiment}: {mode}", options.trials)
        trajectories[mode] = ctx.simulate(
            start_angle,
            start_position,
            uniforms=uniforms,
            mode=mode,
            decide_on=decide_on,
            stop_threshold=options.stop_threshold,
            progress=progress.advance,
        )
    return trajectories


def active_discrimination(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> dict[str, Any]:
    """Section 3.5: passive vs active perception from random test classes, for every threshold."""
    trajectories = _random_start_trials(ctx, options, "active-discrimination", "angle", progress or _Silent())
    modes: dict[str, list[dict[str, float]]] = {
        mode: [_summary(decisions_at(trajectories[mode], t, ctx.model, ctx.test)) for t in options.thresholds]
        for mode in MODES
    }

    def best(mode: str, key: str) -> float:
        return min(record[key] for record in modes[mode])

    return {
        "modes": modes,
        "ours": {
            "passive_angle_error_deg": best("passive", "angle_error_deg"),
            "active_angle_error_deg": best("active", "angle_error_deg"),
            "passive_position_error_mm": best("passive", "position_error_mm"),
            "active_position_error_mm": best("active", "position_error_mm"),
            "taps_to_minimum_error": _taps_to_minimum(modes["active"]),
        },
    }


def _taps_to_minimum(records: list[dict[str, float]], within_deg: float = 0.5) -> float:
    """Reaction time of the first threshold whose angle error is within ``within_deg`` of the minimum."""
    minimum = min(record["angle_error_deg"] for record in records)
    for record in records:
        if record["angle_error_deg"] <= minimum + within_deg:
            return record["reaction_time_taps"]
    return records[-1]["reaction_time_taps"]


# --- 3. edge detection (Algorithm 1, Fig. 4.2, 4.3) -------------------------------------------------------
def edge_detection(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> dict[str, Any]:
    """Algorithm 1: perceive the position (the decision is on the position marginal) and, when active, move
    toward the fixation class until the belief crosses the threshold. The edge is *reached* when the true
    position class at the decision lies in the edge region (the thesis's 8-11 mm classes)."""
    trajectories = _random_start_trials(ctx, options, "edge-detection", "position", progress or _Silent())
    low, high = _edge_region(ctx)
    centres = ctx.model.position_centres_mm
    modes: dict[str, list[dict[str, float]]] = {}
    examples: dict[str, dict[str, Any]] = {}
    for mode in MODES:
        records = []
        for threshold in options.thresholds:
            decisions = decisions_at(trajectories[mode], threshold, ctx.model, ctx.test)
            on_edge = (decisions.true_position >= low) & (decisions.true_position <= high)
            records.append(_summary(decisions, on_edge))
        modes[mode] = records
        for label, threshold in (("low", options.low_threshold), ("high", options.high_threshold)):
            decisions = decisions_at(trajectories[mode], threshold, ctx.model, ctx.test)
            paths = []
            for trial in range(min(options.examples, decisions.taps.size)):
                steps = trajectories[mode].true_position[trial, : decisions.taps[trial]]
                paths.append([float(centres[p]) for p in steps])
            on_edge = (decisions.true_position >= low) & (decisions.true_position <= high)
            examples[f"{mode}-{label}"] = {
                "threshold": threshold,
                "paths_mm": paths,
                "edge_reached_fraction": float(on_edge.mean()),
                "reaction_time_taps": float(decisions.taps.mean()),
            }
    return {
        "modes": modes,
        "examples": examples,
        "edge_region_mm": [float(centres[low]), float(centres[high])],
        "position_centres_mm": centres.tolist(),
        "ours": {
            "low_threshold_taps": {m: examples[f"{m}-low"]["reaction_time_taps"] for m in MODES},
            "high_threshold_taps": {m: examples[f"{m}-high"]["reaction_time_taps"] for m in MODES},
            "edge_reached_high": {m: examples[f"{m}-high"]["edge_reached_fraction"] for m in MODES},
            "edge_reached_low": {m: examples[f"{m}-low"]["edge_reached_fraction"] for m in MODES},
        },
    }


# --- 4. contour following (Algorithm 2, Fig. 4.7-4.9) ------------------------------------------------------
def contour_step_mm(ctx: Context, options: ExperimentOptions) -> float:
    if options.step_mm is not None:
        return float(options.step_mm)
    return float(2.0 * np.pi * options.circle_radius_mm / ctx.model.n_angles)


def object_strategy(ctx: Context, options: ExperimentOptions, name: str) -> StrategyConfig:
    """``options.strategy`` for the object ``name``, with its known forward model when none is given."""
    strategy = options.strategy
    if strategy.strategy == "none" or strategy.delta_classes is not None or strategy.adaptive_delta:
        return strategy
    return replace(strategy, delta_classes=0 if name == "line" else known_delta_classes(ctx, options))


@dataclass(frozen=True)
class ContourRuns:
    """The runs of one object in contour following: worlds, starts, per-run seeds and their tap variates."""

    name: str
    worlds: list[World]
    starts: npt.NDArray[np.float64]
    seeds: list[np.random.SeedSequence]
    uniforms: npt.NDArray[np.float64]
    line_angles_deg: npt.NDArray[np.float64] | None

    @property
    def n_runs(self) -> int:
        return len(self.worlds)

    def bundle(self, ctx: Context, run_of: npt.NDArray[np.int64]) -> LineBundle | SharedWorld:
        """The engine's worlds for the runs ``run_of`` (indices into these runs)."""
        if self.line_angles_deg is None:
            return SharedWorld(self.worlds[0])
        return LineBundle(
            self.line_angles_deg[run_of], ctx.test.edge_offset_mm, self.worlds[0].offset_limits_mm
        )


#: The objects of :func:`contour_runs`, in the order their streams are spawned.
CONTOUR_OBJECTS = ("line", "circle", "class-circle")


def contour_runs(ctx: Context, options: ExperimentOptions, name: str) -> ContourRuns:
    """The contour-following runs on ``name`` (one of :data:`CONTOUR_OBJECTS`), ``ceil(trials / (2
    contour_steps))`` of them. Draws, from the contour-following stream split in three (line, circle,
    class-built circle): for each run a child seed (its tap variates, one ``random()`` per tap, as a
    stepwise run with ``default_rng(child)`` would draw them), then, for the line, each run's angle class
    (integers), then each run's start (a boundary point or angle class, and an offset,
    :meth:`World.start_pose`). ``contour-following`` runs the line and the circle; the chapter 5-6
    experiments reuse the runs of :attr:`ExperimentOptions.strategy_object`."""
    if name not in CONTOUR_OBJECTS:
        raise ConfigError(f"object: must be one of {', '.join(CONTOUR_OBJECTS)}, got {name!r}")
    # spawn(3)'s first two children are spawn(2)'s: adding the class-built circle left the others' draws.
    stream = _streams(options.seed, "contour-following").spawn(3)[CONTOUR_OBJECTS.index(name)]
    n_runs = math.ceil(options.trials / (2 * options.contour_steps))
    children = stream.spawn(n_runs + 1)
    rng = np.random.default_rng(children[-1])
    run_seeds = children[:n_runs]
    line_angles = None
    if name == "line":
        line_angles = ctx.test.angles_deg[rng.integers(0, ctx.test.n_angles, n_runs)]
        worlds = [World.for_dataset(Line(float(a)), ctx.test) for a in line_angles]
    elif name == "class-circle":
        world = ClassContour.of_dataset(
            ctx.test, options.circle_radius_mm, CLASS_CIRCLE_TURN, options.class_landing
        )
        worlds = [world] * n_runs
    else:
        worlds = [World.for_dataset(Circle(options.circle_radius_mm), ctx.test)] * n_runs
    starts = np.stack([world.start_pose(rng) for world in worlds])
    # One variate per tap, and one per step where the object draws where each step lands.
    length = options.contour_steps * (options.max_taps + 1)
    uniforms = np.stack([np.random.default_rng(seed).random(length) for seed in run_seeds])
    return ContourRuns(name, worlds, starts, run_seeds, uniforms, line_angles)


@dataclass(frozen=True)
class ContourScores:
    """Per run and step of a contour batch: the errors, taps and whether the fingertip was on the edge."""

    angle_error: npt.NDArray[np.floating[Any]]
    position_error: npt.NDArray[np.floating[Any]]
    offset_error: npt.NDArray[np.floating[Any]]
    taps: npt.NDArray[np.int64]
    capped: npt.NDArray[np.bool_]
    on_edge: npt.NDArray[np.bool_]

    @classmethod
    def of(cls, ctx: Context, batch: ContourBatch) -> ContourScores:
        low, high = _edge_region(ctx)
        centres = ctx.model.position_centres_mm
        true_class = np.abs(centres[None, None, :] - batch.true_offset_mm[:, :, None]).argmin(axis=2)
        return cls(
            batch.angle_error_deg(ctx.model),
            batch.position_error_mm(ctx.model),
            batch.offset_error_mm(ctx.model),
            batch.taps,
            batch.capped,
            (true_class >= low) & (true_class <= high),
        )

    def record(self, threshold: float, rows: slice) -> dict[str, float]:
        """The means over the runs ``rows`` (one mode or strategy at one threshold)."""
        return {
            "threshold": threshold,
            "angle_error_deg": float(self.angle_error[rows].mean()),
            "position_error_mm": float(self.position_error[rows].mean()),
            "offset_error_mm": float(self.offset_error[rows].mean()),
            "reaction_time_taps": float(self.taps[rows].mean()),
            "capped_fraction": float(self.capped[rows].mean()),
            "on_edge_fraction": float(self.on_edge[rows].mean()),
            "trials": int(self.taps[rows].size),
        }


def contour_following(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> dict[str, Any]:
    """Algorithm 2 on a line and a circle, passive and active, every threshold, side by side.

    The runs and their draws are :func:`contour_runs`'. Every threshold and mode reuses the same runs
    (common random numbers).
    """
    progress = progress or _Silent()
    step_mm = contour_step_mm(ctx, options)
    thresholds = np.asarray(options.thresholds, dtype=np.float64)
    configs = [(mode, t) for mode in MODES for t in thresholds]
    objects: dict[str, Any] = {}
    paths: dict[str, Any] = {}
    for name in ("line", "circle"):
        runs = contour_runs(ctx, options, name)
        n_runs = runs.n_runs
        strategy = object_strategy(ctx, options, name)
        # Every (mode, threshold) pair repeats the same runs: index the shared draws rather than copy them.
        run_of = np.tile(np.arange(n_runs), len(configs))
        run_threshold = np.repeat([t for _, t in configs], n_runs)
        run_active = np.repeat([mode == "active" for mode, _ in configs], n_runs)
        progress.start(f"contour following: {name}", run_of.size)
        batch = simulate_contours(
            ctx.model,
            ctx.table,
            ctx.test,
            runs.bundle(ctx, run_of),
            runs.starts[run_of],
            uniforms=runs.uniforms,
            uniform_rows=run_of,
            thresholds=run_threshold,
            active=run_active,
            n_steps=options.contour_steps,
            step_mm=step_mm,
            target_position_mm=ctx.target_mm,
            max_taps=options.max_taps,
            strategies=None
            if strategy.strategy == "none"
            else RunStrategies.from_configs([strategy] * run_of.size),
            progress=progress.advance,
        )
        scores = ContourScores.of(ctx, batch)
        modes: dict[str, list[dict[str, float]]] = {mode: [] for mode in MODES}
        for index, (mode, threshold) in enumerate(configs):
            modes[mode].append(scores.record(float(threshold), slice(index * n_runs, (index + 1) * n_runs)))
        objects[name] = {"modes": modes, "runs": n_runs}
        paths[name] = _example_paths(
            ctx,
            options,
            world=runs.worlds[0],
            start=runs.starts[0],
            seed=runs.seeds[0],
            step_mm=step_mm,
            strategy=strategy,
        )
    combined: dict[str, list[dict[str, float]]] = {
        mode: [
            {
                key: float(np.mean([objects[name]["modes"][mode][i][key] for name in objects]))
                for key in objects["line"]["modes"][mode][i]
            }
            for i in range(len(options.thresholds))
        ]
        for mode in MODES
    }

    def best(mode: str, key: str) -> float:
        return min(record[key] for record in combined[mode])

    active_best = min(combined["active"], key=lambda record: record["angle_error_deg"])
    return {
        "modes": combined,
        "objects": objects,
        "paths": paths,
        "step_mm": step_mm,
        "circle_radius_mm": options.circle_radius_mm,
        "ours": {
            "passive_angle_error_deg": best("passive", "angle_error_deg"),
            "active_angle_error_deg": best("active", "angle_error_deg"),
            "passive_position_error_mm": best("passive", "position_error_mm"),
            "active_position_error_mm": best("active", "position_error_mm"),
            "active_best_angle_taps": active_best["reaction_time_taps"],
        },
    }


def _example_paths(
    ctx: Context,
    options: ExperimentOptions,
    *,
    world: World,
    start: npt.NDArray[np.float64],
    seed: np.random.SeedSequence,
    step_mm: float,
    strategy: StrategyConfig,
) -> dict[str, Any]:
    """The traced paths of one run (its start and draws) with the stepwise controller, for Fig. 4.7/4.8."""
    shape = world.shape
    outline = shape.outline(400)
    low, high = world.offset_limits_mm
    panels = {}
    for mode in MODES:
        for label, threshold in (("low", options.low_threshold), ("high", options.high_threshold)):
            settings = PerceptionSettings(threshold, mode, ctx.target_mm, options.max_taps)
            source = DatasetTapSource(ctx.test)
            follower = ContourFollower(ctx.model, world, source, settings, step_mm, strategy)
            steps = follower.run(start, options.contour_steps, np.random.default_rng(seed))
            panels[f"{mode}-{label}"] = {
                "threshold": threshold,
                "taps": [[list(event.pose) for event in step.perception.taps] for step in steps],
                "decisions": [list(step.perception.taps[-1].pose) for step in steps],
                "angle_error_deg": float(np.mean([step.angle_error_deg for step in steps])),
                "reaction_time_taps": float(np.mean([step.perception.decision.taps for step in steps])),
            }
    return {
        "outline": outline.tolist(),
        "band_mm": [low - world.edge_offset_mm, high - world.edge_offset_mm],
        "shape": type(shape).__name__,
        "line_angle_deg": shape.angle_deg if isinstance(shape, Line) else None,
        "panels": panels,
    }


# --- 5-6. strategies on the circle (Fig. 5.5, 5.6, 6.2-6.5) -----------------------------------------------
#: Chapter 5's confidence factors: 0, 0.1, ..., 1.0.
ALPHAS: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(11))


#: Angle classes the class-built circle turns per exploration step (one: the thesis's 5 degrees).
CLASS_CIRCLE_TURN = 1


def known_delta_classes(ctx: Context, options: ExperimentOptions, name: str = "circle") -> int:
    """The known forward model on the object ``name``: the angle classes one exploration step turns (on the
    geometric circle one, 5 degrees, with the default step of one class's arc)."""
    if name == "class-circle":
        return CLASS_CIRCLE_TURN
    return circle_delta_classes(options.circle_radius_mm, contour_step_mm(ctx, options), ctx.model.n_angles)


def strategy_delta_classes(ctx: Context, options: ExperimentOptions) -> int:
    """The known forward model on the chapter 5-6 object."""
    return known_delta_classes(ctx, options, options.strategy_object)


def _circle_strategies(
    ctx: Context,
    options: ExperimentOptions,
    configs: list[tuple[StrategyConfig, float]],
    description: str,
    progress: Progress,
) -> tuple[ContourBatch, int]:
    """Active contour following on the runs of the chapter 5-6 object (common random numbers) once per
    (strategy, threshold) in ``configs``; returns the batch and the runs per config."""
    runs = contour_runs(ctx, options, options.strategy_object)
    n_runs = runs.n_runs
    run_of = np.tile(np.arange(n_runs), len(configs))
    progress.start(description, run_of.size)
    batch = simulate_contours(
        ctx.model,
        ctx.table,
        ctx.test,
        runs.bundle(ctx, run_of),
        runs.starts[run_of],
        uniforms=runs.uniforms,
        uniform_rows=run_of,
        thresholds=np.repeat([threshold for _, threshold in configs], n_runs),
        active=np.ones(run_of.size, dtype=bool),
        n_steps=options.contour_steps,
        step_mm=contour_step_mm(ctx, options),
        target_position_mm=ctx.target_mm,
        max_taps=options.max_taps,
        strategies=RunStrategies.from_configs([config for config, _ in configs for _ in range(n_runs)]),
        progress=progress.advance,
    )
    return batch, n_runs


def strategy_sweep(
    ctx: Context, options: ExperimentOptions, strategy: StrategyName, progress: Progress | None = None
) -> list[dict[str, Any]]:
    """Chapter 5: ``strategy`` with the known forward model, one record per (alpha in :data:`ALPHAS`,
    threshold), in that order. Kept in ``ctx.sweeps``."""
    key = (strategy, options)
    if key not in ctx.sweeps:
        progress = progress or _Silent()
        delta = strategy_delta_classes(ctx, options)
        # Alpha 0 is chapter 4 bit for bit (tested) and the same for both strategies: run it once, as "none".
        if ("none", options) not in ctx.sweeps:
            ctx.sweeps["none", options] = _strategy_records(
                ctx, options, [(StrategyConfig("none"), t) for t in options.thresholds], "chapter 4", progress
            )
        configs = [
            (StrategyConfig(strategy, alpha, delta), threshold)
            for alpha in ALPHAS
            if alpha > 0.0
            for threshold in options.thresholds
        ]
        chapter4 = [{**record, "alpha": 0.0} for record in ctx.sweeps["none", options]]
        swept = _strategy_records(ctx, options, configs, f"{strategy}: alpha sweep", progress)
        ctx.sweeps[key] = chapter4 + swept
    return ctx.sweeps[key]


def _strategy_records(
    ctx: Context,
    options: ExperimentOptions,
    configs: list[tuple[StrategyConfig, float]],
    description: str,
    progress: Progress,
) -> list[dict[str, Any]]:
    batch, n_runs = _circle_strategies(ctx, options, configs, description, progress)
    scores = ContourScores.of(ctx, batch)
    return [
        {"threshold": threshold, "alpha": config.fixed_alpha, **scores.record(threshold, _rows(i, n_runs))}
        for i, (config, threshold) in enumerate(configs)
    ]


def _rows(index: int, n_runs: int) -> slice:
    return slice(index * n_runs, (index + 1) * n_runs)


def _of_alpha(records: list[dict[str, Any]], alpha: float) -> list[dict[str, Any]]:
    return [record for record in records if record["alpha"] == alpha]


def _best(records: list[dict[str, Any]], key: str = "angle_error_deg") -> dict[str, Any]:
    return min(records, key=lambda record: record[key])


def _sweep_experiment(
    ctx: Context, options: ExperimentOptions, strategy: StrategyName, progress: Progress | None
) -> dict[str, Any]:
    records = strategy_sweep(ctx, options, strategy, progress)
    with_experience = [record for record in records if record["alpha"] > 0.0]
    chapter4 = _of_alpha(records, 0.0)
    best = _best(with_experience)
    best_position = _best(with_experience, "position_error_mm")
    mean_taps = {
        f"{alpha:g}": float(np.mean([r["reaction_time_taps"] for r in _of_alpha(records, alpha)]))
        for alpha in (0.0, 0.5, 1.0)
    }
    best_by_alpha = {
        f"{alpha:g}": _best(_of_alpha(records, alpha))["angle_error_deg"] for alpha in (0.5, 1.0)
    }
    return {
        "strategy": strategy,
        "object": options.strategy_object,
        "circle_radius_mm": options.circle_radius_mm,
        "step_mm": contour_step_mm(ctx, options),
        "delta_classes": strategy_delta_classes(ctx, options),
        "landing": options.class_landing if options.strategy_object == "class-circle" else None,
        "runs": math.ceil(options.trials / (2 * options.contour_steps)),
        "alphas": list(ALPHAS),
        "modes": {"active": records},
        "ours": {
            "best_angle_error_deg": best["angle_error_deg"],
            "best_alpha": best["alpha"],
            "best_threshold": best["threshold"],
            "best_reaction_time_taps": best["reaction_time_taps"],
            "best_position_error_mm": best_position["position_error_mm"],
            "chapter4_angle_error_deg": _best(chapter4)["angle_error_deg"],
            "chapter4_position_error_mm": _best(chapter4, "position_error_mm")["position_error_mm"],
            "mean_reaction_time_taps_by_alpha": mean_taps,
            "best_angle_error_deg_by_alpha": best_by_alpha,
        },
    }


def smc1(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Chapter 5, SMC1 (weighted prior) on the chapter 5-6 object: every alpha in :data:`ALPHAS` and
    threshold, with the known forward model. On the geometric circle the runs are contour-following's
    circle runs (same starts and draws), so alpha 0 reproduces its active circle records exactly."""
    return _sweep_experiment(ctx, options, "smc1", progress)


def smc2(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Chapter 5, SMC2 (weighted posterior) on the circle, as :func:`smc1`."""
    return _sweep_experiment(ctx, options, "smc2", progress)


#: The late steps of an adaptive exploration, where the learnt Delta is scored: the last half of each run.
LATE_FRACTION = 0.5


def ideal_alpha(records: list[dict[str, Any]]) -> float:
    """The "ideal" alpha of a chapter 5 sweep: the one > 0 reaching the lowest angle error at any threshold
    (the thesis's purple curves: chapter 5's best); ties go to the smaller alpha."""
    best = min(
        (record for record in records if record["alpha"] > 0.0),
        key=lambda record: (record["angle_error_deg"], record["alpha"]),
    )
    return float(best["alpha"])


def adaptive(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Chapter 6: adaptive SMC1 and SMC2 (Delta by PIG and DBN, alpha_t from the predictions' accuracy)
    against the non-adaptive (alpha 0: chapter 4) and ideal (known Delta, :func:`ideal_alpha`) curves of
    chapter 5's sweeps, on the same circle runs; and the forward model's error and alpha_t along the
    exploration, per threshold. The sweeps come from ``ctx.sweeps`` when ``smc1`` and ``smc2`` ran first
    in this process, and are run here otherwise (about twice the time)."""
    progress = progress or _Silent()
    strategies: tuple[StrategyName, ...] = ("smc1", "smc2")
    sweeps = {strategy: strategy_sweep(ctx, options, strategy, progress) for strategy in strategies}
    configs = [
        (StrategyConfig(strategy, ADAPTIVE), threshold)
        for strategy in strategies
        for threshold in options.thresholds
    ]
    batch, n_runs = _circle_strategies(ctx, options, configs, "adaptive smc1 and smc2", progress)
    if batch.alpha is None or batch.delta_classes is None:  # the engine returns them with strategies
        raise RuntimeError("simulate_contours: strategies given but no strategy diagnostics returned")
    scores = ContourScores.of(ctx, batch)
    angle_step = 360.0 / ctx.model.n_angles
    known = strategy_delta_classes(ctx, options)
    modes: dict[str, list[dict[str, Any]]] = {}
    along: dict[str, dict[str, Any]] = {}
    ours: dict[str, Any] = {}
    for index, strategy in enumerate(strategies):
        ideal = ideal_alpha(sweeps[strategy])
        records: list[dict[str, Any]] = []
        records += [{**r, "variant": "non-adaptive"} for r in _of_alpha(sweeps[strategy], 0.0)]
        records += [{**r, "variant": "ideal"} for r in _of_alpha(sweeps[strategy], ideal)]
        errors, alphas, correct, late = [], [], [], []
        late_from = options.contour_steps - max(1, round(LATE_FRACTION * options.contour_steps))
        for k, threshold in enumerate(options.thresholds):
            config_index = index * len(options.thresholds) + k
            rows = _rows(config_index, n_runs)
            record = scores.record(threshold, rows)
            records.append({"threshold": threshold, "alpha": ADAPTIVE, **record, "variant": "adaptive"})
            delta_error = np.abs(batch.delta_classes[rows] - known) * angle_step
            errors.append(delta_error.mean(axis=0).tolist())
            alphas.append(batch.alpha[rows].mean(axis=0).tolist())
            correct.append(float(np.mean(batch.delta_classes[rows, -1] == known)))
            late.append(float(np.mean(batch.delta_classes[rows, late_from:] == known)))
        modes[strategy] = records
        # Where chapter 4's active perception works (its error below one angle class) Delta must converge;
        # at lower thresholds a step's one or two taps carry too little evidence to learn anything from.
        chapter4 = _of_alpha(sweeps[strategy], 0.0)
        working = [k for k, r in enumerate(chapter4) if r["angle_error_deg"] < angle_step]
        along[strategy] = {
            "thresholds": list(options.thresholds),
            "forward_model_error_deg": errors,
            "alpha": alphas,
            "delta_correct_at_end": correct,
            "delta_correct_late": late,
            "working_thresholds": [options.thresholds[k] for k in working],
        }
        adaptive_records = [r for r in records if r["variant"] == "adaptive"]
        best = _best(adaptive_records)
        ours[strategy] = {
            "angle_error_deg": best["angle_error_deg"],
            "at_threshold": best["threshold"],
            "reaction_time_taps": best["reaction_time_taps"],
            "position_error_mm": _best(adaptive_records, "position_error_mm")["position_error_mm"],
            "ideal_alpha": ideal,
            "ideal_angle_error_deg": _best([r for r in records if r["variant"] == "ideal"])[
                "angle_error_deg"
            ],
            "non_adaptive_angle_error_deg": _best([r for r in records if r["variant"] == "non-adaptive"])[
                "angle_error_deg"
            ],
            "delta_correct_at_end": float(np.mean(correct)),
            "delta_correct_late": float(np.mean([late[k] for k in working])) if working else float("nan"),
            "alpha_at_step_10": float(np.mean([trace[min(9, len(trace) - 1)] for trace in alphas])),
            "alpha_at_end": float(np.mean([trace[-1] for trace in alphas])),
        }
    return {
        "object": options.strategy_object,
        "landing": options.class_landing if options.strategy_object == "class-circle" else None,
        "late_fraction": LATE_FRACTION,
        "circle_radius_mm": options.circle_radius_mm,
        "step_mm": contour_step_mm(ctx, options),
        "delta_classes": known,
        "angle_step_deg": angle_step,
        "runs": n_runs,
        "modes": modes,
        "along_exploration": along,
        "ours": ours,
    }


# --- beyond the thesis: repositioning by information gain ---------------------------------------------------
def infogain(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Active discrimination with the fixation policy (eq. 3.12) against the information-gain policy
    (:mod:`perception.infogain`), on the same trials: those of ``active-discrimination`` (its stream and
    draws), so the fixation curve is that experiment's active curve exactly."""
    progress = progress or _Silent()
    check_same_classes(ctx.model, ctx.test)
    rng = np.random.default_rng(_streams(options.seed, "active-discrimination"))
    start_angle, start_position, uniforms = random_starts(ctx.model, rng, options.trials, options.max_taps)
    policies: dict[str, InformationGainPolicy | None] = {
        "active": None,
        "infogain": InformationGainPolicy(ctx.model),
    }
    modes: dict[str, list[dict[str, float]]] = {}
    first_moves: dict[str, dict[str, float]] = {}
    centres = ctx.model.position_centres_mm
    for name, policy in policies.items():
        progress.start(f"infogain: {name} repositioning", options.trials)
        trajectories = ctx.simulate(
            start_angle,
            start_position,
            uniforms=uniforms,
            mode="active",
            stop_threshold=options.stop_threshold,
            policy=policy,
            progress=progress.advance,
        )
        modes[name] = [
            _summary(decisions_at(trajectories, t, ctx.model, ctx.test)) for t in options.thresholds
        ]
        # Where the fingertip taps once it has moved: the policy's chosen classes, over all later taps.
        later = trajectories.true_position[:, 1:]
        tapped = centres[later[later >= 0]]
        first_moves[name] = {
            "mean_tap_position_mm": float(tapped.mean()) if tapped.size else float("nan"),
            "tap_position_sd_mm": float(tapped.std()) if tapped.size else float("nan"),
        }

    def best(mode: str) -> dict[str, float]:
        return min(modes[mode], key=lambda record: record["angle_error_deg"])

    at = {t: i for i, t in enumerate(options.thresholds)}
    shown = [t for t in (0.5, 0.9, 0.99) if t in at]
    return {
        "modes": modes,
        "tap_positions": first_moves,
        "fixation_mm": ctx.target_mm,
        "ours": {
            "fixation_best_angle_error_deg": best("active")["angle_error_deg"],
            "infogain_best_angle_error_deg": best("infogain")["angle_error_deg"],
            **{
                f"reaction_time_taps_at_{t:g}": {
                    "fixation": modes["active"][at[t]]["reaction_time_taps"],
                    "infogain": modes["infogain"][at[t]]["reaction_time_taps"],
                }
                for t in shown
            },
            **{
                f"angle_error_deg_at_{t:g}": {
                    "fixation": modes["active"][at[t]]["angle_error_deg"],
                    "infogain": modes["infogain"][at[t]]["angle_error_deg"],
                }
                for t in shown
            },
        },
    }


def fingertips(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Future work: 1, 2 and 3 fingertips fused (:mod:`perception.multi_fingertip`)."""
    from perception.multi_fingertip import fingertips_experiment

    return fingertips_experiment(ctx, options, progress).as_registry_result()


# --- registry -----------------------------------------------------------------------------------------------
ExperimentFunction = Callable[[Context, ExperimentOptions, "Progress | None"], dict[str, Any]]

EXPERIMENTS: dict[str, ExperimentFunction] = {
    "passive-discrimination": passive_discrimination,
    "active-discrimination": active_discrimination,
    "edge-detection": edge_detection,
    "contour-following": contour_following,
    "smc1": smc1,
    "smc2": smc2,
    "adaptive": adaptive,
    "infogain": infogain,
    "fingertips": fingertips,
}


def run(
    name: str, ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> dict[str, Any]:
    """Run one experiment by name; the result adds its name, configuration, timing and the thesis's values."""
    if name not in EXPERIMENTS:
        raise ConfigError(f"experiment: unknown {name!r}; choose from {', '.join(EXPERIMENTS)}")
    began = time.perf_counter()
    result = EXPERIMENTS[name](ctx, options, progress)
    result = {
        "experiment": name,
        "config": _config(ctx, options),
        **result,
        "thesis": THESIS[name],
        "elapsed_s": time.perf_counter() - began,
    }
    return result


def results_path(out: Path, name: str) -> Path:
    return out / f"{name}.json"
