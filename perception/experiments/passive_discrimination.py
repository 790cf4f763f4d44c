"""Passive (and active) perception over every class, the error by position class (thesis Fig. 3.12)."""

from __future__ import annotations

import math

import numpy as np

from perception.experiments.context import Context, Progress, Silent, summarise
from perception.experiments.options import ExperimentOptions, experiment_stream
from perception.experiments.results import (
    ByPosition,
    ClassMap,
    PassiveDiscriminationResult,
    PassiveOurs,
    ThresholdRecord,
)
from perception.exploration import check_same_classes
from perception.montecarlo import Trajectories, decisions_at
from perception.policies import MODES

NAME = "passive-discrimination"


def passive_discrimination(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> PassiveDiscriminationResult:
    """Every class is the start of ``ceil(trials / n_classes)`` trials; passive and active perception.

    Draws, from the experiment's stream: the tap variates, (n_trials, max_taps) uniforms.
    """
    progress = progress or Silent()
    check_same_classes(ctx.model, ctx.test)
    n_angles, n_positions = ctx.model.class_shape
    per_class = max(1, math.ceil(options.trials / (n_angles * n_positions)))
    angle, position = np.meshgrid(np.arange(n_angles), np.arange(n_positions), indexing="ij")
    start_angle = np.repeat(angle.ravel(), per_class)
    start_position = np.repeat(position.ravel(), per_class)
    rng = np.random.default_rng(experiment_stream(options.seed, NAME))
    uniforms = rng.random((start_angle.size, options.max_taps))
    modes: dict[str, list[ThresholdRecord]] = {}
    by_position: dict[str, ByPosition] = {}
    class_map: dict[str, ClassMap] = {}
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
        modes[mode], by_position[mode], class_map[mode] = _by_class(ctx, options, trajectories, per_class)
    passive = by_position["passive"]
    return PassiveDiscriminationResult(
        modes=modes,
        by_position=by_position,
        class_map=class_map,
        position_centres_mm=ctx.model.position_centres_mm.tolist(),
        angles_deg=ctx.model.angles_deg.tolist(),
        trials_per_class=per_class,
        ours=PassiveOurs(
            best_position_mm=passive.best_position_mm,
            best_angle_error_deg=passive.best_position_error_deg,
            at_threshold=passive.best_position_threshold,
            reaction_time_taps=passive.best_position_taps,
        ),
    )


def _by_class(
    ctx: Context, options: ExperimentOptions, trajectories: Trajectories, per_class: int
) -> tuple[list[ThresholdRecord], ByPosition, ClassMap]:
    """One mode's records, its error by start position class and its map of the error by class."""
    n_angles, n_positions = ctx.model.class_shape
    records, by_position_error, by_position_taps, maps = [], [], [], []
    for threshold in options.thresholds:
        decisions = decisions_at(trajectories, threshold, ctx.model, ctx.test)
        records.append(summarise(decisions))
        per_class_error = decisions.angle_error_deg.reshape(n_angles, n_positions, per_class).mean(axis=2)
        by_position_error.append(per_class_error.mean(axis=0).tolist())
        taps = decisions.taps.reshape(n_angles, n_positions, per_class).mean(axis=(0, 2))
        by_position_taps.append(taps.tolist())
        maps.append(per_class_error)
    errors = np.asarray(by_position_error)  # (thresholds, positions)
    best_threshold = errors.argmin(axis=0)
    best_position = int(errors.min(axis=0).argmin())
    chosen = int(best_threshold[best_position])
    by_position = ByPosition(
        angle_error_deg=by_position_error,
        reaction_time_taps=by_position_taps,
        best_angle_error_deg=errors.min(axis=0).tolist(),
        best_threshold=[options.thresholds[i] for i in best_threshold],
        best_position_mm=float(ctx.model.position_centres_mm[best_position]),
        best_position_index=best_position,
        best_position_error_deg=float(errors[chosen, best_position]),
        best_position_threshold=options.thresholds[chosen],
        best_position_taps=float(by_position_taps[chosen][best_position]),
    )
    class_map = ClassMap(threshold=options.thresholds[chosen], angle_error_deg=maps[chosen].tolist())
    return records, by_position, class_map
