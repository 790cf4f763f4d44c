"""The chapter 5-6 strategies: alpha 0 is chapter 4, a known forward model predicts exactly, the PIG/DBN
estimate finds a known shift, alpha_t follows the predictions' accuracy, and the engine makes the stepwise
strategy's decisions."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from perception import bayes
from perception.bayes import Perceiver
from perception.exploration import ContourFollower, PerceptionSettings, fixation_target_mm
from perception.model import MeasurementModel
from perception.montecarlo import SharedWorld, simulate_contours
from perception.strategies import (
    RunStrategies,
    Strategy,
    StrategyConfig,
    dbn_step,
    information_loss,
    pig_event,
    signed_shift,
)
from perception.world import Circle, ClassContour, DatasetTapSource, World
from tactile_mw.errors import ConfigError

RADIUS_MM = 12.0


pytestmark = pytest.mark.usefixtures("small_chunks")


# --- configuration ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"strategy": "smc3"}, "strategy"),
        ({"strategy": "smc1", "alpha": 1.5}, "alpha"),
        ({"strategy": "smc1", "alpha": "fast"}, "alpha"),
        ({"strategy": "smc1", "alpha": True}, "alpha"),
        ({"strategy": "smc2", "delta": "learned"}, "delta"),
        ({"strategy": "smc2", "delta": 1.5}, "delta"),
        ({"strategy": "smc2", "gamma": 1}, "gamma"),
        ({"strategy": "smc1", "alpha": "adaptive", "assessment": "guess"}, "assessment"),
    ],
)
def test_bad_strategy_settings_name_the_field(fields: dict, named: str) -> None:
    with pytest.raises(ConfigError, match=named):
        StrategyConfig.from_mapping(fields)


def test_adaptive_alpha_learns_delta_unless_it_is_given() -> None:
    assert StrategyConfig.from_mapping({"strategy": "smc1", "alpha": "adaptive"}).adaptive_delta
    known = StrategyConfig.from_mapping({"strategy": "smc1", "alpha": "adaptive", "delta": 2})
    assert not known.adaptive_delta
    assert known.known_delta_classes == 2
    assert not StrategyConfig("smc2", 0.5).adaptive_delta


# --- alpha 0 is chapter 4 -----------------------------------------------------------------------------------
def _follow(setup, config: StrategyConfig | None, threshold: float = 0.9, seed: int = 5):  # type: ignore[no-untyped-def]
    model, test, _ = setup
    world = World.for_dataset(Circle(RADIUS_MM), test)
    target = fixation_target_mm(model, test.edge_offset_mm)
    settings = PerceptionSettings(threshold, "active", target, max_taps=8)
    follower = ContourFollower(
        model, world, DatasetTapSource(test), settings, 2 * math.pi * RADIUS_MM / 12, config
    )
    start = world.start_pose(np.random.default_rng(seed))
    return follower.run(start, 12, np.random.default_rng(seed + 1))


@pytest.mark.parametrize("strategy", ["smc1", "smc2"])
def test_alpha_zero_reproduces_no_strategy_bit_for_bit(setup, strategy: str) -> None:  # type: ignore[no-untyped-def]
    plain = _follow(setup, None)
    zero = _follow(setup, StrategyConfig(strategy, 0.0))  # type: ignore[arg-type]
    assert len(plain) == len(zero) == 12
    for a, b in zip(plain, zero, strict=True):
        assert a.perception.decision == b.perception.decision  # every field, floats compared exactly
        assert a.perception.taps == b.perception.taps
    # A non-zero alpha does change the run: the comparison above can fail.
    other = _follow(setup, StrategyConfig(strategy, 1.0))  # type: ignore[arg-type]
    assert [s.perception.decision for s in other] != [s.perception.decision for s in plain]


def test_engine_with_alpha_zero_equals_engine_without_strategies(setup) -> None:  # type: ignore[no-untyped-def]
    model, test, table = setup
    kwargs = _engine_inputs(setup, n_runs=6)
    plain = simulate_contours(model, table, test, **kwargs)
    configs = [StrategyConfig("smc1", 0.0), StrategyConfig("smc2", 0.0)] * 3
    zero = simulate_contours(model, table, test, **kwargs, strategies=RunStrategies.from_configs(configs))
    for name in ("angle_index", "position_index", "taps", "capped", "decision_pose", "true_angle_deg"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(zero, name))


# --- the engine makes the stepwise strategy's decisions -------------------------------------------------------
def _world(test, class_built: bool) -> World:  # type: ignore[no-untyped-def]
    if class_built:
        return ClassContour.of_dataset(test, RADIUS_MM)
    return World.for_dataset(Circle(RADIUS_MM), test)


def _engine_inputs(  # type: ignore[no-untyped-def]
    setup, n_runs: int, n_steps: int = 12, max_taps: int = 8, class_built: bool = False
) -> dict:
    model, test, _ = setup
    world = _world(test, class_built)
    starts = np.stack([world.start_pose(np.random.default_rng(200 + r)) for r in range(n_runs)])
    seeds = np.random.SeedSequence(17).spawn(n_runs)
    uniforms = np.stack([np.random.default_rng(s).random(n_steps * (max_taps + 1)) for s in seeds])
    thresholds = np.array([0.0, 0.5, 0.9, 0.99, 0.7, 0.3])[np.arange(n_runs) % 6]
    return {
        "worlds": SharedWorld(world),
        "start_poses": starts,
        "uniforms": uniforms,
        "thresholds": thresholds,
        "active": np.ones(n_runs, dtype=bool),
        "n_steps": n_steps,
        "step_mm": 2 * math.pi * RADIUS_MM / model.n_angles,
        "target_position_mm": fixation_target_mm(model, test.edge_offset_mm),
        "max_taps": max_taps,
        "batch_size": 4,  # fewer slots than runs: runs hand their slots on, strategy state included
    }


@pytest.mark.parametrize(
    "config",
    [
        StrategyConfig("smc1", 0.6),
        StrategyConfig("smc1", 1.0),
        StrategyConfig("smc2", 0.6),
        StrategyConfig("smc2", 1.0),
        StrategyConfig("smc1", "adaptive"),
        StrategyConfig("smc2", "adaptive"),
        StrategyConfig("smc2", 0.8, "adaptive"),
        StrategyConfig("smc1", "adaptive", assessment="posterior"),
        StrategyConfig("smc2", "adaptive", assessment="as-written"),
    ],
    ids=lambda c: c.describe(),
)
@pytest.mark.parametrize("class_built", [False, True], ids=["circle", "class-circle"])
def test_engine_equals_stepwise_strategy(setup, config: StrategyConfig, class_built: bool) -> None:  # type: ignore[no-untyped-def]
    model, test, table = setup
    n_runs = 6
    kwargs = _engine_inputs(setup, n_runs, class_built=class_built)
    batch = simulate_contours(
        model, table, test, **kwargs, strategies=RunStrategies.from_configs([config] * n_runs)
    )
    assert batch.alpha is not None and batch.delta_classes is not None
    world = _world(test, class_built)
    seeds = np.random.SeedSequence(17).spawn(n_runs)
    for r in range(n_runs):
        settings = PerceptionSettings(
            float(kwargs["thresholds"][r]), "active", kwargs["target_position_mm"], 8
        )
        follower = ContourFollower(model, world, DatasetTapSource(test), settings, kwargs["step_mm"], config)
        pose = kwargs["start_poses"][r]
        rng = np.random.default_rng(seeds[r])
        follower.strategy.restart()
        for k in range(kwargs["n_steps"]):
            step, pose = follower.step(pose, rng)
            decision = step.perception.decision
            assert decision.taps == batch.taps[r, k]
            assert decision.angle_index == batch.angle_index[r, k]
            assert decision.position_index == batch.position_index[r, k]
            np.testing.assert_array_equal(step.perception.pose, batch.decision_pose[r, k])
            last = follower.strategy.last
            assert last is not None
            assert last.alpha_next == batch.alpha[r, k]
            assert last.delta_next == batch.delta_classes[r, k]


# --- a known forward model with alpha 1 and perfect perception predicts exactly ------------------------------
def _certain(model: MeasurementModel, angle: int, position: int) -> np.ndarray:
    """A perfectly informative tap: the true class is e^60 times likelier than any other."""
    log_likelihood = np.full(model.class_shape, -60.0)
    log_likelihood[angle, position] = 0.0
    return log_likelihood


@pytest.mark.parametrize("delta", [1, -2])
def test_weighted_prior_with_alpha_one_is_the_shifted_posterior(setup, delta: int) -> None:  # type: ignore[no-untyped-def]
    model = setup[0]
    perceiver = Perceiver(model)
    strategy = Strategy(model, StrategyConfig("smc1", 1.0, delta))
    angle, position = 3, 2
    previous = np.zeros(model.class_shape)
    for step in range(8):
        strategy.start_step(perceiver)
        if step > 0:
            # Before any tap the prior is the prediction: the previous posterior moved delta classes.
            np.testing.assert_allclose(
                perceiver.posterior, np.roll(previous, delta, axis=0), rtol=1e-5, atol=1e-30
            )
            assert perceiver.decision(0.99).angle_index == angle
        perceiver.update_log_likelihood(_certain(model, angle, position))
        decision = strategy.finish_step(perceiver, perceiver.decision(0.99))
        assert (decision.angle_index, decision.position_index) == (angle, position)
        previous = perceiver.posterior
        angle = (angle + delta) % model.n_angles


def test_weighted_posterior_with_alpha_one_decides_the_prediction(setup) -> None:  # type: ignore[no-untyped-def]
    """With alpha 1 SMC2 acts on the prediction alone, whatever this step perceived."""
    model = setup[0]
    perceiver = Perceiver(model)
    strategy = Strategy(model, StrategyConfig("smc2", 1.0, 1))
    strategy.start_step(perceiver)
    perceiver.update_log_likelihood(_certain(model, 4, 2))
    first = strategy.finish_step(perceiver, perceiver.decision(0.9))
    assert (first.angle_index, first.position_index) == (4, 2)
    for step in range(1, 6):
        strategy.start_step(perceiver)
        perceiver.update_log_likelihood(_certain(model, 0, 5))  # a confidently wrong perception
        raw = perceiver.decision(0.9)
        decision = strategy.finish_step(perceiver, raw)
        assert (raw.angle_index, raw.position_index) == (0, 5)
        assert (decision.angle_index, decision.position_index) == ((4 + step) % model.n_angles, 2)
        assert decision.taps == raw.taps and decision.crossed == raw.crossed


def test_weighted_posterior_prediction_stays_where_the_previous_step_decided(setup) -> None:  # type: ignore[no-untyped-def]
    """The documented reading: repositioning within a step does not move SMC2's prediction."""
    model = setup[0]
    perceiver = Perceiver(model)
    strategy = Strategy(model, StrategyConfig("smc2", 1.0, 1))
    strategy.start_step(perceiver)
    perceiver.update_log_likelihood(_certain(model, 4, 1))
    strategy.finish_step(perceiver, perceiver.decision(0.9))
    strategy.start_step(perceiver)
    flat = np.zeros(model.class_shape)
    perceiver.update_log_likelihood(flat)  # nothing learnt; the fingertip moves two classes toward the air
    perceiver.shift_position(2 * model.position_width_mm)
    perceiver.update_log_likelihood(flat)
    decision = strategy.finish_step(perceiver, perceiver.decision(0.9))
    assert (decision.angle_index, decision.position_index) == (5, 1)


