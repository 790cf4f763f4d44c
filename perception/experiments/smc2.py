"""Chapter 5, SMC2 (weighted posterior) on the chapter 5-6 object, alpha 0 to 1 (thesis Fig. 5.6)."""

from __future__ import annotations

from perception.experiments.context import Context, Progress
from perception.experiments.contours import sweep_result
from perception.experiments.options import ExperimentOptions
from perception.experiments.results import SweepResult


def smc2(ctx: Context, options: ExperimentOptions, progress: Progress | None = None) -> SweepResult:
    """Every alpha in :data:`perception.experiments.options.ALPHAS` and threshold, with the known forward
    model. On the geometric circle the runs are contour-following's circle runs (same starts and draws), so
    alpha 0 reproduces its active circle records exactly."""
    return sweep_result(ctx, options, "smc2", progress)
