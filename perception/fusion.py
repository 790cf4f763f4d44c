"""Several fingertips, one percept: fusing the likelihoods of N fingertips with known relative poses.

The thesis's future work (chapter 7): "extend the proposed perception method to process the tactile
measurements from multiple fingertip sensors, for instance, two fingers for a gripper and five fingers for
a robotic hand". Here the fingertips sit on one rigid assembly (a gripper, a hand held still) and tap
together. The percept they share is the reference fingertip's (edge angle, position class); fingertip i
sits at a known offset from the reference, so on an edge of angle ``a`` its own offset is the reference's
plus ``shift_i(a) = r_i . n(a)``, the component of its relative position along the edge normal ``n(a)``.

The model: the taxels of different fingertips are independent given the percept, so the log likelihood of
the N taps of one simultaneous tap is the sum, over the fingertips, of each fingertip's own log likelihood
(eq. 3.5, the same measurement model for every fingertip) evaluated at the position shifted by its offset::

    log P(z_1..z_N | a, p) = sum_i log P(z_i | a, p + shift_i(a) / class width)

and the belief, the update, the marginals and the decision are those of one fingertip
(:class:`perception.bayes.Perceiver`): ``perceiver.update_log_likelihood(fusion.log_likelihood(taps))``.

Readings and choices:

* **Offsets.** A :class:`FingertipOffset` is in the assembly's frame: ``along_mm`` along its axis and
  ``across_mm`` 90 degrees counter-clockwise from it. The assembly is oriented along ``axis_deg`` (world
  frame, the direction the robot holds it in); for the hypothesis angle ``a`` the shift is
  ``along cos(a - axis) + across sin(a - axis)``. ``axis_deg=None`` means the assembly is held across the
  edge (its axis along the edge's normal, the exploration axis of eq. 3.12): every hypothesis's shift is
  then ``along_mm``.
* **Off the range.** A fingertip whose shifted position falls beyond the class range reads the end class,
  as the world clamps a fingertip to the dataset's band and a dataset tap source serves the nearest class.
* **Between classes.** A shift that is not a whole number of classes interpolates the log likelihood
  linearly between the two neighbouring position classes; a whole shift (within 1e-9 classes) reads the
  class itself, so a zero offset gives each fingertip's likelihood exactly.
* **Straight edge, or a known curvature.** By default ``shift_i`` treats the edge as straight over the
  assembly. On a curve, a fingertip displaced by ``t_i(a)`` along the edge (the component of its relative
  position along the tangent, 90 degrees counter-clockwise from the normal) sees the edge turned: with the
  edge's curvature ``kappa`` (``curvature_per_mm``, 1/R for a convex circle of radius R, negative for a
  concave edge) its own angle is ``a + kappa t_i(a)`` radians. It also sits ``kappa t_i^2 / 2`` further
  out. Both enter its likelihood: the angle shift interpolates linearly between the two neighbouring angle
  classes (circularly), the position shift as above. Offsets along the normal (the default layouts of
  :mod:`perception.multi_fingertip`) sit on one normal line of a circle and see its angle exactly, with or
  without the curvature.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from pydantic import ConfigDict

from perception.bayes import DecisionVariable, Perceiver, whole_shift
from perception.model import MeasurementModel
from tactile_mw.errors import ConfigError, DataError

FloatArray = npt.NDArray[np.floating[Any]]


@dataclass(frozen=True)
class FingertipOffset:
    """Where a fingertip sits relative to the reference fingertip, in the assembly's frame (mm)."""

    # Read from a module's config as ``{along_mm, across_mm}``: another key is refused, not ignored.
    __pydantic_config__: ClassVar[ConfigDict] = ConfigDict(extra="forbid")
    along_mm: float = 0.0
    """Along the assembly's axis (toward the air when the axis is the edge's outward normal)."""
    across_mm: float = 0.0
    """Perpendicular to the axis, 90 degrees counter-clockwise: along the edge when the axis is its normal."""

    def __post_init__(self) -> None:
        for name in ("along_mm", "across_mm"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
                raise ConfigError(f"fingertip offset {name}: must be a finite number of mm, got {value!r}")


def offsets_along(along_mm: Sequence[float]) -> tuple[FingertipOffset, ...]:
    """Fingertips on the assembly's axis at these offsets (the first is normally 0, the reference)."""
    return tuple(FingertipOffset(float(value)) for value in along_mm)


class Fusion:
    """The fused likelihood of N fingertips sharing one measurement model (module docstring)."""

    def __init__(
        self, model: MeasurementModel, offsets: Sequence[FingertipOffset], curvature_per_mm: float = 0.0
    ) -> None:
        if not offsets:
            raise ConfigError("fingertips: need at least one fingertip offset")
        if not all(isinstance(offset, FingertipOffset) for offset in offsets):
            raise ConfigError("fingertips: each offset must be a FingertipOffset")
        if isinstance(curvature_per_mm, bool) or not np.isfinite(curvature_per_mm):
            raise ConfigError(f"curvature_per_mm: must be a finite number (1/R), got {curvature_per_mm!r}")
        self.model = model
        self.offsets = tuple(offsets)
        self.curvature_per_mm = float(curvature_per_mm)
        self._along = np.array([offset.along_mm for offset in self.offsets], dtype=np.float64)
        self._across = np.array([offset.across_mm for offset in self.offsets], dtype=np.float64)
        self._angle_step_rad = 0.0
        if self.curvature_per_mm != 0.0:
            angles = np.asarray(model.angles_deg, dtype=np.float64)
            step = 360.0 / angles.size
            if not np.allclose(np.diff(angles), step):
                raise ConfigError(
                    "curvature_per_mm: the model's angle classes must cover the circle in equal steps "
                    f"(360 / {angles.size} degrees) for a fingertip's turned angle to be read between them"
                )
            self._angle_step_rad = float(np.deg2rad(step))
        self._held_across = self._gather(self.shifts_mm(None)[None])
        self._held_across_turn = self._turn(None)

    @property
    def n_fingertips(self) -> int:
        return len(self.offsets)

    def shifts_mm(self, axis_deg: npt.ArrayLike | None) -> FloatArray:
        """Each fingertip's offset along the edge normal for every angle class: (N, A) for one axis (or
        None), (batch, N, A) for an array of axes."""
        return self._shifts(self._relative(axis_deg))

    def _relative(self, axis_deg: npt.ArrayLike | None) -> FloatArray | None:
        """Every angle class relative to the assembly's axis (radians, (..., 1, A)); None: held across."""
        if axis_deg is None:
            return None
        axes = np.asarray(axis_deg, dtype=np.float64)
        if not np.all(np.isfinite(axes)):
            raise ConfigError("axis_deg: must be a finite angle in degrees")
        return np.asarray(np.deg2rad(self.model.angles_deg) - np.deg2rad(axes)[..., None, None])

    def _shifts(self, relative: FloatArray | None) -> FloatArray:
        if relative is None:
            normal = np.repeat(self._along[:, None], self.model.n_angles, axis=1)
        else:
            normal = self._along[:, None] * np.cos(relative) + self._across[:, None] * np.sin(relative)
        if self.curvature_per_mm != 0.0:
            normal = normal + 0.5 * self.curvature_per_mm * self._tangent(relative) ** 2
        return np.asarray(normal, dtype=np.float64)

    def _tangent(self, relative: FloatArray | None) -> FloatArray:
        """Each fingertip's displacement along the edge (mm), for hypothesis angles ``relative`` to the
        axis (radians; None: the assembly held across the edge)."""
        if relative is None:
            return np.repeat(self._across[:, None], self.model.n_angles, axis=1)
        return np.asarray(-self._along[:, None] * np.sin(relative) + self._across[:, None] * np.cos(relative))

    def _turn(self, relative: FloatArray | None) -> tuple[npt.NDArray[np.int64], FloatArray] | None:
        """With a curvature: for each (batch, N, A) the lower angle class each fingertip reads and the
        weight of the next one, for angles ``relative`` to the axis (:meth:`_relative`); None on a straight
        edge."""
        if self.curvature_per_mm == 0.0:
            return None
        tangent = self._tangent(relative)
        if tangent.ndim == 2:
            tangent = tangent[None]
        steps = whole_shift(self.curvature_per_mm * tangent / self._angle_step_rad)
        wanted = np.arange(self.model.n_angles, dtype=np.float64) + steps
        low = np.floor(wanted)
        return (low.astype(np.int64) % self.model.n_angles), wanted - low

    def _gather(
        self, shifts_mm: FloatArray
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], FloatArray]:
        """For shifts (batch, N, A): the lower and upper position classes each (angle, position) reads
        and the weight of the upper one, each (batch, N, A, P)."""
        n_positions = self.model.n_positions
        width = self.model.position_width_mm
        steps = whole_shift(shifts_mm / width) if width > 0.0 else np.zeros_like(shifts_mm)
        wanted = np.arange(n_positions, dtype=np.float64) + steps[..., None]
        wanted = np.clip(wanted, 0.0, n_positions - 1.0)
        low = np.floor(wanted).astype(np.int64)
        weight = wanted - low
        high = np.minimum(low + 1, n_positions - 1)
        return low, high, weight

    def fuse(self, log_likelihoods: npt.ArrayLike, axis_deg: npt.ArrayLike | None = None) -> FloatArray:
        """Sum the fingertips' shifted log likelihoods: (N, A, P) -> (A, P), or (batch, N, A, P) ->
        (batch, A, P) with ``axis_deg`` None, one axis, or one axis per batch row."""
        lls = np.asarray(log_likelihoods, dtype=np.float64)
        single = lls.ndim == 3
        if single:
            lls = lls[None]
        expected = (self.n_fingertips, *self.model.class_shape)
        if lls.ndim != 4 or lls.shape[1:] != expected:
            raise DataError(
                f"log likelihoods: shape must be {expected} (fingertips, angles, positions) or a batch of "
                f"them, got {np.shape(log_likelihoods)}"
            )
        batch = lls.shape[0]
        relative = self._relative(axis_deg)
        turn = self._held_across_turn if relative is None else self._turn(relative)
        if turn is not None:
            lls = self._turned(lls, *turn)
        if relative is None:
            low, high, weight = self._held_across
        else:
            shifts = self._shifts(relative)
            if shifts.ndim == 2:
                shifts = shifts[None]
            if shifts.shape[0] not in (1, batch):
                raise ConfigError(
                    f"axis_deg: need one axis or one per batch row ({batch}), got {shifts.shape[0]}"
                )
            low, high, weight = self._gather(shifts)
        low = np.broadcast_to(low, lls.shape)
        high = np.broadcast_to(high, lls.shape)
        weight = np.broadcast_to(weight, lls.shape)
        lower = np.take_along_axis(lls, low, axis=3)
        upper = np.take_along_axis(lls, high, axis=3)
        # A whole shift reads its class exactly (no arithmetic on it), so one fingertip at offset 0 is the
        # plain likelihood to the last bit.
        shifted = np.where(weight > 0.0, (1.0 - weight) * lower + weight * upper, lower)
        fused = shifted.sum(axis=1)
        return fused[0] if single else fused

    def _turned(
        self, lls: npt.NDArray[np.float64], low: npt.NDArray[np.int64], weight: FloatArray
    ) -> npt.NDArray[np.float64]:
        """Each fingertip's log likelihood read at its own, turned angle: (batch, N, A, P)."""
        n_angles = self.model.n_angles
        low = np.broadcast_to(low, lls.shape[:3])[..., None]
        weight = np.broadcast_to(weight, lls.shape[:3])[..., None]
        lower = np.take_along_axis(lls, np.broadcast_to(low, lls.shape), axis=2)
        upper = np.take_along_axis(lls, np.broadcast_to((low + 1) % n_angles, lls.shape), axis=2)
        return np.asarray(np.where(weight > 0.0, (1.0 - weight) * lower + weight * upper, lower), np.float64)

    def log_likelihood(self, taps: Sequence[npt.ArrayLike], axis_deg: float | None = None) -> FloatArray:
        """The fused log likelihood (A, P) of one simultaneous tap: one tap (taxels x samples) per
        fingertip, in the order of the offsets."""
        if len(taps) != self.n_fingertips:
            raise DataError(f"taps: need one tap per fingertip ({self.n_fingertips}), got {len(taps)}")
        lls = np.stack([self.model.log_likelihood(tap) for tap in taps])
        return np.asarray(self.fuse(lls, axis_deg), dtype=np.float64)


