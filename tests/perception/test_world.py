"""Shapes, the world's offset band and the tap sources."""

from __future__ import annotations

import numpy as np
import pytest

from perception.dataset import TactileDataset
from perception.sensor import FingertipSensor
from perception.world import (
    Circle,
    ClassContour,
    DatasetTapSource,
    Line,
    Polygon,
    SensorTapSource,
    World,
)
from tactile_mw.errors import ConfigError

from .conftest import random_dataset


def test_line_edge() -> None:
    angles, distance, nearest = Line(90.0).locate([[3.0, 2.0], [0.0, -1.5]])
    np.testing.assert_allclose(angles, [90.0, 90.0])
    np.testing.assert_allclose(distance, [2.0, -1.5], atol=1e-12)
    np.testing.assert_allclose(nearest, [[3.0, 0.0], [0.0, 0.0]], atol=1e-12)


def test_circle_edge() -> None:
    angles, distance, _ = Circle(10.0, centre=(1.0, 1.0)).locate([[13.0, 1.0], [1.0, -4.0], [1.0, 1.0]])
    np.testing.assert_allclose(angles, [0.0, 270.0, 0.0])
    np.testing.assert_allclose(distance, [2.0, -5.0, -10.0])
    with pytest.raises(ConfigError, match="radius"):
        Circle(0.0)


@pytest.mark.parametrize("order", [1, -1])
def test_polygon_edge_either_orientation(order: int) -> None:
    square = Polygon(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))[::order])
    angles, distance, _ = square.locate([[12.0, 5.0], [5.0, 9.0], [5.0, -1.0], [12.0, 12.0], [5.0, 0.0]])
    np.testing.assert_allclose(angles, [0.0, 90.0, 270.0, 45.0, 270.0])
    np.testing.assert_allclose(distance, [2.0, -1.0, 1.0, np.sqrt(8.0), 0.0])
    with pytest.raises(ConfigError, match="vertices"):
        Polygon(((0.0, 0.0), (1.0, 1.0)))


def test_world_offsets_band_and_moves(small_dataset: TactileDataset) -> None:
    world = World(Circle(20.0), edge_offset_mm=1.25, offset_limits_mm=(0.0, 2.5))
    assert world.true_edge([21.0, 0.0]) == pytest.approx((0.0, 2.25))
    # moving 5 mm outward leaves the band: the fingertip stops at its outer limit
    moved = world.move([21.0, 0.0], 5.0, 0.0)
    assert world.true_edge(moved[0])[1] == pytest.approx(2.5)
    inward = world.move([21.0, 0.0], 10.0, 180.0)
    assert world.true_edge(inward[0])[1] == pytest.approx(0.0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, offset = world.true_edge(world.start_pose(rng))
        assert 0.0 <= offset <= 2.5
    built = World.for_dataset(Line(0.0), small_dataset)
    assert built.offset_limits_mm == (0.0, 2.5)
    assert built.edge_offset_mm == small_dataset.edge_offset_mm


def test_class_built_circle_turns_by_whole_classes(small_dataset: TactileDataset) -> None:
    # small_dataset: angles 0, 90, 180, 270; offsets 0 to 2.5 mm.
    contour = ClassContour.of_dataset(small_dataset, 20.0, landing="carried")
    assert contour.true_edge([3.0, 1.0]) == pytest.approx((270.0, 1.0))
    assert contour.true_edge([5.0, 1.0]) == pytest.approx((90.0, 1.0))  # the classes go round
    # Repositioning changes the offset by the commanded move, whatever its direction; never the class.
    moved = contour.move([1.0, 1.0], -0.5, 123.0)[0]
    assert contour.true_edge(moved) == pytest.approx((90.0, 0.5))
    assert contour.true_edge(contour.move(moved, 9.0, 0.0)[0]) == pytest.approx((90.0, 2.5))  # the band
    # The exploration move turns one class; along the true tangent (90 + 90) the offset stays ...
    ahead = contour.advance([1.0, 1.0], 2.0, 180.0)[0]
    assert contour.true_edge(ahead) == pytest.approx((180.0, 1.0))
    # ... and a wrong decision (30 degrees off) moves the fingertip off the edge by step * sin(error).
    off = contour.advance([1.0, 1.0], 2.0, 150.0)[0]
    assert contour.true_edge(off) == pytest.approx((180.0, 1.0 + 2.0 * np.cos(np.deg2rad(60.0))))
    assert not contour.draws_landing and not World.for_dataset(Line(0.0), small_dataset).draws_landing


def test_class_built_circle_lands_at_random_offsets(small_dataset: TactileDataset) -> None:
    contour = ClassContour.of_dataset(small_dataset, 20.0)
    assert contour.draws_landing
    landed = contour.advance([[0.0, 1.0], [2.0, 2.0]], 2.0, 90.0, np.array([0.0, 0.5]))
    np.testing.assert_allclose(landed, [[1.0, 0.0], [3.0, 1.25]])
    with pytest.raises(ConfigError, match="landing"):
        contour.advance([0.0, 1.0], 2.0, 90.0)
    with pytest.raises(ConfigError, match="landing"):
        ClassContour.of_dataset(small_dataset, 20.0, landing="somewhere")  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    for _ in range(20):
        start = contour.start_pose(rng)
        assert start[0] in (0.0, 1.0, 2.0, 3.0) and 0.0 <= start[1] <= 2.5


def test_dataset_source_picks_the_nearest_class() -> None:
    dataset = random_dataset(n_angles=4, n_positions=3, taps_per_position=2)  # offsets 0, .5, ..., 2.5
    source = DatasetTapSource(dataset)
    angle, position = source.locate([350.0, 100.0, 44.0], [0.1, 1.4, 9.0])
    np.testing.assert_array_equal(angle, [0, 1, 0])
    np.testing.assert_array_equal(position, [0, 1, 2])
    np.testing.assert_array_equal(source.choose([0.0, 0.49, 0.5, 0.999]), [0, 0, 1, 1])
    rng = np.random.default_rng(2)
    u = np.random.default_rng(2).random()
    expected = dataset.taps[1, 2 + int(u * 2)]
    np.testing.assert_array_equal(source.tap(95.0, 1.1, rng), expected)


def test_sensor_source_taps_at_the_exact_pose() -> None:
    sensor = FingertipSensor(rng=np.random.default_rng(0))
    source = SensorTapSource(sensor)
    tap = source.tap(33.0, 9.0, np.random.default_rng(5))
    np.testing.assert_array_equal(tap, sensor.tap(33.0, 9.0, np.random.default_rng(5)))
