"""Edge detection, Algorithm 1: passive against active, low and high threshold (thesis Fig. 4.2, 4.3)."""

from __future__ import annotations

from perception.experiments.active_discrimination import random_start_trials
from perception.experiments.context import Context, Progress, Silent, summarise
from perception.experiments.options import ExperimentOptions
from perception.experiments.results import (
    EdgeDetectionResult,
    EdgeExample,
    EdgeOurs,
    ThresholdLabel,
    ThresholdRecord,
    panel_key,
)
from perception.montecarlo import Trajectories, decisions_at
from perception.policies import MODES

NAME = "edge-detection"


def edge_detection(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> EdgeDetectionResult:
    """Algorithm 1: perceive the position (the decision is on the position marginal) and, when active, move
    toward the fixation class until the belief crosses the threshold. The edge is *reached* when the true
    position class at the decision lies in the edge region (the thesis's 8-11 mm classes)."""
    trajectories = random_start_trials(ctx, options, NAME, "position", progress or Silent())
    low, high = ctx.edge_region()
    centres = ctx.model.position_centres_mm
    modes: dict[str, list[ThresholdRecord]] = {}
    examples: dict[str, EdgeExample] = {}
    for mode in MODES:
        records = []
        for threshold in options.thresholds:
            decisions = decisions_at(trajectories[mode], threshold, ctx.model, ctx.test)
            on_edge = (decisions.true_position >= low) & (decisions.true_position <= high)
            records.append(summarise(decisions, on_edge))
        modes[mode] = records
        labels: tuple[tuple[ThresholdLabel, float], ...] = (
            ("low", options.low_threshold),
            ("high", options.high_threshold),
        )
        for label, threshold in labels:
            examples[panel_key(mode, label)] = _example(ctx, options, trajectories[mode], threshold)
    result = EdgeDetectionResult(
        modes=modes,
        examples=examples,
        edge_region_mm=[float(centres[low]), float(centres[high])],
        position_centres_mm=centres.tolist(),
        ours=EdgeOurs(
            low_threshold_taps={}, high_threshold_taps={}, edge_reached_high={}, edge_reached_low={}
        ),
    )
    for m in MODES:
        result.ours.low_threshold_taps[m] = result.example(m, "low").reaction_time_taps
        result.ours.high_threshold_taps[m] = result.example(m, "high").reaction_time_taps
        result.ours.edge_reached_high[m] = result.example(m, "high").edge_reached_fraction
        result.ours.edge_reached_low[m] = result.example(m, "low").edge_reached_fraction
    return result


def _example(
    ctx: Context, options: ExperimentOptions, trajectories: Trajectories, threshold: float
) -> EdgeExample:
    """The first trials' paths (true position at each tap) and the share on the edge, at ``threshold``."""
    low, high = ctx.edge_region()
    centres = ctx.model.position_centres_mm
    decisions = decisions_at(trajectories, threshold, ctx.model, ctx.test)
    paths = []
    for trial in range(min(options.examples, decisions.taps.size)):
        steps = trajectories.true_position[trial, : decisions.taps[trial]]
        paths.append([float(centres[p]) for p in steps])
    on_edge = (decisions.true_position >= low) & (decisions.true_position <= high)
    return EdgeExample(
        threshold=threshold,
        paths_mm=paths,
        edge_reached_fraction=float(on_edge.mean()),
        reaction_time_taps=float(decisions.taps.mean()),
    )