def split_fingertips(stacked: npt.ArrayLike, n_fingertips: int, n_taxels: int) -> list[npt.NDArray[Any]]:
    """The N fingertip taps of a stacked tap (N x taxels rows, samples), the reference's rows first."""
    array = np.asarray(stacked)
    if array.ndim != 2 or array.shape[0] != n_fingertips * n_taxels:
        raise DataError(
            f"tap: a stacked tap of {n_fingertips} fingertips needs {n_fingertips * n_taxels} rows "
            f"({n_taxels} taxels each), got shape {array.shape}"
        )
    return [array[i * n_taxels : (i + 1) * n_taxels] for i in range(n_fingertips)]


class FusedPerceiver(Perceiver):
    """A :class:`Perceiver` whose taps are stacked fingertip taps (N x taxels rows, the reference first):
    each update fuses them (:class:`Fusion`, the assembly held across the edge); everything else, the
    belief motion, the decision and the strategies' hooks, is the one-fingertip perceiver's."""

    def __init__(
        self,
        model: MeasurementModel,
        offsets: Sequence[FingertipOffset],
        *,
        decide_on: DecisionVariable = "angle",
        curvature_per_mm: float = 0.0,
    ) -> None:
        self.fusion = Fusion(model, offsets, curvature_per_mm)
        super().__init__(model, decide_on=decide_on)

    def set_curvature(self, curvature_per_mm: float) -> None:
        """Fuse the next taps for an edge of this curvature (an estimate that improves along the way)."""
        if curvature_per_mm != self.fusion.curvature_per_mm:
            self.fusion = Fusion(self.model, self.fusion.offsets, curvature_per_mm)

    def update(self, tap: npt.ArrayLike) -> None:
        taps = split_fingertips(tap, self.fusion.n_fingertips, self.model.n_taxels)
        self.update_log_likelihood(self.fusion.log_likelihood(taps))
