"""Chapter 6: adaptive SMC1 and SMC2 (learned Delta and alpha_t) against alpha 0 and the ideal alpha
(thesis Fig. 6.2-6.5)."""

from __future__ import annotations

import numpy as np

from perception.experiments.context import Context, Progress, Silent, best
from perception.experiments.contours import (
    ContourScores,
    circle_strategies,
    object_fields,
    of_alpha,
    run_rows,
    strategy_sweep,
)
from perception.experiments.options import ExperimentOptions
from perception.experiments.results import AdaptiveOurs, AdaptiveResult, AlongExploration, ThresholdRecord
from perception.montecarlo import ContourBatch
from perception.strategies import ADAPTIVE, StrategyConfig, StrategyName

#: The late steps of an adaptive exploration, where the learnt Delta is scored: the last half of each run.
LATE_FRACTION = 0.5
STRATEGIES: tuple[StrategyName, ...] = ("smc1", "smc2")


def ideal_alpha(records: list[ThresholdRecord]) -> float:
    """The "ideal" alpha of a chapter 5 sweep: the one > 0 reaching the lowest angle error at any threshold
    (the thesis's purple curves: chapter 5's best); ties go to the smaller alpha."""
    fixed = [(record, record.alpha) for record in records if isinstance(record.alpha, float)]
    chosen = min(
        ((record, alpha) for record, alpha in fixed if alpha > 0.0),
        key=lambda pair: (pair[0].angle_error_deg, pair[1]),
    )
    return chosen[1]


def adaptive(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> AdaptiveResult:
    """Adaptive SMC1 and SMC2 (Delta by PIG and DBN, alpha_t from the predictions' accuracy) against the
    non-adaptive (alpha 0: chapter 4) and ideal (known Delta, :func:`ideal_alpha`) curves of chapter 5's
    sweeps, on the same circle runs; and the forward model's error and alpha_t along the exploration, per
    threshold. alpha_t judges the predictions as ``options.strategy.assessment`` says. The sweeps come
    from ``ctx.sweeps`` when ``smc1`` and ``smc2`` ran first in this process, and are run here otherwise
    (about twice the time)."""
    progress = progress or Silent()
    sweeps = {strategy: strategy_sweep(ctx, options, strategy, progress) for strategy in STRATEGIES}
    configs = [
        (StrategyConfig(strategy, ADAPTIVE, assessment=options.strategy.assessment), threshold)
        for strategy in STRATEGIES
        for threshold in options.thresholds
    ]
    batch, n_runs = circle_strategies(ctx, options, configs, "adaptive smc1 and smc2", progress)
    fields = object_fields(ctx, options)
    result = AdaptiveResult(
        **fields,
        late_fraction=LATE_FRACTION,
        angle_step_deg=360.0 / ctx.model.n_angles,
        modes={},
        along_exploration={},
        ours={},
    )
    scores = ContourScores.of(ctx, batch)
    for index, strategy in enumerate(STRATEGIES):
        ideal = ideal_alpha(sweeps[strategy])
        records = [r.model_copy(update={"variant": "non-adaptive"}) for r in of_alpha(sweeps[strategy], 0.0)]
        records += [r.model_copy(update={"variant": "ideal"}) for r in of_alpha(sweeps[strategy], ideal)]
        first = index * len(options.thresholds)
        records += [
            scores.record(threshold, run_rows(first + k, n_runs), alpha=ADAPTIVE, variant="adaptive")
            for k, threshold in enumerate(options.thresholds)
        ]
        result.modes[strategy] = records
        along = _along_exploration(ctx, options, batch, result, first, sweeps[strategy])
        result.along_exploration[strategy] = along
        result.ours[strategy] = _headline(result, strategy, ideal, along)
    return result


def _along_exploration(
    ctx: Context,
    options: ExperimentOptions,
    batch: ContourBatch,
    result: AdaptiveResult,
    first: int,
    sweep: list[ThresholdRecord],
) -> AlongExploration:
    """Per threshold and step, the forward model's error and alpha_t over the runs, and how often Delta is
    the true turn (at the end, and over the late steps)."""
    if batch.alpha is None or batch.delta_classes is None:  # the engine returns them with strategies
        raise RuntimeError("simulate_contours: strategies given but no strategy diagnostics returned")
    n_runs = result.runs
    late_from = options.contour_steps - max(1, round(LATE_FRACTION * options.contour_steps))
    errors, alphas, correct, late = [], [], [], []
    for k in range(len(options.thresholds)):
        rows = run_rows(first + k, n_runs)
        delta_error = np.abs(batch.delta_classes[rows] - result.delta_classes) * result.angle_step_deg
        errors.append(delta_error.mean(axis=0).tolist())
        alphas.append(batch.alpha[rows].mean(axis=0).tolist())
        correct.append(float(np.mean(batch.delta_classes[rows, -1] == result.delta_classes)))
        late.append(float(np.mean(batch.delta_classes[rows, late_from:] == result.delta_classes)))
    # Where chapter 4's active perception works (its error below one angle class) Delta must converge;
    # at lower thresholds a step's one or two taps carry too little evidence to learn anything from.
    chapter4 = of_alpha(sweep, 0.0)
    working = [k for k, r in enumerate(chapter4) if r.angle_error_deg < result.angle_step_deg]
    return AlongExploration(
        thresholds=list(options.thresholds),
        forward_model_error_deg=errors,
        alpha=alphas,
        delta_correct_at_end=correct,
        delta_correct_late=late,
        working_thresholds=[options.thresholds[k] for k in working],
    )


def _headline(result: AdaptiveResult, strategy: str, ideal: float, along: AlongExploration) -> AdaptiveOurs:
    adaptive_records = result.curve(strategy, "adaptive")
    chosen = best(adaptive_records)
    working = [along.thresholds.index(t) for t in along.working_thresholds]
    late = along.delta_correct_late
    return AdaptiveOurs(
        angle_error_deg=chosen.angle_error_deg,
        at_threshold=chosen.threshold,
        reaction_time_taps=chosen.reaction_time_taps,
        position_error_mm=best(adaptive_records, "position_error_mm").position_error_mm,
        ideal_alpha=ideal,
        ideal_angle_error_deg=best(result.curve(strategy, "ideal")).angle_error_deg,
        non_adaptive_angle_error_deg=best(result.curve(strategy, "non-adaptive")).angle_error_deg,
        delta_correct_at_end=float(np.mean(along.delta_correct_at_end)),
        delta_correct_late=float(np.mean([late[k] for k in working])) if working else float("nan"),
        alpha_at_step_10=float(np.mean([trace[min(9, len(trace) - 1)] for trace in along.alpha])),
        alpha_at_end=float(np.mean([trace[-1] for trace in along.alpha])),
    )
