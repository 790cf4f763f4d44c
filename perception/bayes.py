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
* **Motion slip.** A shift alone is a certain motion model: classes whose sources left the range get
  probability zero for ever. When a move does not go as planned (in a geometric world the fingertip moves
  along the *perceived* edge normal; a wrong angle or the world's limits change the true displacement) the
  belief could never recover. So after a move, a fraction :data:`MOTION_SLIP` (1e-3) of each angle's mass is
  spread evenly over its positions: the angle marginal is unchanged, the position marginal barely, and
  every class stays within a few taps of evidence of being believed again.
* **Precision.** Beliefs are float32 log probabilities (:data:`DTYPE`): log space cannot underflow, float32
  halves the memory traffic of the Monte Carlo engine, and decisions need nowhere near 7 digits. The
  exponential of a log belief (the probability view used for marginals) floors exponents at
  :data:`EXP_FLOOR` = -80 nats below the best class, so a class e^-1000 times less likely than the best shows
  as e^-80 (2e-35): the marginals cannot tell, and the arithmetic stays out of subnormal numbers, which x86
  processors handle a hundred times slower.
* **Forward model shift (5.1).** "Shifted along the angle axis by Delta" is read as: the belief moves to
  angle index + steps (circularly), the same sense as the position shift.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from perception.model import MeasurementModel
from tactile_mw.errors import ConfigError, DataError

FloatArray = npt.NDArray[np.floating[Any]]
IntArray = npt.NDArray[np.int64]
DecisionVariable = Literal["angle", "position"]
#: The floating-point type of beliefs and likelihood tables.
DTYPE = np.float32
#: Exponents below this (relative to the best class) are raised to it before exponentiating.
EXP_FLOOR = -80.0
#: Fraction of belief a move spreads over the positions of each angle (the motion model's uncertainty).
MOTION_SLIP = 1e-3


def log_add(a: FloatArray, b: FloatArray) -> FloatArray:
    """``log(exp(a) + exp(b))`` elementwise, like ``np.logaddexp`` but as ``max + log1p(exp(min - max))``
    on numpy's vectorised exp and log1p: ten times faster on float32 (numpy's logaddexp is a scalar loop),
    and the belief motion and strategy mixes are made of it. Agrees with logaddexp to a float32 ulp."""
    high = np.maximum(a, b)
    gap = np.minimum(a, b)
    with np.errstate(invalid="ignore"):
        gap -= high  # -inf - -inf is NaN where both are -inf: fixed below
    np.exp(gap, out=gap)
    np.log1p(gap, out=gap)
    gap += high
    return np.asarray(np.where(high == -np.inf, high, gap), dtype=gap.dtype)


# --- eq. 3.3: the prior ------------------------------------------------------------------------------------
def uniform_log_belief(n_angles: int, n_positions: int) -> FloatArray:
    """The flat prior P(c) = 1/N in log form, shape (n_angles, n_positions)."""
    return np.full((n_angles, n_positions), -np.log(n_angles * n_positions), dtype=DTYPE)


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
        return np.asarray(np.log(weights / total), dtype=DTYPE)


# --- eqs. 3.6-3.7: the update ------------------------------------------------------------------------------
def update(log_belief: FloatArray, log_likelihood: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eqs. 3.6-3.7 for a batch, without the full normalisation: the working form of the update.

    Both inputs have shape (batch, n_angles, n_positions). Returns the log posterior *relative to its most
    probable class* (its maximum is 0), its exponential ``weights`` and their sums ``total`` (batch,): the
    posterior is ``weights / total`` and the log posterior ``relative - log(total)``. Only the marginals need
    the normaliser P(z_t | z_1:t-1), so dividing the small marginals instead of the whole posterior saves two
    passes over it per tap; any constant offset of a log belief is harmless to the next update.
    """
    batch = log_belief.shape[0]
    joint = log_belief + log_likelihood
    flat = joint.reshape(batch, -1)
    flat -= flat.max(axis=1, keepdims=True)
    weights = np.maximum(flat, EXP_FLOOR)
    np.exp(weights, out=weights)
    return joint, weights.reshape(log_belief.shape), weights.sum(axis=1)


def bayes_update(log_belief: FloatArray, log_likelihood: FloatArray) -> tuple[FloatArray, FloatArray]:
    """One Bayes update of a batch: returns (normalised log posterior, posterior probabilities)."""
    relative, weights, total = update(log_belief, log_likelihood)
    scale = total[:, None, None]
    return relative - np.log(scale), weights / scale


def normalise(log_belief: FloatArray) -> FloatArray:
    """Renormalise a batch of log beliefs (batch, A, P) so each sums to one (after a shift or a mix)."""
    batch = log_belief.shape[0]
    flat = log_belief.reshape(batch, -1)
    peak = flat.max(axis=1, keepdims=True)
    if not np.all(np.isfinite(peak)):
        raise DataError("log belief: no class has a finite log probability")
    weights = np.exp(np.maximum(flat - peak, EXP_FLOOR))
    total = peak + np.log(weights.sum(axis=1, keepdims=True))
    return np.asarray((flat - total).reshape(log_belief.shape), dtype=DTYPE)


def probabilities(log_belief: FloatArray) -> FloatArray:
    """The probability view of normalised log beliefs (exponents floored at :data:`EXP_FLOOR`)."""
    return np.asarray(np.exp(np.maximum(log_belief, EXP_FLOOR)), dtype=DTYPE)


def whole_shift(shift_classes: npt.ArrayLike) -> FloatArray:
    """Snap shifts within 1e-9 of a whole number of classes to it: moves between class centres computed
    in millimetres (9.4 - 3.4) must shift by exactly 6 classes, not 5.999999999."""
    shift = np.asarray(shift_classes, dtype=np.float64)
    nearest = np.round(shift)
    return np.asarray(np.where(np.abs(shift - nearest) < 1e-9, nearest, shift), dtype=np.float64)


# --- eqs. 3.8-3.9: the marginals ---------------------------------------------------------------------------
def marginals(posterior: FloatArray, total: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """(angle marginal (batch, n_angles), position marginal (batch, n_positions)) of a batch posterior,
    or of unnormalised ``weights`` with their sums ``total`` (as :func:`update` returns them)."""
    angle, position = np.einsum("bap->ba", posterior), np.einsum("bap->bp", posterior)
    if total is not None:
        angle /= total[:, None]
        position /= total[:, None]
    return angle, position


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
def _groups(values: IntArray) -> list[tuple[int, IntArray | slice]]:
    """The distinct values of a batch's shifts and the rows holding each (a slice when all rows do): a
    move shifts whole slabs, and a batch holds few distinct moves, so slab copies beat a gather."""
    distinct = np.unique(values)
    if distinct.size == 1:
        return [(int(distinct[0]), slice(None))]
    return [(int(value), np.flatnonzero(values == value)) for value in distinct]


def _shift_whole(log_belief: FloatArray, shift: IntArray, posterior: FloatArray) -> FloatArray:
    n_positions = log_belief.shape[2]
    destinations = np.arange(n_positions)
    shifted = np.full(log_belief.shape, -np.inf, dtype=log_belief.dtype)
    for value, rows in _groups(shift):
        if value >= n_positions or value <= -n_positions:
            continue  # every source leaves the range: all of it piles on the end class, below
        if value >= 0:
            shifted[rows, :, value:] = log_belief[rows, :, : n_positions - value]
        else:
            shifted[rows, :, : n_positions + value] = log_belief[rows, :, -value:]
    # The end classes collect every source pushed past them; their mass is summed in probability space
    # (a masked sum: a cumulative sum along the short position axis is ten times slower).
    with np.errstate(divide="ignore"):
        low = np.flatnonzero(shift < 0)
        if low.size:
            piled = (destinations[None, :] <= -shift[low, None]).astype(posterior.dtype)
            shifted[low, :, 0] = np.log(np.einsum("bap,bp->ba", posterior[low], piled))
        high = np.flatnonzero(shift > 0)
        if high.size:
            piled = (destinations[None, :] >= n_positions - 1 - shift[high, None]).astype(posterior.dtype)
            shifted[high, :, n_positions - 1] = np.log(np.einsum("bap,bp->ba", posterior[high], piled))
    return shifted


def shift_positions(
    log_belief: FloatArray, shift_classes: npt.ArrayLike, posterior: FloatArray | None = None
) -> FloatArray:
    """Move a batch of log beliefs (batch, A, P) along the position axis by ``shift_classes`` each.

    Positive shifts move belief toward higher position classes (the fingertip moved toward the air). Mass
    beyond either end piles up on the end class. Whole shifts move log probabilities exactly; the piles are
    summed from ``posterior``, which must be ``exp(log_belief)`` floored as :func:`probabilities` does (on
    whatever scale ``log_belief`` has), computed if not given. A fractional part f sends a fraction f of
    each class's mass one class further. Total mass is kept, up to rounding.
    """
    batch = log_belief.shape[0]
    shift = np.broadcast_to(np.asarray(shift_classes, dtype=np.float64), (batch,))
    if not np.all(np.isfinite(shift)):
        raise DataError("shift: must be finite")
    if posterior is None:
        posterior = probabilities(log_belief)
    whole = np.floor(shift).astype(np.int64)
    fraction = shift - whole
    shifted = _shift_whole(log_belief, whole, posterior)
    split = fraction > 0.0
    if split.any():
        further = _shift_whole(log_belief[split], whole[split] + 1, posterior[split])
        keep = np.log1p(-fraction[split]).astype(DTYPE)[:, None, None]
        move = np.log(fraction[split]).astype(DTYPE)[:, None, None]
        shifted[split] = log_add(shifted[split] + keep, further + move)
    return shifted


def move_belief(
    log_belief: FloatArray, shift_classes: npt.ArrayLike, weights: FloatArray, slip: float = MOTION_SLIP
) -> FloatArray:
    """The prediction step after the fingertip moved: :func:`shift_positions`, then the motion slip.

    ``weights`` is ``exp(log_belief)`` (floored) on the belief's own scale, as :func:`update` returns it.
    The result is on the same scale: (1 - slip) * shifted + slip * (the angle's mass / n_positions).
    """
    shifted = shift_positions(log_belief, shift_classes, weights)
    if slip <= 0.0:
        return shifted
    n_positions = log_belief.shape[2]
    angle_mass = np.einsum("bap->ba", weights)  # shifting keeps each angle's mass
    with np.errstate(divide="ignore"):
        spread = np.log(angle_mass * (slip / n_positions)).astype(log_belief.dtype)[:, :, None]
    return np.asarray(log_add(shifted + float(np.log1p(-slip)), spread), dtype=log_belief.dtype)


def shift_angles(log_belief: FloatArray, steps: npt.ArrayLike) -> FloatArray:
    """Move a batch of log beliefs circularly along the angle axis: mass at angle i goes to i + steps."""
    batch, n_angles = log_belief.shape[:2]
    step = np.broadcast_to(np.asarray(steps, dtype=np.int64), (batch,)) % n_angles
    shifted = np.empty_like(log_belief)
    for value, rows in _groups(step):
        shifted[rows] = np.roll(log_belief[rows], value, axis=1)
    return shifted


def mix_log_beliefs(log_a: FloatArray, log_b: FloatArray, weight_a: float) -> FloatArray:
    """log(w * P_a + (1 - w) * P_b): the weighted prior (SMC1, eq. 5.2) and posterior (SMC2, eq. 5.4)."""
    if not 0.0 <= weight_a <= 1.0:
        raise ConfigError(f"weight: must lie in [0, 1], got {weight_a}")
    with np.errstate(divide="ignore"):
        keep_a, keep_b = float(np.log(weight_a)), float(np.log1p(-weight_a))
        return np.asarray(log_add(keep_a + log_a, keep_b + log_b), dtype=DTYPE)


def mix_log_belief_batch(log_a: FloatArray, log_b: FloatArray, weights_a: npt.ArrayLike) -> FloatArray:
    """:func:`mix_log_beliefs` for a batch (batch, A, P) with one weight per belief, in :data:`DTYPE`
    throughout (the strategies' stepwise and batch paths both call this, so they agree to the bit)."""
    weights = np.asarray(weights_a, dtype=np.float64)
    if weights.shape != (log_a.shape[0],) or np.any(~((weights >= 0.0) & (weights <= 1.0))):
        raise ConfigError(f"weight: need one weight in [0, 1] per belief, got {weights!r}")
    with np.errstate(divide="ignore"):
        keep_a = np.log(weights).astype(DTYPE)[:, None, None]
        keep_b = np.log1p(-weights).astype(DTYPE)[:, None, None]
    return np.asarray(log_add(keep_a + log_a, keep_b + log_b), dtype=DTYPE)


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

    def reset(self, prior: npt.ArrayLike | None = None, *, log_prior: npt.ArrayLike | None = None) -> None:
        """Start a new perception: the flat prior (eq. 3.3), or ``prior`` (probabilities over the classes),
        or ``log_prior`` (log probabilities up to a constant, e.g. SMC1's weighted prior)."""
        shape = self.model.class_shape
        if prior is not None and log_prior is not None:
            raise ConfigError("prior: give prior or log_prior, not both")
        if log_prior is not None:
            start = np.asarray(log_prior, dtype=DTYPE)
        elif prior is None:
            start = uniform_log_belief(*shape)
        else:
            start = log_belief_from_probabilities(prior, shape)
        self.set_log_belief(start)
        self.taps = 0
        # What happened since the reset, in order: each tap's log likelihood (a float32 array) and each
        # position shift (a float, in classes). Adaptive SMC1 replays it to recover the step's evidence
        # without its prior (perception.strategies).
        self.history: list[FloatArray | float] = []

    def set_log_belief(self, log_belief: npt.ArrayLike) -> None:
        """Replace the belief with a normalised log belief (used by strategies that mix beliefs)."""
        log_belief = np.asarray(log_belief, dtype=DTYPE)
        if log_belief.shape != self.model.class_shape:
            raise DataError(f"log belief: shape must be {self.model.class_shape}, got {log_belief.shape}")
        self._log_belief = normalise(log_belief[None])
        self._weights = probabilities(self._log_belief)
        self._total = self._weights.sum(axis=(1, 2))

    def update(self, tap: npt.ArrayLike) -> None:
        """Accumulate one tap (uint8, n_taxels x n_samples): eqs. 3.5-3.7."""
        self.update_log_likelihood(self.model.log_likelihood(tap))

    def update_log_likelihood(self, log_likelihood: npt.ArrayLike) -> None:
        """Accumulate a tap given by its log likelihood over the classes (n_angles, n_positions); it is
        rounded to :data:`DTYPE` first, as the Monte Carlo engine's likelihood table is."""
        log_likelihood = np.array(log_likelihood, dtype=DTYPE)  # a copy: the history must not alias it
        if log_likelihood.shape != self.model.class_shape:
            raise DataError(
                f"log likelihood: shape must be {self.model.class_shape}, got {log_likelihood.shape}"
            )
        self._log_belief, self._weights, self._total = update(self._log_belief, log_likelihood[None])
        self.taps += 1
        self.history.append(log_likelihood)

    def shift_position(self, displacement_mm: float) -> None:
        """The fingertip moved ``displacement_mm`` toward the air (negative: toward the flat): shift the
        position axis and apply the motion slip (:func:`move_belief`)."""
        width = self.model.position_width_mm
        if width <= 0.0 or displacement_mm == 0.0:
            return
        shift = whole_shift(displacement_mm / width)
        self._log_belief = move_belief(self._log_belief, shift[None], self._weights)
        self.history.append(float(shift))
        self._weights = probabilities(self._log_belief)
        self._total = self._weights.sum(axis=(1, 2))

    def shift_angle(self, steps: int) -> None:
        """Move the belief ``steps`` angle classes around the circle (a forward model's prediction)."""
        self.set_log_belief(shift_angles(self._log_belief, steps)[0])

    @property
    def working_state(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The batch-of-one working form (log belief relative to its best class, its floored exponential,
        their sum), as :func:`update` returns it: what the strategies read, exactly as the engine does."""
        return self._log_belief, self._weights, self._total

    @property
    def log_posterior(self) -> FloatArray:
        """The normalised log posterior (n_angles, n_positions), as float64."""
        return np.asarray(self._log_belief[0] - np.log(self._total[0]), dtype=np.float64)

    @property
    def posterior(self) -> FloatArray:
        """The posterior probabilities (n_angles, n_positions), as float64."""
        return np.asarray(self._weights[0] / self._total[0], dtype=np.float64)

    @property
    def angle_marginal(self) -> FloatArray:
        """P(w_i | z_1:t), eq. 3.9."""
        return np.asarray(marginals(self._weights, self._total)[0][0], dtype=np.float64)

    @property
    def position_marginal(self) -> FloatArray:
        """P(x_l | z_1:t), eq. 3.8."""
        return np.asarray(marginals(self._weights, self._total)[1][0], dtype=np.float64)

    def decision(self, threshold: float) -> Decision:
        """Eq. 3.10 with the current belief."""
        threshold = check_threshold(threshold)
        angle, position = marginals(self._weights, self._total)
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
