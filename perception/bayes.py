"""Sequential Bayesian perception over (angle, position) classes: thesis eqs. 3.3 and 3.6-3.10.

The belief is kept as a **normalised log posterior** of shape (n_angles, n_positions), or a batch of them
(batch, n_angles, n_positions). Working in log space means no product of small likelihoods can underflow:
after hundreds of taps every class keeps a finite log probability, however small.

The functions here are batch-first and shared by the stepwise :class:`Perceiver` (batch of one, used by the
live active-perception module) and the vectorised Monte Carlo engine, so the two make the same decisions.

Readings of the thesis where it is ambiguous:

* **Decision rule (3.10).** "If any P(w_i | z) > theta": a strict inequality on the *angle* marginal. With
  theta = 0 the first tap always decides. Edge detection (Algorithm 1) applies the same rule to the
  *position* marginal; :class:`DecisionVariable` selects which.
* **Belief shift on motion.** When the fingertip moves by d mm, the position axis of the belief is shifted by
  d / (class width) classes before the next tap (the prediction step of a Bayes filter; the thesis's
  "Loc_prior = Loc_belief" leaves it implicit). Mass pushed past either end piles up on the end class, as
  the world clamps the fingertip's offset to the dataset's range. A fractional shift splits each class's
  mass between the two nearest destinations in proportion.
* **Forward model shift (5.1).** "Shifted along the angle axis by Delta" is read as: the belief moves to
  angle index + steps (circularly), the same sense as the position shift.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from perception.model import MeasurementModel
from tactile_mw.errors import ConfigError, DataError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
DecisionVariable = Literal["angle", "position"]


# --- eq. 3.3: the prior ------------------------------------------------------------------------------------
def uniform_log_belief(n_angles: int, n_positions: int) -> FloatArray:
    """The flat prior P(c) = 1/N in log form, shape (n_angles, n_positions)."""
    return np.full((n_angles, n_positions), -np.log(n_angles * n_positions))


def log_belief_from_probabilities(prior: npt.ArrayLike, shape: tuple[int, int]) -> FloatArray:
    """Validate a prior given as probabilities (any non-negative weights) and return its normalised log."""
    weights = np.asarray(prior, dtype=np.float64)
    if weights.shape != shape:
        raise DataError(f"prior: shape must be {shape} (angles, positions), got {weights.shape}")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0.0):
        raise DataError("prior: probabilities must be finite and non-negative")
    total = weights.sum()
    if not total > 0.0:
        raise DataError("prior: probabilities must not all be zero")
    with np.errstate(divide="ignore"):
        return np.asarray(np.log(weights / total), dtype=np.float64)


# --- eqs. 3.6-3.7: the update ------------------------------------------------------------------------------
def bayes_update(log_belief: FloatArray, log_likelihood: FloatArray) -> tuple[FloatArray, FloatArray]:
    """One Bayes update of a batch: returns (normalised log posterior, posterior probabilities).

    Both inputs have shape (batch, n_angles, n_positions). The normaliser P(z_t | z_1:t-1) of eq. 3.7 is
    the log-sum-exp of the joint; the largest joint term is subtracted before exponentiating.
    """
    batch = log_belief.shape[0]
    joint = (log_belief + log_likelihood).reshape(batch, -1)
    peak = joint.max(axis=1, keepdims=True)
    weights = np.exp(joint - peak)
    total = weights.sum(axis=1, keepdims=True)
    posterior = (weights / total).reshape(log_belief.shape)
    log_posterior = (joint - (peak + np.log(total))).reshape(log_belief.shape)
    return log_posterior, posterior


def normalise(log_belief: FloatArray) -> FloatArray:
    """Renormalise a batch of log beliefs (batch, A, P) so each sums to one (after a shift or a mix)."""
    batch = log_belief.shape[0]
    flat = log_belief.reshape(batch, -1)
    peak = flat.max(axis=1, keepdims=True)
    if not np.all(np.isfinite(peak)):
        raise DataError("log belief: no class has a finite log probability")
    total = peak + np.log(np.exp(flat - peak).sum(axis=1, keepdims=True))
    return np.asarray((flat - total).reshape(log_belief.shape), dtype=np.float64)


def whole_shift(shift_classes: npt.ArrayLike) -> FloatArray:
    """Snap shifts within 1e-9 of a whole number of classes to it: moves between class centres computed
    in millimetres (9.4 - 3.4) must shift by exactly 6 classes, not 5.999999999."""
    shift = np.asarray(shift_classes, dtype=np.float64)
    nearest = np.round(shift)
    return np.asarray(np.where(np.abs(shift - nearest) < 1e-9, nearest, shift), dtype=np.float64)


# --- eqs. 3.8-3.9: the marginals ---------------------------------------------------------------------------
def marginals(posterior: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(angle marginal (batch, n_angles), position marginal (batch, n_positions)) of a batch posterior."""
    return posterior.sum(axis=2), posterior.sum(axis=1)


