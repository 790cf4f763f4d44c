"""The contour runs every contour experiment shares (contour-following, smc1, smc2, adaptive), their
scores, and chapter 5's strategy sweeps on the chapter 5-6 object."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from perception.experiments.context import Context, Progress, Silent, best
from perception.experiments.options import (
    ALPHAS,
    CONTOUR_OBJECT_KEYS,
    ExperimentOptions,
    experiment_stream,
)
from perception.experiments.results import SweepOurs, SweepResult, ThresholdRecord
from perception.montecarlo import ContourBatch, LineBundle, SharedWorld, simulate_contours
from perception.strategies import RunStrategies, StrategyConfig, StrategyName, circle_delta_classes
from perception.world import Circle, ClassContour, Line, World
from tactile_mw.errors import ConfigError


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


#: The objects of :func:`contour_runs`.
CONTOUR_OBJECTS = tuple(CONTOUR_OBJECT_KEYS)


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
    stream = experiment_stream(options.seed, "contour-following", CONTOUR_OBJECT_KEYS[name])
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
        low, high = ctx.edge_region()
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

    def record(self, threshold: float, rows: slice, **labels: Any) -> ThresholdRecord:
        """The means over the runs ``rows`` (one mode or strategy at one threshold); ``labels``: its
        ``alpha`` or ``variant``."""
        return ThresholdRecord(
            threshold=threshold,
            **labels,
            angle_error_deg=float(self.angle_error[rows].mean()),
            position_error_mm=float(self.position_error[rows].mean()),
            offset_error_mm=float(self.offset_error[rows].mean()),
            reaction_time_taps=float(self.taps[rows].mean()),
            capped_fraction=float(self.capped[rows].mean()),
            on_edge_fraction=float(self.on_edge[rows].mean()),
            trials=int(self.taps[rows].size),
        )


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


def simulate_runs(
    ctx: Context,
    options: ExperimentOptions,
    runs: ContourRuns,
    *,
    thresholds: list[float],
    active: list[bool],
    strategies: list[StrategyConfig] | None,
    progress: Progress,
) -> ContourBatch:
    """Contour following on ``runs`` once per configuration (its threshold, mode and, unless None, strategy),
    side by side; configuration i's runs are the batch's rows :func:`run_rows` (i, runs.n_runs). Every
    configuration repeats the same runs: the shared draws are indexed rather than copied."""
    n_runs = runs.n_runs
    run_of = np.tile(np.arange(n_runs), len(thresholds))
    return simulate_contours(
        ctx.model,
        ctx.table,
        ctx.test,
        runs.bundle(ctx, run_of),
        runs.starts[run_of],
        uniforms=runs.uniforms,
        uniform_rows=run_of,
        thresholds=np.repeat(thresholds, n_runs),
        active=np.repeat(active, n_runs),
        n_steps=options.contour_steps,
        step_mm=contour_step_mm(ctx, options),
        target_position_mm=ctx.target_mm,
        max_taps=options.max_taps,
        strategies=None
        if strategies is None
        else RunStrategies.from_configs([config for config in strategies for _ in range(n_runs)]),
        progress=progress.advance,
    )


def circle_strategies(
    ctx: Context,
    options: ExperimentOptions,
    configs: list[tuple[StrategyConfig, float]],
    description: str,
    progress: Progress,
) -> tuple[ContourBatch, int]:
    """Active contour following on the runs of the chapter 5-6 object (common random numbers) once per
    (strategy, threshold) in ``configs``; returns the batch and the runs per config."""
    runs = contour_runs(ctx, options, options.strategy_object)
    progress.start(description, runs.n_runs * len(configs))
    batch = simulate_runs(
        ctx,
        options,
        runs,
        thresholds=[threshold for _, threshold in configs],
        active=[True] * len(configs),
        strategies=[config for config, _ in configs],
        progress=progress,
    )
    return batch, runs.n_runs


def strategy_sweep(
    ctx: Context, options: ExperimentOptions, strategy: StrategyName, progress: Progress | None = None
) -> list[ThresholdRecord]:
    """Chapter 5: ``strategy`` with the known forward model, one record per (alpha in :data:`ALPHAS`,
    threshold), in that order. Kept in ``ctx.sweeps``."""
    key = (strategy, options)
    if key not in ctx.sweeps:
        progress = progress or Silent()
        delta = strategy_delta_classes(ctx, options)
        # Alpha 0 is chapter 4 bit for bit (tested) and the same for both strategies: run it once, as "none".
        if ("none", options) not in ctx.sweeps:
            ctx.sweeps["none", options] = strategy_records(
                ctx, options, [(StrategyConfig("none"), t) for t in options.thresholds], "chapter 4", progress
            )
        configs = [
            (StrategyConfig(strategy, alpha, delta), threshold)
            for alpha in ALPHAS
            if alpha > 0.0
            for threshold in options.thresholds
        ]
        chapter4 = [record.model_copy(update={"alpha": 0.0}) for record in ctx.sweeps["none", options]]
        swept = strategy_records(ctx, options, configs, f"{strategy}: alpha sweep", progress)
        ctx.sweeps[key] = chapter4 + swept
    return ctx.sweeps[key]


def strategy_records(
    ctx: Context,
    options: ExperimentOptions,
    configs: list[tuple[StrategyConfig, float]],
    description: str,
    progress: Progress,
) -> list[ThresholdRecord]:
    batch, n_runs = circle_strategies(ctx, options, configs, description, progress)
    scores = ContourScores.of(ctx, batch)
    return [
        scores.record(threshold, run_rows(i, n_runs), alpha=config.fixed_alpha)
        for i, (config, threshold) in enumerate(configs)
    ]


def run_rows(index: int, n_runs: int) -> slice:
    """The runs of configuration ``index`` in a batch that repeats ``n_runs`` runs per configuration."""
    return slice(index * n_runs, (index + 1) * n_runs)


def of_alpha(records: list[ThresholdRecord], alpha: float) -> list[ThresholdRecord]:
    return [record for record in records if record.alpha == alpha]


def strategy_runs(options: ExperimentOptions) -> int:
    """Runs per configuration of the chapter 5-6 experiments."""
    return math.ceil(options.trials / (2 * options.contour_steps))


def sweep_result(
    ctx: Context, options: ExperimentOptions, strategy: StrategyName, progress: Progress | None
) -> SweepResult:
    """The ``smc1``/``smc2`` experiment: :func:`strategy_sweep` and its headline figures."""
    records = strategy_sweep(ctx, options, strategy, progress)
    with_experience = [record for record in records if record.alpha != 0.0]
    chapter4 = of_alpha(records, 0.0)
    chosen = best(with_experience)
    mean_taps = {
        f"{alpha:g}": float(np.mean([r.reaction_time_taps for r in of_alpha(records, alpha)]))
        for alpha in (0.0, 0.5, 1.0)
    }
    best_by_alpha = {f"{alpha:g}": best(of_alpha(records, alpha)).angle_error_deg for alpha in (0.5, 1.0)}
    if not isinstance(chosen.alpha, float):  # every sweep record has a fixed alpha
        raise ConfigError(f"{strategy}: a sweep record without a fixed alpha")
    return SweepResult(
        strategy=strategy,
        **object_fields(ctx, options),
        alphas=list(ALPHAS),
        modes={"active": records},
        ours=SweepOurs(
            best_angle_error_deg=chosen.angle_error_deg,
            best_alpha=chosen.alpha,
            best_threshold=chosen.threshold,
            best_reaction_time_taps=chosen.reaction_time_taps,
            best_position_error_mm=best(with_experience, "position_error_mm").position_error_mm,
            chapter4_angle_error_deg=best(chapter4).angle_error_deg,
            chapter4_position_error_mm=best(chapter4, "position_error_mm").position_error_mm,
            mean_reaction_time_taps_by_alpha=mean_taps,
            best_angle_error_deg_by_alpha=best_by_alpha,
        ),
    )


def object_fields(ctx: Context, options: ExperimentOptions) -> dict[str, Any]:
    """The :class:`perception.experiments.results.StrategyObjectFields` of the chapter 5-6 object."""
    return {
        "object": options.strategy_object,
        "landing": options.class_landing if options.strategy_object == "class-circle" else None,
        "circle_radius_mm": options.circle_radius_mm,
        "step_mm": contour_step_mm(ctx, options),
        "delta_classes": strategy_delta_classes(ctx, options),
        "runs": strategy_runs(options),
    }