# --- Delta by PIG and DBN -----------------------------------------------------------------------------------
def test_information_loss_is_the_divergence_of_each_shift() -> None:
    rng = np.random.default_rng(0)
    previous, current = rng.dirichlet(np.ones(5), size=2)
    losses = information_loss(previous[None], current[None], smoothing=0.1)[0]
    for d in range(5):
        predicted = 0.9 * np.roll(previous, d) + 0.1 / 5
        assert losses[d] == pytest.approx(float(np.sum(current * np.log(current / predicted))))


def _belief_at(n: int, centre: int, spread: float = 1.0) -> np.ndarray:
    distance = np.abs((np.arange(n) - centre + n // 2) % n - n // 2)
    weights = np.exp(-distance / spread)
    return weights / weights.sum()


@pytest.mark.parametrize("true_delta", [1, -2, 3, 0])
def test_pig_and_dbn_find_a_known_shift_despite_outliers(true_delta: int) -> None:
    """Beliefs that move ``true_delta`` classes per step, one in four replaced by a belief at a random class."""
    n, steps = 24, 40
    rng = np.random.default_rng(true_delta + 10)
    sums, shift_belief = np.zeros((1, n, n)), np.full((1, n), 1.0 / n)
    last_event = np.array([-1])
    centre, previous = 5, _belief_at(n, 5)
    estimates, best = [], np.array([0])
    for _ in range(steps):
        centre = (centre + true_delta) % n
        outlier = rng.random() < 0.25
        current = _belief_at(
            n, int(rng.integers(n)) if outlier else centre, spread=float(rng.uniform(0.5, 2))
        )
        event, reward = pig_event(information_loss(previous[None], current[None]))
        _, best = dbn_step(sums, shift_belief, last_event, event, reward, best)
        last_event = event
        estimates.append(int(signed_shift(best, n)[0]))
        previous = current
    assert estimates[-20:] == [true_delta] * 20
    assert shift_belief[0].argmax() == true_delta % n


def test_uninformative_perception_teaches_nothing() -> None:
    n = 12
    flat = np.full((1, n), 1.0 / n)
    event, reward = pig_event(information_loss(_belief_at(n, 3)[None], flat))
    assert reward[0] == pytest.approx(0.0, abs=1e-12)
    sums, shift_belief = np.zeros((1, n, n)), np.full((1, n), 1.0 / n)
    best = np.array([0])
    for _ in range(5):
        _, best = dbn_step(sums, shift_belief, np.array([0]), event, reward, best)
    assert best[0] == 0
    np.testing.assert_allclose(shift_belief, 1.0 / n)


# --- alpha_t follows how well the predictions match ---------------------------------------------------------
@pytest.mark.parametrize("strategy_name", ["smc1", "smc2"])
def test_adaptive_alpha_rises_with_right_predictions_and_not_with_wrong(setup, strategy_name: str) -> None:  # type: ignore[no-untyped-def]
    model = setup[0]

    def alphas(known_delta: int) -> list[float]:
        perceiver = Perceiver(model)
        strategy = Strategy(model, StrategyConfig(strategy_name, "adaptive", known_delta))  # type: ignore[arg-type]
        angle, trace = 2, []
        for _ in range(10):
            strategy.start_step(perceiver)
            perceiver.update_log_likelihood(_certain(model, angle, 2))
            strategy.finish_step(perceiver, perceiver.decision(0.9))
            trace.append(strategy.alpha)
            angle = (angle + 1) % model.n_angles
        return trace

    right, wrong = alphas(1), alphas(-1)
    assert right[0] == 0.0  # no prediction yet, so no confidence
    assert all(later >= earlier for earlier, later in itertools.pairwise(right))
    assert right[-1] > 0.99
    assert max(wrong) < 0.01


def test_adaptive_strategy_learns_delta_from_perfect_perception(setup) -> None:  # type: ignore[no-untyped-def]
    model = setup[0]
    perceiver = Perceiver(model)
    strategy = Strategy(model, StrategyConfig("smc1", "adaptive"))
    angle, deltas = 0, []
    for _ in range(8):
        strategy.start_step(perceiver)
        perceiver.update_log_likelihood(_certain(model, angle, 3))
        strategy.finish_step(perceiver, perceiver.decision(0.9))
        deltas.append(strategy.delta_classes)
        angle = (angle - 2) % model.n_angles
    assert deltas[0] == 0  # nothing observed yet: "no change"
    assert deltas[-5:] == [-2] * 5


def test_mix_of_batch_weights_equals_the_scalar_mix() -> None:
    rng = np.random.default_rng(1)
    a = bayes.normalise(np.log(rng.dirichlet(np.ones(12), size=3).reshape(3, 4, 3)).astype(bayes.DTYPE))
    b = bayes.normalise(np.log(rng.dirichlet(np.ones(12), size=3).reshape(3, 4, 3)).astype(bayes.DTYPE))
    mixed = bayes.mix_log_belief_batch(a, b, np.array([0.0, 0.3, 1.0]))
    for row, weight in enumerate((0.0, 0.3, 1.0)):
        np.testing.assert_array_equal(mixed[row], bayes.mix_log_beliefs(a[row], b[row], weight))


def _third_step(
    model: MeasurementModel, config: StrategyConfig
) -> tuple[Strategy, Perceiver, Perceiver, float]:
    """Two certain steps at angles 2 and 3 (a known Delta of 1), then a third of two weak taps around a
    move: the strategy, its perceiver, the same taps from a flat prior, and the prediction's probability of
    its own first class (4) before the third step."""
    rng = np.random.default_rng(4)
    perceiver = Perceiver(model)
    strategy = Strategy(model, config)
    for angle in (2, 3):  # two certain steps: the third starts from a weighted prior (SMC1)
        strategy.start_step(perceiver)
        perceiver.update_log_likelihood(_certain(model, angle, 2))
        strategy.finish_step(perceiver, perceiver.decision(0.9))
    assert strategy.alpha > 0.5
    prediction = strategy.prediction
    assert prediction is not None
    predicted_angle = prediction.sum(axis=1)
    assert int(predicted_angle.argmax()) == 4
    strategy.start_step(perceiver)
    evidence = Perceiver(model)
    weak = [rng.normal(0.0, 0.3, model.class_shape) for _ in range(2)]
    for both in (perceiver, evidence):
        both.update_log_likelihood(weak[0])
        both.shift_position(model.position_width_mm)
        both.update_log_likelihood(weak[1])
    strategy.finish_step(perceiver, perceiver.decision(0.9))
    return strategy, perceiver, evidence, float(predicted_angle[4])


def test_adaptive_weighted_prior_judges_the_forward_model_by_the_evidence_alone(setup) -> None:  # type: ignore[no-untyped-def]
    """SMC1's posterior contains its prediction; the assessment must come from the taps from a flat prior."""
    model = setup[0]
    strategy, perceiver, evidence, _ = _third_step(model, StrategyConfig("smc1", "adaptive", 1))
    predicted = 4
    assert strategy.last is not None and strategy.last.assessment is not None
    assert strategy.last.assessment == pytest.approx(evidence.angle_marginal[predicted], rel=1e-5)
    assert abs(perceiver.angle_marginal[predicted] - evidence.angle_marginal[predicted]) > 0.1


def test_the_rejected_readings_judge_by_the_posterior_or_by_eq_6_12_as_printed(setup) -> None:  # type: ignore[no-untyped-def]
    """``posterior``: SMC1 judged by its own prior-biased posterior; ``as-written``: eq. 6.12's (t-1)/t of
    the prediction's own probability beside 1/t of the evidence's, t counting the assessments."""
    model = setup[0]
    predicted = 4
    by_posterior, perceiver, _, _ = _third_step(
        model, StrategyConfig("smc1", "adaptive", 1, assessment="posterior")
    )
    assert by_posterior.last is not None and by_posterior.last.assessment is not None
    assert by_posterior.last.assessment == pytest.approx(perceiver.angle_marginal[predicted], rel=1e-5)
    # SMC2 perceives from a flat prior, so both readings meet the same evidence at every step.
    as_written, _, evidence, own = _third_step(
        model, StrategyConfig("smc2", "adaptive", 1, assessment="as-written")
    )
    assert as_written.last is not None and as_written.last.assessment is not None
    t = 2  # the second step was the first assessed, this one the second
    expected = (t - 1) / t * own + evidence.angle_marginal[predicted] / t
    assert as_written.last.assessment == pytest.approx(expected, rel=1e-5)
    assert abs(expected - evidence.angle_marginal[predicted]) > 0.1
