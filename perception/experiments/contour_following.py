"""Contour following, Algorithm 2, on a line and a circle (thesis Fig. 4.7-4.9)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from perception.episode import PerceptionSettings
from perception.experiments.context import Context, Progress, Silent, best, best_errors
from perception.experiments.contours import (
    ContourRuns,
    ContourScores,
    contour_runs,
    contour_step_mm,
    object_strategy,
    run_rows,
    simulate_runs,
)
from perception.experiments.options import ExperimentOptions
from perception.experiments.results import (
    ContourFollowingResult,
    ContourObject,
    ContourOurs,
    ContourPanel,
    ContourPaths,
    ThresholdLabel,
    ThresholdRecord,
    panel_key,
)
from perception.exploration import ContourFollower
from perception.policies import MODES
from perception.strategies import StrategyConfig
from perception.world import DatasetTapSource, Line, World

NAME = "contour-following"
#: The objects of contour-following, each with its own runs.
OBJECTS = ("line", "circle")


def contour_following(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> ContourFollowingResult:
    """Algorithm 2 on a line and a circle, passive and active, every threshold, side by side.

    The runs and their draws are :func:`perception.experiments.contours.contour_runs`'. Every threshold and
    mode reuses the same runs (common random numbers).
    """
    progress = progress or Silent()
    step_mm = contour_step_mm(ctx, options)
    objects: dict[str, ContourObject] = {}
    paths: dict[str, ContourPaths] = {}
    for name in OBJECTS:
        runs = contour_runs(ctx, options, name)
        strategy = object_strategy(ctx, options, name)
        objects[name] = _object_curves(ctx, options, runs, strategy, progress)
        paths[name] = _example_paths(
            ctx,
            options,
            world=runs.worlds[0],
            start=runs.starts[0],
            seed=runs.seeds[0],
            step_mm=step_mm,
            strategy=strategy,
        )
    combined: dict[str, list[ThresholdRecord]] = {
        mode: _mean_records([objects[name].modes[mode] for name in OBJECTS]) for mode in MODES
    }
    return ContourFollowingResult(
        modes=combined,
        objects=objects,
        paths=paths,
        step_mm=step_mm,
        circle_radius_mm=options.circle_radius_mm,
        ours=ContourOurs(
            **best_errors(combined), active_best_angle_taps=best(combined["active"]).reaction_time_taps
        ),
    )


def _object_curves(
    ctx: Context, options: ExperimentOptions, runs: ContourRuns, strategy: StrategyConfig, progress: Progress
) -> ContourObject:
    """Every (mode, threshold) on one object's runs, side by side in one batch."""
    n_runs = runs.n_runs
    configs = [(mode, float(t)) for mode in MODES for t in options.thresholds]
    progress.start(f"contour following: {runs.name}", n_runs * len(configs))
    batch = simulate_runs(
        ctx,
        options,
        runs,
        thresholds=[t for _, t in configs],
        active=[mode == "active" for mode, _ in configs],
        strategies=None if strategy.strategy == "none" else [strategy] * len(configs),
        progress=progress,
    )
    scores = ContourScores.of(ctx, batch)
    modes: dict[str, list[ThresholdRecord]] = {mode: [] for mode in MODES}
    for index, (mode, threshold) in enumerate(configs):
        modes[mode].append(scores.record(threshold, run_rows(index, n_runs)))
    return ContourObject(modes=modes, runs=n_runs)


def _mean_records(curves: list[list[ThresholdRecord]]) -> list[ThresholdRecord]:
    """Threshold by threshold, the mean of every measured quantity over the curves (the objects)."""
    combined = []
    for records in zip(*curves, strict=True):
        measured = records[0].model_dump(exclude_unset=True)
        combined.append(
            ThresholdRecord(
                **{key: float(np.mean([getattr(record, key) for record in records])) for key in measured}
            )
        )
    return combined


def _example_paths(
    ctx: Context,
    options: ExperimentOptions,
    *,
    world: World,
    start: npt.NDArray[np.float64],
    seed: np.random.SeedSequence,
    step_mm: float,
    strategy: StrategyConfig,
) -> ContourPaths:
    """The traced paths of one run (its start and draws) with the stepwise controller, for Fig. 4.7/4.8."""
    shape = world.shape
    low, high = world.offset_limits_mm
    panels = {}
    labels: tuple[tuple[ThresholdLabel, float], ...] = (
        ("low", options.low_threshold),
        ("high", options.high_threshold),
    )
    for mode in MODES:
        for label, threshold in labels:
            settings = PerceptionSettings(threshold, mode, ctx.target_mm, options.max_taps)
            source = DatasetTapSource(ctx.test)
            follower = ContourFollower(ctx.model, world, source, settings, step_mm, strategy)
            steps = follower.run(start, options.contour_steps, np.random.default_rng(seed))
            panels[panel_key(mode, label)] = ContourPanel(
                threshold=threshold,
                taps=[[list(event.pose) for event in step.perception.taps] for step in steps],
                decisions=[list(step.perception.taps[-1].pose) for step in steps],
                angle_error_deg=float(np.mean([step.angle_error_deg for step in steps])),
                reaction_time_taps=float(np.mean([step.perception.decision.taps for step in steps])),
            )
    return ContourPaths(
        outline=shape.outline(400).tolist(),
        band_mm=[low - world.edge_offset_mm, high - world.edge_offset_mm],
        shape=type(shape).__name__,
        line_angle_deg=shape.angle_deg if isinstance(shape, Line) else None,
        panels=panels,
    )
