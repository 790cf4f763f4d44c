"""Beyond the thesis: active discrimination repositioning by information gain against eq. 3.12's fixation
point, on the same trials."""

from __future__ import annotations

import numpy as np

from perception.experiments.context import Context, Progress, Silent, best, summarise
from perception.experiments.options import ExperimentOptions, experiment_stream
from perception.experiments.results import (
    InfogainOurs,
    InfogainResult,
    PolicyPair,
    TapPositions,
    ThresholdRecord,
)
from perception.exploration import check_same_classes
from perception.infogain import InformationGainPolicy
from perception.montecarlo import Trajectories, decisions_at, random_starts

#: The thresholds whose reaction times and errors the headline compares (those studied).
SHOWN_THRESHOLDS = (0.5, 0.9, 0.99)


def infogain(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> InfogainResult:
    """Active discrimination with the fixation policy (eq. 3.12) against the information-gain policy
    (:mod:`perception.infogain`), on the same trials: those of ``active-discrimination`` (its stream and
    draws), so the fixation curve is that experiment's active curve exactly."""
    progress = progress or Silent()
    check_same_classes(ctx.model, ctx.test)
    rng = np.random.default_rng(experiment_stream(options.seed, "active-discrimination"))
    start_angle, start_position, uniforms = random_starts(ctx.model, rng, options.trials, options.max_taps)
    policies: dict[str, InformationGainPolicy | None] = {
        "active": None,
        "infogain": InformationGainPolicy(ctx.model),
    }
    modes: dict[str, list[ThresholdRecord]] = {}
    tap_positions: dict[str, TapPositions] = {}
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
            summarise(decisions_at(trajectories, t, ctx.model, ctx.test)) for t in options.thresholds
        ]
        tap_positions[name] = _tap_positions(ctx, trajectories)
    return InfogainResult(
        modes=modes, tap_positions=tap_positions, fixation_mm=ctx.target_mm, ours=_headline(options, modes)
    )


def _tap_positions(ctx: Context, trajectories: Trajectories) -> TapPositions:
    """Where the fingertip taps once it has moved: the policy's chosen classes, over all later taps."""
    later = trajectories.true_position[:, 1:]
    tapped = ctx.model.position_centres_mm[later[later >= 0]]
    return TapPositions(
        mean_tap_position_mm=float(tapped.mean()) if tapped.size else float("nan"),
        tap_position_sd_mm=float(tapped.std()) if tapped.size else float("nan"),
    )


def _headline(options: ExperimentOptions, modes: dict[str, list[ThresholdRecord]]) -> InfogainOurs:
    at = {t: i for i, t in enumerate(options.thresholds)}
    shown = [t for t in SHOWN_THRESHOLDS if t in at]
    fixation, gain = modes["active"], modes["infogain"]
    compared = {
        **{
            f"reaction_time_taps_at_{t:g}": PolicyPair(
                fixation=fixation[at[t]].reaction_time_taps, infogain=gain[at[t]].reaction_time_taps
            )
            for t in shown
        },
        **{
            f"angle_error_deg_at_{t:g}": PolicyPair(
                fixation=fixation[at[t]].angle_error_deg, infogain=gain[at[t]].angle_error_deg
            )
            for t in shown
        },
    }
    return InfogainOurs(
        fixation_best_angle_error_deg=best(fixation).angle_error_deg,
        infogain_best_angle_error_deg=best(gain).angle_error_deg,
        **compared,
    )
