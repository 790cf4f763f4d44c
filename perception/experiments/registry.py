"""The experiments by name, and :func:`run`, which adds each result's name, configuration, timing and the
thesis's values."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from perception.experiments.active_discrimination import active_discrimination
from perception.experiments.adaptive import adaptive
from perception.experiments.context import Context, Progress
from perception.experiments.contour_following import contour_following
from perception.experiments.edge_detection import edge_detection
from perception.experiments.fingertips import fingertips
from perception.experiments.infogain import infogain
from perception.experiments.options import ExperimentOptions
from perception.experiments.passive_discrimination import passive_discrimination
from perception.experiments.results import ExperimentResult
from perception.experiments.smc1 import smc1
from perception.experiments.smc2 import smc2
from perception.experiments.thesis import THESIS
from tactile_mw.errors import ConfigError

ExperimentFunction = Callable[[Context, ExperimentOptions, "Progress | None"], ExperimentResult]

#: The experiments in the order ``tmw experiment`` lists them (the order has no effect on any result: each
#: experiment's random stream is keyed by its name, :data:`perception.experiments.options.STREAM_KEYS`).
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
) -> ExperimentResult:
    """Run one experiment by name; the result adds its name, configuration, timing and the thesis's values."""
    if name not in EXPERIMENTS:
        raise ConfigError(f"experiment: unknown {name!r}; choose from {', '.join(EXPERIMENTS)}")
    began = time.perf_counter()
    result = EXPERIMENTS[name](ctx, options, progress)
    result.experiment = name
    result.config = ctx.config(options)
    result.thesis = THESIS.get(name, {})
    result.elapsed_s = time.perf_counter() - began
    return result


def results_path(out: Path, name: str) -> Path:
    return out / f"{name}.json"
