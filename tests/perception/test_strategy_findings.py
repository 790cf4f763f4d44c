"""The findings of thesis chapters 5 and 6 on full-size synthetic data, with seeds fixed: SMC1 is faster,
SMC2 more accurate, and the adaptive forward model's Delta converges, on the project's default data and on
a second dataset generated with other sensor parameters and another seed.

Small trial counts (three runs of 72 steps per alpha and threshold, two thresholds) keep this to seconds
once the datasets are cached; the findings hold with margins at this size (see docs/perception-library.md,
"Chapters 5 and 6", for the figures at 2,000 trials).
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from perception import experiments
from perception.defaults import DEFAULT_SEED, load_default_datasets
from perception.experiments.results import AdaptiveResult, SweepResult
from perception.sensor import SensorParams
from tests.perception.conftest import SECOND_SEED, SECOND_SENSOR

pytestmark = pytest.mark.slow

DATASETS = {"project": (SensorParams(), DEFAULT_SEED), "second sensor": (SECOND_SENSOR, SECOND_SEED)}
OPTIONS = experiments.ExperimentOptions(trials=3 * 2 * 72, seed=1, thresholds=(0.5, 0.9))


@dataclass(frozen=True)
class Results:
    smc1: SweepResult
    smc2: SweepResult
    adaptive: AdaptiveResult


@pytest.fixture(scope="module", params=list(DATASETS))
def results(request: pytest.FixtureRequest) -> Results:
    params, seed = DATASETS[request.param]
    context = experiments.prepare(*load_default_datasets(params=params, seed=seed))
    smc1, smc2, adaptive = (experiments.run(name, context, OPTIONS) for name in ("smc1", "smc2", "adaptive"))
    assert isinstance(smc1, SweepResult) and isinstance(smc2, SweepResult)
    assert isinstance(adaptive, AdaptiveResult)
    return Results(smc1, smc2, adaptive)


def test_the_chapter_5_object_is_the_class_built_circle(results: Results) -> None:
    for result in (results.smc1, results.smc2, results.adaptive):
        assert result.object == "class-circle"
        assert result.landing == "random"


def test_smc2_is_more_accurate_than_smc1(results: Results) -> None:
    smc1, smc2 = results.smc1.ours, results.smc2.ours
    assert smc2.best_angle_error_deg < smc1.best_angle_error_deg
    for alpha in ("0.5", "1"):
        assert smc2.best_angle_error_deg_by_alpha[alpha] < smc1.best_angle_error_deg_by_alpha[alpha]
    # SMC2's experience beats chapter 4 (alpha 0) on the same runs (SMC1's gain is slight: see the docs).
    assert smc2.best_angle_error_deg < smc2.chapter4_angle_error_deg


def test_smc1_is_faster_than_smc2(results: Results) -> None:
    smc1 = results.smc1.ours.mean_reaction_time_taps_by_alpha
    smc2 = results.smc2.ours.mean_reaction_time_taps_by_alpha
    assert smc1["0"] == smc2["0"]  # alpha 0 is chapter 4 for both
    for alpha in ("0.5", "1"):
        assert smc1[alpha] < smc2[alpha]
    assert smc1["1"] < smc1["0.5"] < smc1["0"]


@pytest.mark.parametrize("strategy", ["smc1", "smc2"])
def test_adaptive_delta_converges_and_alpha_rises(results: Results, strategy: str) -> None:
    adaptive = results.adaptive
    along = adaptive.along_exploration[strategy]
    assert along.working_thresholds == list(OPTIONS.thresholds)
    assert adaptive.ours[strategy].delta_correct_late >= 0.9
    for trace in along.alpha:
        assert 0.0 < trace[-1] <= 1.0
        if strategy == "smc1":
            # Fig. 6.3: the confidence grows along the exploration as the forward model proves right.
            assert trace[-1] > trace[9] > trace[1]
