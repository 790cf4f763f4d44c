"""The curvature estimate from decided steps: exact on exact decisions, either way round, convex or
concave, and robust to a wrong decision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.curvature import CurvatureEstimator
from tactile_mw.errors import ConfigError

EDGE_MM = 3.0  # the dataset's offset of the edge under the fingertip's centre


def _steps_round_circle(
    radius_mm: float, n: int, step_mm: float = 2.0, *, clockwise: bool = False, concave: bool = False
) -> list[tuple[float, float, float, float]]:
    """Decided steps (x, y, angle, position) round a circle at the origin, each at its own offset from
    the edge. Concave: the edge of a round hole, whose outward normal (towards the air) points inwards."""
    rng = np.random.default_rng(3)
    steps = []
    for k in range(n):
        phi = (-1 if clockwise else 1) * k * step_mm / radius_mm
        normal = phi + math.pi if concave else phi
        beyond = float(rng.uniform(-1.5, 1.5))  # the pose's distance past the edge, along the normal
        edge = radius_mm * np.array([math.cos(phi), math.sin(phi)])
        pose = edge + beyond * np.array([math.cos(normal), math.sin(normal)])
        steps.append((float(pose[0]), float(pose[1]), math.degrees(normal), EDGE_MM + beyond))
    return steps


@pytest.mark.parametrize("clockwise", [False, True])
def test_exact_decisions_give_one_over_the_radius_either_way_round(clockwise: bool) -> None:
    estimator = CurvatureEstimator(edge_offset_mm=EDGE_MM)
    estimates = [estimator.add(*step) for step in _steps_round_circle(22.9, 12, clockwise=clockwise)]
    assert estimates[:3] == [0.0, 0.0, 0.0]  # straight until four steps are in
    assert estimates[-1] == pytest.approx(1 / 22.9, rel=1e-3)


def test_a_concave_edge_has_a_negative_curvature() -> None:
    estimator = CurvatureEstimator(edge_offset_mm=EDGE_MM)
    for step in _steps_round_circle(15.0, 10, concave=True):
        estimator.add(*step)
    assert estimator.curvature_per_mm == pytest.approx(-1 / 15.0, rel=1e-3)


def test_a_straight_edge_gives_zero_and_a_wrong_decision_moves_the_median_little() -> None:
    estimator = CurvatureEstimator(edge_offset_mm=EDGE_MM)
    for k in range(8):
        estimator.add(2.0 * k, 0.0, 90.0, EDGE_MM)
    assert estimator.curvature_per_mm == pytest.approx(0.0, abs=1e-12)
    steps = _steps_round_circle(20.0, 12)
    wrong = 6
    x, y, angle, position = steps[wrong]
    steps[wrong] = (x, y, angle + 25.0, position)  # one step's angle badly wrong
    estimator.reset()
    for step in steps:
        estimator.add(*step)
    assert estimator.curvature_per_mm == pytest.approx(1 / 20.0, rel=0.05)


def test_steps_that_do_not_move_along_the_edge_give_no_slope() -> None:
    estimator = CurvatureEstimator(edge_offset_mm=EDGE_MM)
    for angle in (0.0, 5.0, 10.0, 15.0, 20.0):
        estimator.add(10.0, 0.0, angle, EDGE_MM)  # turning on the spot: no arc to measure a slope over
    assert estimator.steps == 5 and estimator.curvature_per_mm == 0.0


def test_decisions_in_whole_classes_average_out_over_the_window() -> None:
    """Angles rounded to 5-degree classes while each 2 mm step turns by 5.0 degrees on the 22.9 mm
    circle: step by step the turn reads 0, 5 or 10 degrees, the slope over the window the truth."""
    estimator = CurvatureEstimator(edge_offset_mm=EDGE_MM)
    estimates = []
    for x, y, angle, position in _steps_round_circle(22.9, 40):
        estimates.append(estimator.add(x, y, 5.0 * round(angle / 5.0), position))
    assert np.mean(estimates[10:]) == pytest.approx(1 / 22.9, rel=0.1)
    assert max(abs(e - 1 / 22.9) for e in estimates[10:]) < 0.3 / 22.9


def test_bad_settings_fail_naming_what_to_change() -> None:
    with pytest.raises(ConfigError, match="min_steps <= window"):
        CurvatureEstimator(edge_offset_mm=0.0, window=3, min_steps=4)
    with pytest.raises(ConfigError, match="positive"):
        CurvatureEstimator(edge_offset_mm=0.0, min_arc_mm=0.0)