# --- eq. 3.10: the decision --------------------------------------------------------------------------------
def check_threshold(threshold: float) -> float:
    if isinstance(threshold, bool) or not isinstance(threshold, int | float | np.floating):
        raise ConfigError(f"threshold: must be a number in [0, 1], got {threshold!r}")
    if not 0.0 <= float(threshold) <= 1.0:
        raise ConfigError(f"threshold: must lie in [0, 1], got {threshold}")
    return float(threshold)


def decide(
    angle_marginal: FloatArray,
    position_marginal: FloatArray,
    threshold: float | FloatArray,
    on: DecisionVariable = "angle",
) -> tuple[npt.NDArray[np.bool_], IntArray, IntArray, FloatArray]:
    """Eq. 3.10 for a batch: (crossed, MAP angle index, MAP position index, belief compared).

    ``crossed`` is ``max marginal > threshold`` on the chosen variable; the MAP estimates are returned
    whether or not it crossed (the active policy needs the position MAP before a decision).
    """
    angle_index = angle_marginal.argmax(axis=1)
    position_index = position_marginal.argmax(axis=1)
    rows = np.arange(angle_marginal.shape[0])
    if on == "angle":
        confidence = angle_marginal[rows, angle_index]
    elif on == "position":
        confidence = position_marginal[rows, position_index]
    else:
        raise ConfigError(f"decide on: must be 'angle' or 'position', got {on!r}")
    return confidence > threshold, angle_index, position_index, confidence


