"""The offline experiments of thesis chapters 3 to 6 (and one beyond), as functions returning typed results.

=========================  ==============================================================  =============
name                       what                                                            thesis
=========================  ==============================================================  =============
passive-discrimination     passive perception over every class, error by position class    Fig. 3.12
active-discrimination      passive vs active against threshold and reaction time           Fig. 3.14-15
edge-detection             Algorithm 1, passive vs active, low and high threshold           Fig. 4.2-4.3
contour-following          Algorithm 2 on a line and a circle                               Fig. 4.7-4.9
smc1, smc2                 the weighted prior / posterior on a circle, alpha 0 to 1         Fig. 5.5, 5.6
adaptive                   learned Delta and alpha_t against alpha 0 and the ideal          Fig. 6.2-6.5
infogain                   repositioning by information gain against eq. 3.12              (beyond)
=========================  ==============================================================  =============

One module per experiment; :mod:`~perception.experiments.options` holds the thresholds, options and random
streams, :mod:`~perception.experiments.thesis` the thesis's values, :mod:`~perception.experiments.results`
the result models, :mod:`~perception.experiments.contours` the contour runs the contour experiments share,
:mod:`~perception.experiments.registry` the experiments by name.

Each result holds ``modes``: for ``passive`` and ``active``, one record per threshold with at least the
means of ``angle_error_deg``, ``position_error_mm`` and ``reaction_time_taps``, so other tools can read them.
The chapter 5-6 results add the strategy's ``alpha`` to each record (one curve per alpha or variant). They
run on :attr:`ExperimentOptions.strategy_object`: by default the thesis's circle "constructed with real
tactile data", which turns by whole angle classes (:class:`perception.world.ClassContour`, each step landing
at a random offset as Algorithm 2's perception begins), or contour-following's geometric circle, whose runs
they then reuse, so that alpha 0 is its active curve exactly. The information-gain experiment reuses
active-discrimination's trials (its stream and draws), so its fixation curve is that experiment's exactly.
(docs/perception-library.md, "Chapters 5 and 6", gives the figures of both objects and both landings.)

Monte Carlo design. A *trial* is one perception ending in a decision. Chapter 3 trials start at a random
test class (``passive-discrimination`` visits every class equally often instead, to map the error per
class); every threshold and both modes see the same start classes and tap draws (common random numbers),
which is exact and lets one trajectory per trial serve every threshold (see :mod:`perception.montecarlo`).
In contour following a trial is one exploration step; the ``trials`` steps of each mode and threshold are
split evenly between the line and the circle, in runs of ``contour_steps`` steps, each run starting at a
random point of the object at a random offset. Randomness: each experiment has its own stream of
``SeedSequence(seed)``, keyed by its name (:func:`~perception.experiments.options.experiment_stream`),
drawn in a fixed order documented in each function.
"""

from perception.episode import DEFAULT_MAX_TAPS
from perception.experiments.context import Context, Progress, Silent, prepare
from perception.experiments.contours import (
    CLASS_CIRCLE_TURN,
    CONTOUR_OBJECTS,
    ContourRuns,
    ContourScores,
    contour_runs,
    contour_step_mm,
    known_delta_classes,
    object_strategy,
    strategy_delta_classes,
    strategy_sweep,
)
from perception.experiments.options import (
    ALPHAS,
    STRATEGY_OBJECTS,
    STREAM_KEYS,
    THRESHOLDS,
    ExperimentOptions,
    StrategyObject,
    experiment_stream,
)
from perception.experiments.registry import EXPERIMENTS, ExperimentFunction, results_path, run
from perception.experiments.results import RESULT_MODELS, ExperimentResult, ThresholdRecord, load_result
from perception.experiments.thesis import THESIS

__all__ = [
    "ALPHAS",
    "CLASS_CIRCLE_TURN",
    "CONTOUR_OBJECTS",
    "DEFAULT_MAX_TAPS",
    "EXPERIMENTS",
    "RESULT_MODELS",
    "STRATEGY_OBJECTS",
    "STREAM_KEYS",
    "THESIS",
    "THRESHOLDS",
    "Context",
    "ContourRuns",
    "ContourScores",
    "ExperimentFunction",
    "ExperimentOptions",
    "ExperimentResult",
    "Progress",
    "Silent",
    "StrategyObject",
    "ThresholdRecord",
    "contour_runs",
    "contour_step_mm",
    "experiment_stream",
    "known_delta_classes",
    "load_result",
    "object_strategy",
    "prepare",
    "results_path",
    "run",
    "strategy_delta_classes",
    "strategy_sweep",
]
