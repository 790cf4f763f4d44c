"""Decisions are reproducible by seed, and the stepwise loop runs on any shape and tap source."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perception import experiments
from perception.exploration import ContourFollower, PerceptionSettings, fixation_target_mm
from perception.model import MeasurementModel
from perception.sensor import FingertipSensor, synthesize_pair
from perception.world import DatasetTapSource, Polygon, SensorTapSource, World

from .conftest import SMALL


@pytest.fixture(scope="module")
def context() -> experiments.Context:
    train, test = synthesize_pair(SMALL, seed=2)
    return experiments.prepare(train, test)


def test_same_seed_same_results_other_seed_other_results(context: experiments.Context) -> None:
    options = experiments.ExperimentOptions(trials=200, seed=5, thresholds=(0.0, 0.5, 0.9))
    first = experiments.run("active-discrimination", context, options)
    again = experiments.run("active-discrimination", context, options)
    other = experiments.run("active-discrimination", context, replace(options, seed=6))
    assert first.modes == again.modes
    assert first.modes != other.modes


def test_contour_run_is_reproducible_by_seed(context: experiments.Context) -> None:
    square = Polygon(((-15.0, -15.0), (15.0, -15.0), (15.0, 15.0), (-15.0, 15.0)))
    world = World.for_dataset(square, context.test)
    target = fixation_target_mm(context.model, context.test.edge_offset_mm)
    settings = PerceptionSettings(0.9, "active", target, max_taps=10)
    follower = ContourFollower(context.model, world, DatasetTapSource(context.test), settings, step_mm=3.0)
    start = world.start_pose(np.random.default_rng(0))
    runs = [follower.run(start, 8, np.random.default_rng(seed)) for seed in (1, 1, 2)]

    def decisions(steps: list) -> list:  # type: ignore[type-arg]
        return [(s.perception.decision.angle_index, s.perception.decision.taps) for s in steps]

    assert decisions(runs[0]) == decisions(runs[1])
    assert decisions(runs[0]) != decisions(runs[2])
    low, high = world.offset_limits_mm
    for step in runs[0]:
        for event in step.perception.taps:
            assert low - 1e-9 <= event.true_offset_mm <= high + 1e-9


def test_sensor_source_drives_the_loop_at_exact_poses() -> None:
    train, _ = synthesize_pair(SMALL, seed=2)
    model = MeasurementModel.from_dataset(train)
    sensor = FingertipSensor(SMALL, rng=np.random.default_rng(np.random.SeedSequence(2).spawn(3)[0]))
    world = World.for_dataset(Polygon(((0.0, 0.0), (40.0, 0.0), (20.0, 30.0))), train)
    settings = PerceptionSettings(0.9, "active", fixation_target_mm(model, train.edge_offset_mm), max_taps=8)
    follower = ContourFollower(model, world, SensorTapSource(sensor), settings, step_mm=4.0)
    steps = follower.run(world.start_pose(np.random.default_rng(3)), 5, np.random.default_rng(4))
    assert len(steps) == 5
    assert all(1 <= s.perception.decision.taps <= 8 for s in steps)
    assert all(0.0 <= s.angle_error_deg <= 180.0 for s in steps)
