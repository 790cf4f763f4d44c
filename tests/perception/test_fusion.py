"""Fusing several fingertips' likelihoods (perception.fusion) and the experiment over 1-3 fingertips."""

from __future__ import annotations

import numpy as np
import pytest

from perception.bayes import Perceiver
from perception.dataset import TactileDataset
from perception.defaults import load_default_datasets
from perception.experiments import EXPERIMENTS, Context, ExperimentOptions, prepare
from perception.fusion import FingertipOffset, FusedPerceiver, Fusion, offsets_along
from perception.model import MeasurementModel
from perception.multi_fingertip import FingertipsOptions, fingertips_experiment, layout_offsets
from tactile_mw.errors import ConfigError, DataError


def _taps(
    test: TactileDataset, angle: int, position: int, rng: np.random.Generator, n: int
) -> list[np.ndarray]:
    tpp = test.taps_per_position
    return [test.taps[angle, position * tpp + int(rng.integers(tpp))] for _ in range(n)]


def test_one_fingertip_is_todays_perceiver_exactly(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    model, test, _ = setup
    fusion = Fusion(model, [FingertipOffset()])
    rng = np.random.default_rng(5)
    plain, fused = Perceiver(model), Perceiver(model)
    for tap in _taps(test, 4, 3, rng, 6):
        plain.update(tap)
        fused.update_log_likelihood(fusion.log_likelihood([tap]))
        plain.shift_position(3.0)
        fused.shift_position(3.0)
    assert np.array_equal(plain.log_posterior, fused.log_posterior)
    assert plain.decision(0.9) == fused.decision(0.9)


def test_two_coincident_fingertips_equal_one_fingertip_tapping_twice(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    model, test, _ = setup
    fusion = Fusion(model, offsets_along([0.0, 0.0]))
    rng = np.random.default_rng(6)
    twice, fused = Perceiver(model), Perceiver(model)
    for tap in _taps(test, 7, 2, rng, 4):
        twice.update(tap)
        twice.update(tap)
        fused.update_log_likelihood(fusion.log_likelihood([tap, tap]))
    # Equal up to float32 rounding of the belief (one update of 2L against two of L).
    np.testing.assert_allclose(fused.posterior, twice.posterior, rtol=1e-4, atol=1e-7)
    for threshold in (0.3, 0.6, 0.9, 0.99):
        a, b = fused.decision(threshold), twice.decision(threshold)
        assert (a.crossed, a.angle_index, a.position_index) == (b.crossed, b.angle_index, b.position_index)


def test_an_offset_fingertip_reads_its_own_shifted_class(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    model, test, _ = setup
    width = model.position_width_mm
    tap = test.taps[2, 5]
    own = model.log_likelihood(tap)
    # One class toward the air: at reference class p the fingertip is at p + 1 (the last class clamps).
    shifted = Fusion(model, offsets_along([width])).log_likelihood([tap])
    assert np.array_equal(shifted[:, :-1], own[:, 1:])
    assert np.array_equal(shifted[:, -1], own[:, -1])
    # Half a class: halfway between the two neighbouring classes.
    half = Fusion(model, offsets_along([width / 2])).log_likelihood([tap])
    np.testing.assert_allclose(half[:, :-1], (own[:, :-1] + own[:, 1:]) / 2, rtol=1e-12)


def test_the_offset_along_the_normal_follows_the_assembly_axis(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    model, _, _ = setup
    fusion = Fusion(model, [FingertipOffset(2.0, 1.0)])
    angles = model.angles_deg
    axis = float(angles[3])
    shifts = fusion.shifts_mm(axis)[0]
    # Across the edge of the axis's own angle the whole along-offset counts; 90 degrees on, the across one.
    assert shifts[3] == pytest.approx(2.0)
    quarter = int(np.argmin(np.abs((angles - axis - 90.0) % 360.0)))
    assert shifts[quarter] == pytest.approx(1.0)
    # Held across the edge (no axis): the along-offset for every hypothesis.
    assert np.all(fusion.shifts_mm(None) == 2.0)
    batch = fusion.shifts_mm(np.array([axis, axis + 90.0]))
    assert batch.shape == (2, 1, model.n_angles)


def test_a_fingertip_along_a_curved_edge_reads_the_edge_turned(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    model, test, _ = setup
    tap = test.taps[2, 5]
    own = model.log_likelihood(tap)
    step = np.deg2rad(360.0 / model.n_angles)
    # 3 mm along the edge, on a curve that turns it by exactly two classes there: at reference angle class
    # a the fingertip is at a + 2 (circularly), and kappa t^2 / 2 further out (interpolated in position).
    along_edge = 3.0
    kappa = 2.0 * step / along_edge
    turned = Fusion(model, [FingertipOffset(across_mm=along_edge)], kappa).log_likelihood([tap])
    out_mm = 0.5 * kappa * along_edge**2
    expected = Fusion(model, offsets_along([out_mm])).fuse(np.roll(own, -2, axis=0)[None])
    np.testing.assert_allclose(turned, expected, rtol=1e-12)
    # A turn of half a class reads halfway between the two neighbouring angle classes.
    half = Fusion(model, [FingertipOffset(across_mm=along_edge)], 0.5 * step / along_edge)
    shifted = half.fuse(np.stack([np.broadcast_to(own[:, :1], own.shape)]))  # no position dependence
    np.testing.assert_allclose(shifted[:, 0], (own[:, 0] + np.roll(own[:, 0], -1)) / 2, rtol=1e-12)
    # On the normal line (no displacement along the edge) the curvature changes nothing, to the bit.
    assert np.array_equal(
        Fusion(model, offsets_along([0.0, 2.0]), kappa).log_likelihood([tap, tap]),
        Fusion(model, offsets_along([0.0, 2.0])).log_likelihood([tap, tap]),
    )
    with pytest.raises(ConfigError, match="curvature_per_mm"):
        Fusion(model, [FingertipOffset()], float("inf"))


def test_bad_inputs_fail_with_clear_errors(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    model, test, _ = setup
    with pytest.raises(ConfigError, match="at least one"):
        Fusion(model, [])
    with pytest.raises(ConfigError, match="along_mm"):
        FingertipOffset(float("nan"))
    fusion = Fusion(model, offsets_along([0.0, 3.0]))
    with pytest.raises(DataError, match="one tap per fingertip"):
        fusion.log_likelihood([test.taps[0, 0]])
    with pytest.raises(DataError, match="fingertips, angles, positions"):
        fusion.fuse(np.zeros((3, *model.class_shape)))


def test_fused_beliefs_decide_in_fewer_taps(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    """Passive perception at an edge class: two fingertips (one class apart, each tapping its own class)
    reach the threshold in fewer taps on average than one. Fixed seed; the bound leaves room for chance."""
    model, test, _ = setup
    width = model.position_width_mm
    rng = np.random.default_rng(11)
    threshold, cap, trials = 0.9, 20, 200
    counts: dict[int, list[int]] = {1: [], 2: []}
    for _ in range(trials):
        angle = int(rng.integers(model.n_angles))
        position = int(rng.integers(2, 4))  # the edge region of the small set (7 and 10 mm)
        for n_tips, offsets in ((1, [0.0]), (2, [0.0, width])):
            fusion = Fusion(model, offsets_along(offsets))
            perceiver = Perceiver(model)
            for _tap in range(cap):
                taps = [_taps(test, angle, position + k, rng, 1)[0] for k in range(n_tips)]
                perceiver.update_log_likelihood(fusion.log_likelihood(taps))
                if perceiver.decision(threshold).crossed:
                    break
            counts[n_tips].append(perceiver.taps)
    one, two = np.mean(counts[1]), np.mean(counts[2])
    assert two <= 0.8 * one, (one, two)


def test_layout_offsets_put_the_reference_first() -> None:
    assert layout_offsets(1, 2.0) == [0.0]
    assert layout_offsets(3, 2.0) == [0.0, -2.0, 2.0]
    with pytest.raises(ConfigError, match="fingertips"):
        layout_offsets(0, 2.0)


@pytest.fixture(scope="module")
def default_context() -> Context:
    train, test = load_default_datasets()
    return prepare(train, test)


def test_more_fingertips_decide_sooner_at_equal_or_better_accuracy(default_context: Context) -> None:
    assert "fingertips" in EXPERIMENTS
    result = fingertips_experiment(
        default_context, ExperimentOptions(trials=1000, seed=2), fingertips=FingertipsOptions(spacing_mm=2.0)
    )
    layouts = [result.layout(n) for n in (1, 2, 3)]
    means = [layout.mean_reaction_time_taps for layout in layouts]
    assert means[0] > means[1] > means[2], means
    for threshold in (0.5, 0.9, 0.99):
        records = [layout.at(threshold) for layout in layouts]
        taps = [record.reaction_time_taps for record in records]
        assert taps[0] > taps[1] > taps[2], (threshold, taps)
        errors = [record.angle_error_deg for record in records]
        assert errors[1] <= errors[0] and errors[2] <= errors[0], (threshold, errors)


def test_fingertips_along_a_curved_edge_are_more_accurate_with_its_curvature(
    default_context: Context,
) -> None:
    # Side by side along the 20 mm circle's edge, each neighbour sees the edge turned by about one class:
    # told the curvature, the fusion reads it there, and decides sooner and better than on a straight edge.
    options = ExperimentOptions(trials=600, seed=2)
    results = {
        curvature: fingertips_experiment(
            default_context,
            options,
            fingertips=FingertipsOptions(direction="across", curvature=curvature, counts=(2, 3)),
        )
        for curvature in ("straight", "known")
    }
    for count in (2, 3):
        for threshold in (0.5, 0.99):
            straight = results["straight"].layout(count).at(threshold)
            known = results["known"].layout(count).at(threshold)
            assert known.angle_error_deg < 0.8 * straight.angle_error_deg, (count, threshold)
            assert known.reaction_time_taps < straight.reaction_time_taps, (count, threshold)


def test_a_fused_perceiver_takes_stacked_taps(
    setup: tuple[MeasurementModel, TactileDataset, np.ndarray],
) -> None:
    model, test, _ = setup
    offsets = offsets_along([0.0, model.position_width_mm])
    fusion = Fusion(model, offsets)
    stacked, separate = FusedPerceiver(model, offsets), Perceiver(model)
    first, second = test.taps[3, 6], test.taps[3, 9]
    stacked.update(np.vstack([first, second]))
    separate.update_log_likelihood(fusion.log_likelihood([first, second]))
    assert np.array_equal(stacked.log_posterior, separate.log_posterior)
    with pytest.raises(DataError, match="24 rows"):
        stacked.update(first)
