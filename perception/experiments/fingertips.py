"""Future work (chapter 7): active perception with 1, 2 and 3 fingertips, their likelihoods fused
(:mod:`perception.multi_fingertip` simulates it; :mod:`perception.fusion` is the model)."""

from __future__ import annotations

from typing import Any

from perception.experiments.context import Context, Progress
from perception.experiments.options import ExperimentOptions
from perception.experiments.results import ExperimentResult, ThresholdRecord


class FingertipsResult(ExperimentResult):
    """``modes``: one curve per layout (``1 fingertip``, ``2 fingertips``, ...); ``layouts``: the same
    records with each layout's offsets; ``ours``: reaction time and angle error at 0.5, 0.9 and 0.99."""

    ours: dict[str, Any]
    circle_radius_mm: float
    spacing_mm: float
    direction: str
    curvature: str = "straight"
    trials: int
    layouts: list[dict[str, Any]]


def fingertips(
    ctx: Context, options: ExperimentOptions, progress: Progress | None = None
) -> FingertipsResult:
    """1, 2 and 3 fingertips on the simulated circle, on the experiment's own stream."""
    from perception.multi_fingertip import fingertips_experiment, mode_name

    result = fingertips_experiment(ctx, options, progress)
    return FingertipsResult(
        modes={
            mode_name(layout.fingertips): [
                ThresholdRecord(**record.model_dump()) for record in layout.records
            ]
            for layout in result.layouts
        },
        ours=result.ours(),
        circle_radius_mm=result.circle_radius_mm,
        spacing_mm=result.spacing_mm,
        direction=result.direction,
        curvature=result.curvature,
        trials=result.trials,
        layouts=[layout.model_dump() for layout in result.layouts],
    )
