"""Passive against active discrimination, against threshold and reaction time (thesis Fig. 3.14, 3.15)."""

from __future__ import annotations

import numpy as np

from perception.bayes import DecisionVariable
from perception.experiments.context import Context, Progress, Silent, best_errors, summarise
from perception.experiments.options import ExperimentOptions, experiment_stream
from perception.experiments.results import ActiveDiscriminationResult, ActiveOurs, ThresholdRecord
from perception.exploration import check_same_classes
from perception.montecarlo import Trajectories, decisions_at, random_starts
from perception.policies import MODES, Mode

NAME = "active-discrimination"


def random_start_trials(
    ctx: Context,
    options: ExperimentOptions,
    experiment: str,
    decide_on: DecisionVariable,
    progress: Progress,
) -> dict[Mode, Trajectories]:
    """Trials from random test classes, on ``experiment``'s stream. Draws: start angles, start positions
    (n_trials integers each), then the tap variates ((n_trials, max_taps) uniforms)."""
    check_same_classes(ctx.model, ctx.test)
    rng = np.random.default_rng(experiment_stream(options.seed, experiment))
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
) -> ActiveDiscriminationResult:
    """Section 3.5: passive vs active perception from random test classes, for every threshold."""
    trajectories = random_start_trials(ctx, options, NAME, "angle", progress or Silent())
    modes: dict[str, list[ThresholdRecord]] = {
        mode: [
            summarise(decisions_at(trajectories[mode], t, ctx.model, ctx.test)) for t in options.thresholds
        ]
        for mode in MODES
    }
    return ActiveDiscriminationResult(
        modes=modes,
        ours=ActiveOurs(**best_errors(modes), taps_to_minimum_error=taps_to_minimum(modes["active"])),
    )


def taps_to_minimum(records: list[ThresholdRecord], within_deg: float = 0.5) -> float:
    """Reaction time of the first threshold whose angle error is within ``within_deg`` of the minimum."""
    minimum = min(record.angle_error_deg for record in records)
    for record in records:
        if record.angle_error_deg <= minimum + within_deg:
            return record.reaction_time_taps
    return records[-1].reaction_time_taps
