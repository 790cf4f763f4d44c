"""The information-gain repositioning policy: its expectation, its choices, and the engine agreeing with the
stepwise loop."""

from __future__ import annotations

import numpy as np
import pytest

from perception.bayes import Perceiver
from perception.dataset import TactileDataset
from perception.exploration import PerceptionSettings, discrimination_trial, fixation_target_mm
from perception.infogain import InformationGainPolicy, expected_log_likelihood
from perception.model import MeasurementModel
from perception.montecarlo import decisions_at, random_starts, simulate_trajectories
from tactile_mw.errors import ConfigError

from .conftest import ReplayRng, small_setup


@pytest.fixture(scope="module")
def setup() -> tuple[MeasurementModel, TactileDataset, np.ndarray, InformationGainPolicy]:
    model, test, table = small_setup()
    return model, test, table, InformationGainPolicy(model)


def test_expected_log_likelihood_is_the_models_own_expectation(setup) -> None:  # type: ignore[no-untyped-def]
    model = setup[0]
    expected = expected_log_likelihood(model)
    prob = np.exp(model.log_prob)
    rng = np.random.default_rng(0)
    for _ in range(5):
        (a, p), (b, q) = rng.integers(0, model.class_shape, size=(2, 2))
        direct = np.mean([np.sum(prob[a, p, k] * model.log_prob[b, q, k]) for k in range(model.n_taxels)])
        assert expected[a * model.n_positions + p, b * model.n_positions + q] == pytest.approx(
            direct, rel=1e-5
        )
    # A class's own taps are best explained by itself: the diagonal is each row's maximum.
    assert np.all(expected.argmax(axis=1) == np.arange(expected.shape[0]))


def test_policy_leaves_the_flat_for_where_the_angle_shows(setup) -> None:  # type: ignore[no-untyped-def]
    model, test, _, policy = setup
    perceiver = Perceiver(model)
    on_the_flat = np.full(model.class_shape, -60.0)
    on_the_flat[:, 0] = 0.0  # certain of the position (the flat), nothing known of the angle
    perceiver.update_log_likelihood(on_the_flat)
    move = policy.move(perceiver)
    target = model.position_centres_mm[0] + move
    fixation = fixation_target_mm(model, test.edge_offset_mm)
    assert move > 0.0
    assert abs(target - fixation) <= 2 * model.position_width_mm


def test_policy_stays_when_nothing_is_left_to_learn(setup) -> None:  # type: ignore[no-untyped-def]
    model, _, _, policy = setup
    perceiver = Perceiver(model)
    certain = np.full(model.class_shape, -60.0)
    certain[2, 1] = 0.0
    perceiver.update_log_likelihood(certain)
    assert policy.move(perceiver) == 0.0


def test_truths_must_be_a_count_of_classes(setup) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match="truths"):
        InformationGainPolicy(setup[0], truths=0)


def test_engine_with_the_policy_equals_the_stepwise_trial(setup, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr("perception.montecarlo.CHUNK", 4)
    monkeypatch.setattr("perception.infogain.ROWS_PER_PASS", 3)  # rows split across passes
    model, test, table, policy = setup
    rng = np.random.default_rng(9)
    n_trials, max_taps = 24, 10
    start_angle, start_position, uniforms = random_starts(model, rng, n_trials, max_taps)
    target = fixation_target_mm(model, test.edge_offset_mm)
    trajectories = simulate_trajectories(
        model,
        table,
        test,
        start_angle,
        start_position,
        uniforms=uniforms,
        mode="active",
        target_position_mm=target,
        policy=policy,
    )
    perceiver = Perceiver(model)
    for threshold in (0.5, 0.95):
        decisions = decisions_at(trajectories, threshold, model, test)
        settings = PerceptionSettings(threshold, "active", target, max_taps)
        for i in range(n_trials):
            trial = discrimination_trial(
                perceiver,
                test,
                int(start_angle[i]),
                int(start_position[i]),
                rng=ReplayRng(uniforms[i]),  # type: ignore[arg-type]
                settings=settings,
                policy=policy,
            )
            assert trial.decision.taps == decisions.taps[i]
            assert trial.decision.angle_index == decisions.angle_index[i]
            assert trial.true_position_index == decisions.true_position[i]
