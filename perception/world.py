"""The simulated environment of thesis section 4.1.3: objects as geometry, and where taps come from.

An object is a 2-D shape on the table. At any fingertip position (its *pose*, the fingertip centre in mm;
the Cartesian robot never rotates the fingertip, so the fingertip frame is the world frame) the shape gives
the **true edge**: the angle of the nearest boundary's outward normal (from the object into the air) and
the signed distance of the fingertip centre from the boundary (positive over the air). In a dataset's
terms the fingertip's *offset* is ``edge_offset_mm + signed distance``.

A :class:`World` joins a shape to a dataset's offset convention and limits the fingertip's offset to the
dataset's range, as the thesis's simulation does ("the limits for repositioning ... are related to the
amount of information contained in the tactile dataset"): a move that would leave the band is stopped at
its edge, along the boundary normal.

A tap source turns a true (angle, offset) into a tap, drawing from an explicitly passed Generator:

* :class:`DatasetTapSource`: the nearest class of a recorded dataset (the thesis's "objects built from real
  tactile data"); one ``rng.random()`` per tap picks which of the class's taps.
* :class:`SensorTapSource`: the synthetic sensor at the exact pose (draws as
  :meth:`perception.sensor.FingertipSensor.tap`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt

from perception.dataset import TactileDataset
from perception.sensor import FingertipSensor, SessionCondition
from tactile_mw.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
Landing = Literal["random", "carried"]
#: Where an exploration step of a :class:`ClassContour` lands: at a random offset, or carried over.
LANDINGS: tuple[Landing, ...] = ("random", "carried")


def _points(poses: npt.ArrayLike) -> FloatArray:
    array = np.asarray(poses, dtype=np.float64)
    if array.shape == (2,):
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 2:
        raise ConfigError(f"pose: must be (x, y) mm or an (n, 2) array, got shape {array.shape}")
    return array


class Shape(Protocol):
    """A closed or infinite boundary on the table."""

    def locate(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """For (n, 2) poses: (outward normal angle, degrees in [0, 360); signed distance, mm, positive
        outside; nearest boundary point (n, 2))."""
        ...

    def boundary_point(self, u: float) -> FloatArray:
        """A point of the boundary for ``u`` in [0, 1) (where exploration may start)."""
        ...

    def outline(self, n: int = 400) -> FloatArray:
        """Points along the boundary (for plots), shape (m, 2)."""
        ...


def _normal_angles(normals: FloatArray) -> FloatArray:
    return np.asarray(np.rad2deg(np.arctan2(normals[:, 1], normals[:, 0])) % 360.0, dtype=np.float64)


@dataclass(frozen=True)
class Line:
    """A straight edge: the object lies on the side opposite its outward normal ``angle_deg``."""

    angle_deg: float
    through: tuple[float, float] = (0.0, 0.0)

    def locate(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        points = _points(poses)
        theta = np.deg2rad(self.angle_deg)
        normal = np.array([np.cos(theta), np.sin(theta)])
        relative = points - np.asarray(self.through)
        # Written out rather than as a matrix product, so batched engines reproduce it to the last bit.
        distance = relative[:, 0] * normal[0] + relative[:, 1] * normal[1]
        nearest = points - distance[:, None] * normal[None, :]
        angles = np.full(points.shape[0], self.angle_deg % 360.0)
        return angles, distance, nearest

    def boundary_point(self, u: float) -> FloatArray:
        return np.asarray(self.through, dtype=np.float64)

    def outline(self, n: int = 400, half_length_mm: float = 150.0) -> FloatArray:
        theta = np.deg2rad(self.angle_deg + 90.0)
        along = np.linspace(-half_length_mm, half_length_mm, n)[:, None]
        return np.asarray(self.through) + along * np.array([np.cos(theta), np.sin(theta)])


@dataclass(frozen=True)
class Circle:
    """A disc of ``radius_mm``; its outward normal at boundary point phi is the angle phi."""

    radius_mm: float
    centre: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.radius_mm > 0.0:
            raise ConfigError(f"circle.radius_mm: must be positive, got {self.radius_mm}")

    def locate(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        points = _points(poses)
        relative = points - np.asarray(self.centre)
        radius = np.hypot(relative[:, 0], relative[:, 1])
        # At the very centre every direction is nearest; take angle 0 rather than dividing by zero.
        safe = np.where(radius > 0.0, radius, 1.0)
        normals = np.where((radius > 0.0)[:, None], relative / safe[:, None], np.array([1.0, 0.0]))
        nearest = np.asarray(self.centre) + self.radius_mm * normals
        return _normal_angles(normals), radius - self.radius_mm, nearest

    def boundary_point(self, u: float) -> FloatArray:
        phi = 2.0 * np.pi * u
        return np.asarray(self.centre) + self.radius_mm * np.array([np.cos(phi), np.sin(phi)])

    def outline(self, n: int = 400) -> FloatArray:
        phi = np.linspace(0.0, 2.0 * np.pi, n)
        return np.asarray(self.centre) + self.radius_mm * np.stack([np.cos(phi), np.sin(phi)], axis=1)


@dataclass(frozen=True)
class Polygon:
    """Any simple closed polygon (vertices in either order; the last joins the first)."""

    vertices: tuple[tuple[float, float], ...]
    _ccw: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        points = np.asarray(self.vertices, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 3:
            raise ConfigError("polygon.vertices: needs at least 3 (x, y) vertices")
        x, y = points[:, 0], points[:, 1]
        area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if abs(area) < 1e-12:
            raise ConfigError("polygon.vertices: the polygon has no area")
        object.__setattr__(self, "_ccw", points if area > 0 else points[::-1].copy())

    def locate(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        points = _points(poses)
        start = self._ccw
        end = np.roll(start, -1, axis=0)
        edge = end - start  # (m, 2)
        length2 = (edge**2).sum(axis=1)
        relative = points[:, None, :] - start[None, :, :]  # (n, m, 2)
        t = np.clip((relative * edge[None]).sum(axis=2) / length2[None], 0.0, 1.0)
        closest = start[None] + t[:, :, None] * edge[None]
        gap = points[:, None, :] - closest
        distance2 = (gap**2).sum(axis=2)
        best = distance2.argmin(axis=1)
        rows = np.arange(points.shape[0])
        nearest = closest[rows, best]
        distance = np.sqrt(distance2[rows, best])
        inside = self._contains(points)
        sign = np.where(inside, -1.0, 1.0)
        # Outward normal: away from the nearest point when outside, toward it when inside; on the boundary
        # itself, the segment's outward normal (right of a counter-clockwise edge).
        along = edge[best] / np.sqrt(length2[best])[:, None]
        segment_normal = np.stack([along[:, 1], -along[:, 0]], axis=1)
        safe = np.where(distance > 1e-12, distance, 1.0)
        direction = np.where(
            (distance > 1e-12)[:, None], sign[:, None] * (points - nearest) / safe[:, None], segment_normal
        )
        return _normal_angles(direction), sign * distance, nearest

    def _contains(self, points: FloatArray) -> npt.NDArray[np.bool_]:
        start = self._ccw
        end = np.roll(start, -1, axis=0)
        px, py = points[:, 0:1], points[:, 1:2]
        crosses = (start[None, :, 1] > py) != (end[None, :, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = start[None, :, 0] + (py - start[None, :, 1]) * (end[None, :, 0] - start[None, :, 0]) / (
                end[None, :, 1] - start[None, :, 1]
            )
        hits = crosses & (px < x_at)
        return np.asarray(hits.sum(axis=1) % 2 == 1)

    def boundary_point(self, u: float) -> FloatArray:
        start = self._ccw
        end = np.roll(start, -1, axis=0)
        lengths = np.hypot(*(end - start).T)
        target = (u % 1.0) * lengths.sum()
        index = int(np.searchsorted(np.cumsum(lengths), target, side="right"))
        index = min(index, len(lengths) - 1)
        before = float(np.cumsum(lengths)[index] - lengths[index])
        return np.asarray(start[index] + (target - before) / lengths[index] * (end[index] - start[index]))

    def outline(self, n: int = 400) -> FloatArray:
        return np.vstack([self._ccw, self._ccw[:1]])


@dataclass(frozen=True)
class World:
    """A shape seen through a dataset's offset convention, with the fingertip kept inside its range."""

    shape: Shape
    edge_offset_mm: float
    offset_limits_mm: tuple[float, float]

    @classmethod
    def for_dataset(cls, shape: Shape, dataset: TactileDataset) -> World:
        return cls(
            shape, dataset.edge_offset_mm, (float(dataset.offsets_mm[0]), float(dataset.offsets_mm[-1]))
        )

    def true_edges(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(edge angle deg, offset mm) at (n, 2) poses."""
        angles, distance, _ = self.shape.locate(poses)
        return angles, self.edge_offset_mm + distance

    def true_edge(self, pose: npt.ArrayLike) -> tuple[float, float]:
        """(edge angle deg, offset mm) at one pose."""
        angles, offsets = self.true_edges(pose)
        return float(angles[0]), float(offsets[0])

    def clamp(self, poses: npt.ArrayLike) -> FloatArray:
        """Bring poses whose offset left the dataset's range back to its edge, along the boundary normal."""
        points = _points(poses)
        angles, distance, nearest = self.shape.locate(points)
        low, high = (limit - self.edge_offset_mm for limit in self.offset_limits_mm)
        clipped = np.clip(distance, low, high)
        theta = np.deg2rad(angles)
        normals = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        return np.where((clipped != distance)[:, None], nearest + clipped[:, None] * normals, points)

    def move(
        self, poses: npt.ArrayLike, distance_mm: npt.ArrayLike, direction_deg: npt.ArrayLike
    ) -> FloatArray:
        """Move (n, 2) poses by ``distance_mm`` toward ``direction_deg``, then keep them in range."""
        points = _points(poses)
        theta = np.deg2rad(np.asarray(direction_deg, dtype=np.float64))
        step = np.asarray(distance_mm, dtype=np.float64)
        moved = points + np.stack([step * np.cos(theta), step * np.sin(theta)], axis=-1).reshape(-1, 2)
        return self.clamp(moved)

    def start_pose(self, rng: np.random.Generator) -> FloatArray:
        """A random start: a boundary point (one ``rng.random()``), then an offset uniform over the range
        (one ``rng.uniform``)."""
        point = self.shape.boundary_point(float(rng.random()))
        offset = float(rng.uniform(*self.offset_limits_mm))
        angle, _, _ = self.shape.locate(point)
        theta = np.deg2rad(angle[0])
        return np.asarray(point + (offset - self.edge_offset_mm) * np.array([np.cos(theta), np.sin(theta)]))

    @property
    def draws_landing(self) -> bool:
        """Whether an exploration move lands at a random offset (one uniform variate per move, passed to
        :meth:`advance`); a geometric world's moves are deterministic."""
        return False

    def advance(
        self,
        poses: npt.ArrayLike,
        distance_mm: npt.ArrayLike,
        direction_deg: npt.ArrayLike,
        landing: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """The exploration move of Algorithm 2, along the perceived edge: in a geometric world, a move like
        any other (``landing`` is not used)."""
        return self.move(poses, distance_mm, direction_deg)


@dataclass(frozen=True)
class ClassContour(World):
    """The thesis's object "constructed with real tactile data" (sections 4.1.3, 5.4, 6.3): a closed
    contour made of the dataset's classes, that turns by whole angle classes.

    Exploration step t of a run that began at angle class k sits at angle class ``k + t * turn_classes``
    (mod N), whatever the steps before decided: the thesis built its circle from "the 72 angle perceptual
    classes", each "composed of 18 position classes which are the boundaries for repositioning". So:

    * a repositioning move (:meth:`move`) changes the offset by the commanded displacement and never the
      angle class, as in chapter 3's active perception (the move stays within the angle class);
    * the exploration move (:meth:`advance`) goes to the next angle class and changes the offset by the
      move's component along the true edge normal: a wrong angle decision still moves the fingertip off
      the edge (by ``step * sin(error)``), as on the geometric circle.

    A pose is ``(angle position k, offset mm)``: k counts angle classes (integer-valued), the offset is in
    the dataset's convention. ``shape`` is a circle of the same number of classes, for plots only.
    """

    angles_deg: tuple[float, ...] = ()
    turn_classes: int = 1
    landing: Landing = "random"

    @classmethod
    def of_dataset(
        cls, dataset: TactileDataset, radius_mm: float, turn_classes: int = 1, landing: Landing = "random"
    ) -> ClassContour:
        """The class-built circle of ``dataset``'s angle classes, drawn as a circle of ``radius_mm``."""
        if isinstance(turn_classes, bool) or not isinstance(turn_classes, int):
            raise ConfigError(f"turn_classes: must be an integer, got {turn_classes!r}")
        return cls(
            Circle(radius_mm),
            dataset.edge_offset_mm,
            (float(dataset.offsets_mm[0]), float(dataset.offsets_mm[-1])),
            tuple(float(a) for a in dataset.angles_deg),
            turn_classes,
            landing,
        )

    def __post_init__(self) -> None:
        if not self.angles_deg:
            raise ConfigError("angles_deg: a class-built contour needs the dataset's angle classes")
        if self.landing not in LANDINGS:
            raise ConfigError(f"landing: must be one of {', '.join(LANDINGS)}, got {self.landing!r}")

    @property
    def draws_landing(self) -> bool:
        return self.landing == "random"

    def _angle_index(self, positions: FloatArray) -> npt.NDArray[np.int64]:
        return np.asarray(np.rint(positions).astype(np.int64) % len(self.angles_deg), dtype=np.int64)

    def true_edges(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        points = _points(poses)
        angles = np.asarray(self.angles_deg, dtype=np.float64)[self._angle_index(points[:, 0])]
        return angles, points[:, 1].copy()

    def clamp(self, poses: npt.ArrayLike) -> FloatArray:
        points = _points(poses).copy()
        points[:, 1] = np.clip(points[:, 1], *self.offset_limits_mm)
        return points

    def move(
        self, poses: npt.ArrayLike, distance_mm: npt.ArrayLike, direction_deg: npt.ArrayLike
    ) -> FloatArray:
        """Repositioning: the offset changes by the commanded ``distance_mm``; the angle class stays."""
        points = _points(poses).copy()
        points[:, 1] = points[:, 1] + np.asarray(distance_mm, dtype=np.float64)
        return self.clamp(points)

    def advance(
        self,
        poses: npt.ArrayLike,
        distance_mm: npt.ArrayLike,
        direction_deg: npt.ArrayLike,
        landing: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """The exploration move: to the next angle class. With ``random`` landing the offset is drawn
        uniformly over the range from ``landing`` (uniform variates in [0, 1), one per pose); with
        ``carried`` it changes by the move's component along the true edge normal."""
        points = _points(poses).copy()
        if self.landing == "random":
            if landing is None:
                raise ConfigError("landing: a random-landing contour needs one uniform variate per move")
            low, high = self.offset_limits_mm
            points[:, 1] = low + np.asarray(landing, dtype=np.float64) * (high - low)
        else:
            true_angle, _ = self.true_edges(points)
            normal = np.cos(np.deg2rad(np.asarray(direction_deg, dtype=np.float64) - true_angle))
            points[:, 1] = points[:, 1] + np.asarray(distance_mm, dtype=np.float64) * normal
        points[:, 0] = points[:, 0] + self.turn_classes
        return self.clamp(points)

    def start_pose(self, rng: np.random.Generator) -> FloatArray:
        """A random start: an angle class (one ``rng.random()``), then an offset uniform over the range
        (one ``rng.uniform``), the draws :meth:`World.start_pose` makes."""
        position = float(np.floor(rng.random() * len(self.angles_deg)))
        offset = float(rng.uniform(*self.offset_limits_mm))
        return np.array([position, offset])


# --- tap sources -------------------------------------------------------------------------------------------
class TapSource(Protocol):
    def tap(self, angle_deg: float, offset_mm: float, rng: np.random.Generator) -> npt.NDArray[np.uint8]:
        """One tap (n_taxels, n_samples) for a true edge angle and offset."""
        ...


class DatasetTapSource:
    """Taps drawn from the dataset class nearest to the true edge (angle on the circle, offset by tap)."""

    def __init__(self, dataset: TactileDataset) -> None:
        self.dataset = dataset
        # On a regular angle grid (every dataset the library writes) the nearest class is arithmetic.
        grid = dataset.angles_deg
        step = 360.0 / grid.size
        expected = grid[0] + step * np.arange(grid.size)
        self._angle_step = step if np.allclose(grid, expected, atol=1e-9) else None

    def locate(
        self, angles_deg: npt.ArrayLike, offsets_mm: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """(angle index, position index) of the nearest class for arrays of true angles and offsets."""
        angles = np.atleast_1d(np.asarray(angles_deg, dtype=np.float64))
        offsets = np.atleast_1d(np.asarray(offsets_mm, dtype=np.float64))
        grid = self.dataset.angles_deg
        if self._angle_step is not None:
            angle_index = np.rint((angles - grid[0]) / self._angle_step).astype(np.int64) % grid.size
        else:
            distance = np.abs((grid[None, :] - angles[:, None] + 180.0) % 360.0 - 180.0)
            angle_index = distance.argmin(axis=1)
        tap_offsets = self.dataset.offsets_mm
        right = np.clip(np.searchsorted(tap_offsets, offsets), 1, tap_offsets.size - 1)
        left = right - 1
        nearer_left = np.abs(offsets - tap_offsets[left]) <= np.abs(tap_offsets[right] - offsets)
        tap_index = np.where(nearer_left, left, right) if tap_offsets.size > 1 else np.zeros_like(right)
        positions = np.asarray(tap_index // self.dataset.taps_per_position, dtype=np.int64)
        return np.asarray(angle_index, dtype=np.int64), positions

    def choose(self, uniforms: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Which tap of a class a uniform variate in [0, 1) picks."""
        tpp = self.dataset.taps_per_position
        return np.minimum((np.asarray(uniforms) * tpp).astype(np.int64), tpp - 1)

    def tap(self, angle_deg: float, offset_mm: float, rng: np.random.Generator) -> npt.NDArray[np.uint8]:
        angle_index, position_index = self.locate(angle_deg, offset_mm)
        choice = int(self.choose(rng.random()))
        row = int(position_index[0]) * self.dataset.taps_per_position + choice
        return self.dataset.taps[int(angle_index[0]), row]


class SensorTapSource:
    """Taps generated by the synthetic sensor at the exact pose, in one session's conditions."""

    def __init__(self, sensor: FingertipSensor, session: SessionCondition | None = None) -> None:
        self.sensor = sensor
        self.session = session if session is not None else SessionCondition()

    def tap(self, angle_deg: float, offset_mm: float, rng: np.random.Generator) -> npt.NDArray[np.uint8]:
        return self.sensor.tap(angle_deg, offset_mm, rng, self.session)


def line_of_dataset_angle(dataset: TactileDataset, angle_index: int) -> Line:
    """The thesis's line object: one of the dataset's angle classes kept along the whole edge."""
    return Line(float(dataset.angles_deg[angle_index]))
