"""Measurement model, Bayes update, marginals, decision and belief motion against hand-computed cases and
the reference implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception import bayes
from perception.bayes import Perceiver
from perception.dataset import TactileDataset
from perception.model import MeasurementModel, bin_lookup
from perception.policies import (
    active_move,
    circular_error_deg,
    passive_move,
    reposition,
)
from tactile_mw.errors import ConfigError, DataError

from . import reference
from .conftest import random_dataset


def _hand_dataset() -> TactileDataset:
    """1 angle, 2 position classes of 1 tap, 1 taxel, 4 samples."""
    taps = np.array([[[[0, 10, 200, 255]], [[0, 0, 0, 130]]]], dtype=np.uint8)
    return TactileDataset(taps, np.array([0.0]), np.array([0.0, 1.0]), 1, 50.0)


def test_binning_is_uniform_over_the_8_bit_range() -> None:
    lookup = bin_lookup(100)
    assert lookup[0] == 0
    assert lookup[255] == 99
    assert np.all(np.diff(lookup) >= 0)
    assert set(np.bincount(lookup)) == {2, 3}  # 256 values in 100 bins of 2 or 3
    with pytest.raises(ConfigError, match="n_bins"):
        bin_lookup(0)


def test_histogram_and_likelihood_by_hand() -> None:
    # Two bins: 0..127 -> 0 and 128..255 -> 1.
    model = MeasurementModel.from_dataset(_hand_dataset(), n_bins=2, floor=0.1)
    # position 0 holds samples (0, 10, 200, 255): 2 of 4 in each bin
    # position 1 holds (0, 0, 0, 130): 3 in bin 0, 1 in bin 1; floor 0.1 over 2 bins renormalised by 1.2
    expected = np.log(np.array([[[[0.6 / 1.2, 0.6 / 1.2]], [[0.85 / 1.2, 0.35 / 1.2]]]]))
    np.testing.assert_allclose(model.log_prob, expected)
    tap = np.array([[0, 0, 0, 255]], dtype=np.uint8)  # 3 samples in bin 0, 1 in bin 1
    ll = model.log_likelihood(tap)
    assert ll[0, 0] == pytest.approx(math.log(0.5))
    assert ll[0, 1] == pytest.approx((3 * math.log(0.85 / 1.2) + math.log(0.35 / 1.2)) / 4)


def test_model_equals_reference_on_random_data() -> None:
    train = random_dataset(n_angles=3, n_positions=2, taps_per_position=2, n_taxels=3, n_samples=6, seed=1)
    test = random_dataset(n_angles=3, n_positions=2, taps_per_position=2, n_taxels=3, n_samples=6, seed=2)
    model = MeasurementModel.from_dataset(train, n_bins=10, floor=1e-3)
    prob = reference.histogram_model(train, 10, 1e-3)
    np.testing.assert_allclose(model.log_prob, np.log(prob), rtol=1e-12)
    table = model.log_likelihood_table(test)
    for a in range(test.n_angles):
        for t in range(test.n_taps):
            tap = test.taps[a, t]
            np.testing.assert_allclose(
                model.log_likelihood(tap),
                reference.log_likelihood(prob, tap),
                rtol=1e-6,  # float32 rows: see perception.model
            )
            np.testing.assert_array_equal(table[a, t], model.log_likelihood(tap).ravel().astype(np.float32))


def test_likelihood_rejects_bad_taps(small_dataset: TactileDataset) -> None:
    model = MeasurementModel.from_dataset(small_dataset)
    with pytest.raises(DataError, match=r"tap: shape must be \(3, 5\)"):
        model.log_likelihood(np.zeros((12, 100), dtype=np.uint8))
    with pytest.raises(DataError, match="uint8 counts"):
        model.log_likelihood(np.full((3, 5), 300))
    np.testing.assert_array_equal(
        model.log_likelihood(np.full((3, 5), 7, dtype=np.int64)),
        model.log_likelihood(np.full((3, 5), 7, np.uint8)),
    )
    with pytest.raises(ConfigError, match="floor"):
        MeasurementModel.from_dataset(small_dataset, floor=0.0)


def test_update_marginals_and_shift_equal_reference() -> None:
    rng = np.random.default_rng(0)
    prior = rng.random((4, 5))
    prior /= prior.sum()
    log_lik = rng.normal(-3.0, 1.0, size=(4, 5))
    log_post, post = bayes.bayes_update(np.log(prior)[None], log_lik[None])
    expected = reference.update(prior, log_lik)
    # beliefs are float32 (perception.bayes.DTYPE): agreement to float32 precision
    np.testing.assert_allclose(post[0], expected, rtol=1e-5)
    np.testing.assert_allclose(np.exp(log_post[0]), expected, rtol=1e-5)
    angle, position = bayes.marginals(post)
    ref_angle, ref_position = reference.marginals(expected)
    np.testing.assert_allclose(angle[0], ref_angle, rtol=1e-5)
    np.testing.assert_allclose(position[0], ref_position, rtol=1e-5)
    for shift in (-7, -2, -1, 0, 1, 3, 9):
        shifted = bayes.shift_positions(np.log(expected)[None], shift)
        np.testing.assert_allclose(np.exp(shifted[0]), reference.shift_positions(expected, shift), rtol=1e-5)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-50.0, 0.0), min_size=12, max_size=12),
    st.lists(st.floats(-30.0, 0.0), min_size=12, max_size=12),
)
def test_posterior_sums_to_one(prior_logs: list[float], log_lik: list[float]) -> None:
    log_prior = np.array(prior_logs).reshape(1, 3, 4)
    log_post, post = bayes.bayes_update(log_prior, np.array(log_lik).reshape(1, 3, 4))
    assert post.sum() == pytest.approx(1.0)
    assert np.exp(log_post).sum() == pytest.approx(1.0)
    angle, position = bayes.marginals(post)
    assert angle.sum() == pytest.approx(1.0)
    assert position.sum() == pytest.approx(1.0)


def test_uniform_likelihood_leaves_the_prior_unchanged() -> None:
    prior = np.random.default_rng(1).dirichlet(np.ones(20)).reshape(1, 4, 5)
    _, post = bayes.bayes_update(np.log(prior), np.full((1, 4, 5), -7.25))
    np.testing.assert_allclose(post, prior, rtol=1e-5)


def test_no_underflow_after_hundreds_of_taps() -> None:
    """Each tap favours class (1, 2) by 5 nats: after 600 taps a product of probabilities would be 0."""
    log_lik = np.full((1, 3, 4), -40.0)
    log_lik[0, 1, 2] = -35.0
    log_belief = bayes.uniform_log_belief(3, 4)[None]
    for _ in range(600):
        log_belief, post = bayes.bayes_update(log_belief, log_lik)
    assert np.all(np.isfinite(log_belief))
    assert post[0, 1, 2] == pytest.approx(1.0)
    # the losers keep finite, ordered log probabilities: about -5 nats per tap below the winner
    assert log_belief[0, 0, 0] == pytest.approx(-3000.0, rel=1e-3)


def test_decision_rule_is_strict_on_the_chosen_marginal() -> None:
    angle = np.array([[0.2, 0.5, 0.3]])
    position = np.array([[0.9, 0.1]])
    crossed, a, p, belief = bayes.decide(angle, position, 0.5, "angle")
    assert not crossed[0] and a[0] == 1 and p[0] == 0 and belief[0] == 0.5
    assert bayes.decide(angle, position, 0.49, "angle")[0][0]
    assert bayes.decide(angle, position, 0.0, "angle")[0][0]
    assert not bayes.decide(np.array([[1.0, 0.0, 0.0]]), position, 1.0, "angle")[0][0]
    assert bayes.decide(angle, position, 0.8, "position")[0][0]
    with pytest.raises(ConfigError):
        bayes.decide(angle, position, 0.5, "both")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="threshold"):
        bayes.check_threshold(1.5)


def test_fractional_shift_splits_mass_and_piles_at_the_ends() -> None:
    belief = np.zeros((1, 1, 4))
    belief[0, 0, 1] = 1.0
    shifted = np.exp(bayes.shift_positions(np.log(np.where(belief > 0, belief, 1e-300))[None, 0], 0.25))
    np.testing.assert_allclose(shifted[0, 0], [0, 0.75, 0.25, 0], atol=1e-12)
    piled = np.exp(bayes.shift_positions(np.log(np.full((1, 2, 4), 1 / 8)), 2.5))
    np.testing.assert_allclose(piled[0, 0], [0, 0, 1 / 16, 7 / 16])
    assert piled.sum() == pytest.approx(1.0)


def test_motion_keeps_the_angle_marginal_and_every_class_possible() -> None:
    belief = np.zeros((1, 3, 5), dtype=np.float32)
    belief[0, 1, 4] = 1.0
    log_belief = np.log(np.where(belief > 0, belief, 1e-30)).astype(np.float32)
    moved = bayes.move_belief(log_belief, [-4.0], bayes.probabilities(log_belief))
    probability = np.exp(moved[0].astype(np.float64))
    np.testing.assert_allclose(probability.sum(axis=1), [0, 1, 0], atol=1e-6)
    assert probability[1, 0] == pytest.approx(1 - bayes.MOTION_SLIP * 4 / 5, rel=1e-5)
    assert probability[1, 3] == pytest.approx(bayes.MOTION_SLIP / 5, rel=1e-4)  # not ruled out for ever


def test_angle_shift_is_circular_and_mixing_is_convex() -> None:
    belief = np.log(np.arange(1.0, 7.0).reshape(1, 3, 2) / 21.0)
    rolled = bayes.shift_angles(belief, 1)
    np.testing.assert_allclose(rolled[0, 1], belief[0, 0])
    np.testing.assert_allclose(rolled[0, 0], belief[0, 2])
    flat = bayes.uniform_log_belief(3, 2)
    mixed = np.exp(bayes.mix_log_beliefs(belief[0], flat, 0.25))
    np.testing.assert_allclose(mixed, 0.25 * np.exp(belief[0]) + 0.75 / 6, rtol=1e-6)
    np.testing.assert_allclose(bayes.mix_log_beliefs(belief[0], flat, 1.0), belief[0])


def test_perceiver_accumulates_shifts_and_decides(small_dataset: TactileDataset) -> None:
    model = MeasurementModel.from_dataset(small_dataset)
    perceiver = Perceiver(model)
    np.testing.assert_allclose(perceiver.posterior, 1 / 12, rtol=1e-6)
    taps = [small_dataset.taps[1, 2], small_dataset.taps[1, 3]]
    expected = np.full((4, 3), 1 / 12)
    for tap in taps:
        perceiver.update(tap)
        expected = reference.update(expected, model.log_likelihood(tap))
    np.testing.assert_allclose(perceiver.posterior, expected, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(perceiver.angle_marginal, expected.sum(axis=1), rtol=1e-5, atol=1e-9)
    decision = perceiver.decision(0.0)
    assert decision.crossed and decision.taps == 2
    assert decision.angle_deg == model.angles_deg[decision.angle_index]
    assert decision.position_mm == model.position_centres_mm[decision.position_index]
    assert not perceiver.decision(1.0).crossed
    perceiver.shift_position(model.position_width_mm)  # one class toward the air
    shifted = reference.shift_positions(expected, 1)
    slip = bayes.MOTION_SLIP
    moved = (1 - slip) * shifted + slip * shifted.sum(axis=1, keepdims=True) / shifted.shape[1]
    np.testing.assert_allclose(perceiver.posterior, moved, rtol=1e-4, atol=1e-9)
    perceiver.reset(prior=np.eye(4, 3))
    assert perceiver.taps == 0
    assert perceiver.posterior[2, 2] == pytest.approx(1 / 3)
    with pytest.raises(DataError, match="prior: shape"):
        perceiver.reset(prior=np.ones(3))
    with pytest.raises(DataError, match="all be zero"):
        perceiver.reset(prior=np.zeros((4, 3)))


def test_policies() -> None:
    assert passive_move(3.4, 9.4) == 0.0
    assert active_move(3.4, 9.4) == pytest.approx(6.0)
    assert reposition("active", 12.4, 9.4) == pytest.approx(-3.0)
    assert reposition("passive", 12.4, 9.4) == 0.0
    with pytest.raises(ConfigError, match="mode"):
        reposition("sideways", 0.0, 0.0)  # type: ignore[arg-type]
    np.testing.assert_allclose(circular_error_deg([355.0, 10.0, 90.0], [5.0, 350.0, 270.0]), [10, 20, 180])
