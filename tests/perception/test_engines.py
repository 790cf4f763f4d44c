"""The vectorised Monte Carlo engines make the same decisions as the stepwise loops on the same draws."""

from __future__ import annotations

import numpy as np
import pytest

from perception.bayes import Perceiver
from perception.exploration import (
    ContourFollower,
    PerceptionSettings,
    discrimination_trial,
    fixation_target_mm,
)
from perception.montecarlo import (
    LineBundle,
    SharedWorld,
    decisions_at,
    random_starts,
    simulate_contours,
    simulate_trajectories,
)
from perception.world import Circle, ClassContour, DatasetTapSource, Line, World

from .conftest import ReplayRng

pytestmark = pytest.mark.usefixtures("small_chunks")


@pytest.mark.parametrize("mode", ["passive", "active"])
@pytest.mark.parametrize("decide_on", ["angle", "position"])
def test_discrimination_engine_equals_stepwise(setup, mode, decide_on) -> None:  # type: ignore[no-untyped-def]
    model, test, table = setup
    rng = np.random.default_rng(7)
    n_trials, max_taps = 80, 12
    start_angle, start_position, uniforms = random_starts(model, rng, n_trials, max_taps)
    target = fixation_target_mm(model, test.edge_offset_mm)
    trajectories = simulate_trajectories(
        model,
        table,
        test,
        start_angle,
        start_position,
        uniforms=uniforms,
        mode=mode,
        target_position_mm=target,
        decide_on=decide_on,
        stop_threshold=0.99,
    )
    perceiver = Perceiver(model, decide_on=decide_on)
    for threshold in (0.0, 0.3, 0.9, 0.99):
        decisions = decisions_at(trajectories, threshold, model, test)
        settings = PerceptionSettings(threshold, mode, target, max_taps, decide_on)
        for i in range(n_trials):
            trial = discrimination_trial(
                perceiver,
                test,
                int(start_angle[i]),
                int(start_position[i]),
                rng=ReplayRng(uniforms[i]),  # type: ignore[arg-type]
                settings=settings,
            )
            assert trial.decision.taps == decisions.taps[i]
            assert trial.decision.angle_index == decisions.angle_index[i]
            assert trial.decision.position_index == decisions.position_index[i]
            assert trial.true_position_index == decisions.true_position[i]
            assert trial.capped == decisions.capped[i]
            assert trial.angle_error_deg == pytest.approx(decisions.angle_error_deg[i])
            assert trial.position_error_mm == pytest.approx(decisions.position_error_mm[i])


@pytest.mark.parametrize("object_name", ["circle", "line", "class-circle", "class-circle-carried"])
def test_contour_engine_equals_stepwise(setup, object_name) -> None:  # type: ignore[no-untyped-def]
    model, test, table = setup
    thresholds = np.array([0.0, 0.6, 0.95, 0.0, 0.6, 0.95])
    active = np.array([False, False, False, True, True, True])
    n_runs, n_steps, max_taps, step_mm = 6, 10, 8, 3.0
    line_angles = test.angles_deg[np.arange(n_runs) % test.n_angles]
    target = fixation_target_mm(model, test.edge_offset_mm)

    def world_of(run: int) -> World:
        if object_name.startswith("class-circle"):
            landing = "carried" if object_name.endswith("carried") else "random"
            return ClassContour.of_dataset(test, 25.0, landing=landing)
        shape = Circle(25.0) if object_name == "circle" else Line(float(line_angles[run]))
        return World.for_dataset(shape, test)

    starts = np.stack([world_of(r).start_pose(np.random.default_rng(100 + r)) for r in range(n_runs)])
    seeds = np.random.SeedSequence(11).spawn(n_runs)
    uniforms = np.stack([np.random.default_rng(s).random(n_steps * (max_taps + 1)) for s in seeds])
    if object_name != "line":
        worlds: LineBundle | SharedWorld = SharedWorld(world_of(0))
    else:
        worlds = LineBundle(line_angles, test.edge_offset_mm, world_of(0).offset_limits_mm)
    batch = simulate_contours(
        model,
        table,
        test,
        worlds,
        starts,
        uniforms=uniforms,
        thresholds=thresholds,
        active=active,
        n_steps=n_steps,
        step_mm=step_mm,
        target_position_mm=target,
        max_taps=max_taps,
        batch_size=4,  # fewer slots than runs: finished runs hand their slots on
    )
    for r in range(n_runs):
        mode = "active" if active[r] else "passive"
        settings = PerceptionSettings(float(thresholds[r]), mode, target, max_taps)
        follower = ContourFollower(model, world_of(r), DatasetTapSource(test), settings, step_mm)
        steps = follower.run(starts[r], n_steps, np.random.default_rng(seeds[r]))
        for k, step in enumerate(steps):
            assert step.perception.decision.taps == batch.taps[r, k]
            assert step.perception.decision.angle_index == batch.angle_index[r, k]
            assert step.perception.decision.position_index == batch.position_index[r, k]
            np.testing.assert_array_equal(step.perception.pose, batch.decision_pose[r, k])
            assert step.angle_error_deg == pytest.approx(batch.angle_error_deg(model)[r, k])
            assert step.position_error_mm == pytest.approx(batch.position_error_mm(model)[r, k])