# --- motion of the belief ----------------------------------------------------------------------------------
def _masked_logsumexp(values: FloatArray, mask: npt.NDArray[np.bool_]) -> FloatArray:
    """Log-sum-exp over the last axis of ``values`` (b, A, P) where ``mask`` (b, P) is set."""
    masked = np.where(mask[:, None, :], values, -np.inf)
    peak = masked.max(axis=2, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        return np.asarray(np.log(np.exp(masked - peak).sum(axis=2)) + peak[:, :, 0], dtype=np.float64)


def _shift_whole(log_belief: FloatArray, shift: IntArray) -> FloatArray:
    n_positions = log_belief.shape[2]
    destinations = np.arange(n_positions)
    source = destinations[None, :] - shift[:, None]
    inside = (source >= 0) & (source < n_positions)
    index = np.broadcast_to(np.clip(source, 0, n_positions - 1)[:, None, :], log_belief.shape)
    shifted = np.where(inside[:, None, :], np.take_along_axis(log_belief, index, axis=2), -np.inf)
    low = shift < 0
    if low.any():
        sources = destinations[None, :] <= -shift[low][:, None]
        shifted[low, :, 0] = _masked_logsumexp(log_belief[low], sources)
    high = shift > 0
    if high.any():
        sources = destinations[None, :] >= (n_positions - 1 - shift[high])[:, None]
        shifted[high, :, n_positions - 1] = _masked_logsumexp(log_belief[high], sources)
    return shifted


def shift_positions(log_belief: FloatArray, shift_classes: npt.ArrayLike) -> FloatArray:
    """Move a batch of log beliefs (batch, A, P) along the position axis by ``shift_classes`` each.

    Positive shifts move belief toward higher position classes (the fingertip moved toward the air). Mass
    beyond either end piles up on the end class. Whole shifts are exact; a fractional part f sends a
    fraction f of each class's mass one class further.
    """
    batch = log_belief.shape[0]
    shift = np.broadcast_to(np.asarray(shift_classes, dtype=np.float64), (batch,))
    if not np.all(np.isfinite(shift)):
        raise DataError("shift: must be finite")
    whole = np.floor(shift).astype(np.int64)
    fraction = shift - whole
    shifted = _shift_whole(log_belief, whole)
    split = fraction > 0.0
    if split.any():
        further = _shift_whole(log_belief[split], whole[split] + 1)
        keep = np.log1p(-fraction[split])[:, None, None]
        move = np.log(fraction[split])[:, None, None]
        shifted[split] = np.logaddexp(shifted[split] + keep, further + move)
    return shifted


def shift_angles(log_belief: FloatArray, steps: npt.ArrayLike) -> FloatArray:
    """Move a batch of log beliefs circularly along the angle axis: mass at angle i goes to i + steps."""
    batch, n_angles = log_belief.shape[:2]
    step = np.broadcast_to(np.asarray(steps, dtype=np.int64), (batch,))
    source = (np.arange(n_angles)[None, :] - step[:, None]) % n_angles
    return np.take_along_axis(log_belief, source[:, :, None], axis=1)


def mix_log_beliefs(log_a: FloatArray, log_b: FloatArray, weight_a: float) -> FloatArray:
    """log(w * P_a + (1 - w) * P_b): the weighted prior (SMC1, eq. 5.2) and posterior (SMC2, eq. 5.4)."""
    if not 0.0 <= weight_a <= 1.0:
        raise ConfigError(f"weight: must lie in [0, 1], got {weight_a}")
    with np.errstate(divide="ignore"):
        return np.asarray(
            np.logaddexp(np.log(weight_a) + log_a, np.log1p(-weight_a) + log_b), dtype=np.float64
        )


# --- the stepwise perceiver --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Decision:
    """The outcome of eq. 3.10 after the latest tap."""

    crossed: bool
    """Whether the chosen marginal's maximum exceeds the threshold."""
    angle_index: int
    position_index: int
    angle_deg: float
    """MAP angle class, degrees."""
    position_mm: float
    """MAP position class (its centre offset), mm."""
    belief: float
    """The maximum of the marginal that was compared with the threshold."""
    taps: int
    """Taps accumulated since the last reset: the reaction time if ``crossed``."""


class Perceiver:
    """Accumulates evidence tap by tap for one fingertip (thesis Fig. 3.11 and 3.13, perception layer).

    This is the object the live active-perception module holds. Typical loop::

        perceiver.reset()
        while True:
            perceiver.update(tap)
            decision = perceiver.decision(threshold)
            if decision.crossed or perceiver.taps >= max_taps:
                break
            move = active_move(decision.position_mm, target_mm)
            ...execute the move...
            perceiver.shift_position(move)
    """

    def __init__(self, model: MeasurementModel, *, decide_on: DecisionVariable = "angle") -> None:
        if decide_on not in ("angle", "position"):
            raise ConfigError(f"decide_on: must be 'angle' or 'position', got {decide_on!r}")
        self.model = model
        self.decide_on: DecisionVariable = decide_on
        self.reset()

    def reset(self, prior: npt.ArrayLike | None = None) -> None:
        """Start a new perception: the flat prior (eq. 3.3), or ``prior`` (probabilities over the classes)."""
        shape = self.model.class_shape
        if prior is None:
            log_prior = uniform_log_belief(*shape)
        else:
            log_prior = log_belief_from_probabilities(prior, shape)
        self.set_log_belief(log_prior)
        self.taps = 0

    def set_log_belief(self, log_belief: FloatArray) -> None:
        """Replace the belief with a normalised log belief (used by strategies that mix beliefs)."""
        log_belief = np.asarray(log_belief, dtype=np.float64)
        if log_belief.shape != self.model.class_shape:
            raise DataError(f"log belief: shape must be {self.model.class_shape}, got {log_belief.shape}")
        self._log_belief = normalise(log_belief[None])
        self._posterior = np.exp(self._log_belief)

    def update(self, tap: npt.ArrayLike) -> None:
        """Accumulate one tap (uint8, n_taxels x n_samples): eqs. 3.5-3.7."""
        self.update_log_likelihood(self.model.log_likelihood(tap))

    def update_log_likelihood(self, log_likelihood: FloatArray) -> None:
        """Accumulate a tap given by its log likelihood over the classes (n_angles, n_positions)."""
        log_likelihood = np.asarray(log_likelihood, dtype=np.float64)
        if log_likelihood.shape != self.model.class_shape:
            raise DataError(
                f"log likelihood: shape must be {self.model.class_shape}, got {log_likelihood.shape}"
            )
        self._log_belief, self._posterior = bayes_update(self._log_belief, log_likelihood[None])
        self.taps += 1

    def shift_position(self, displacement_mm: float) -> None:
        """The fingertip moved ``displacement_mm`` toward the air (negative: toward the flat)."""
        width = self.model.position_width_mm
        if width <= 0.0 or displacement_mm == 0.0:
            return
        shift = whole_shift(displacement_mm / width)
        self.set_log_belief(shift_positions(self._log_belief, shift[None])[0])

    def shift_angle(self, steps: int) -> None:
        """Move the belief ``steps`` angle classes around the circle (a forward model's prediction)."""
        self.set_log_belief(shift_angles(self._log_belief, steps)[0])

    @property
    def log_posterior(self) -> FloatArray:
        return np.asarray(self._log_belief[0].copy(), dtype=np.float64)

    @property
    def posterior(self) -> FloatArray:
        return np.asarray(self._posterior[0].copy(), dtype=np.float64)

    @property
    def angle_marginal(self) -> FloatArray:
        """P(w_i | z_1:t), eq. 3.9."""
        return np.asarray(self._posterior[0].sum(axis=1), dtype=np.float64)

    @property
    def position_marginal(self) -> FloatArray:
        """P(x_l | z_1:t), eq. 3.8."""
        return np.asarray(self._posterior[0].sum(axis=0), dtype=np.float64)

    def decision(self, threshold: float) -> Decision:
        """Eq. 3.10 with the current belief."""
        threshold = check_threshold(threshold)
        angle, position = marginals(self._posterior)
        crossed, angle_index, position_index, belief = decide(angle, position, threshold, self.decide_on)
        a, p = int(angle_index[0]), int(position_index[0])
        return Decision(
            crossed=bool(crossed[0]),
            angle_index=a,
            position_index=p,
            angle_deg=float(self.model.angles_deg[a]),
            position_mm=float(self.model.position_centres_mm[p]),
            belief=float(belief[0]),
            taps=self.taps,
        )
