"""Experience-combining strategies (thesis chapters 5 and 6): forward model, SMC1, SMC2, adaptation.

Each exploration step of contour following perceives the edge from scratch (chapter 4). The strategies carry
experience from one step to the next through a **forward model** (eq. 5.1): the final belief of the step
just finished, shifted ``Delta`` angle classes, predicts the next step's belief.

* **SMC1, weighted prior** (5.2-5.3): the next step starts from ``alpha * prediction + (1 - alpha) * flat``.
* **SMC2, weighted posterior** (5.4-5.8): the step perceives from a flat prior as in chapter 4 and stops
  when *its* belief crosses the threshold; the decision it acts on comes from
  ``alpha * prediction + (1 - alpha) * posterior``, and that mixed belief feeds the next prediction.
* **Known forward model** (chapter 5): ``Delta`` fixed (one angle class, 5 degrees, on the circle) and a
  fixed ``alpha``. **Adaptive** (chapter 6): ``Delta`` learned online by the Predicted Information Gain and a
  dynamic Bayesian network, and ``alpha_t`` learned from how well predictions matched perception.

``alpha = 0`` (or ``strategy = "none"``) is chapter 4 exactly: the code takes the flat-prior path and returns
the perceiver's own decision, so results are bit for bit those without a strategy (tested).

Readings of the thesis where it is loose (ours, and why)
--------------------------------------------------------
* **Which belief is predicted (5.1).** The step's *final* belief: the posterior for SMC1 (it began from the
  weighted prior), the mixed posterior for SMC2 (the thesis: "the new posterior is also used by the forward
  model"). Shifting is circular along the angle axis: mass at angle index i goes to i + Delta. The position
  axis is kept: the exploration move runs along the edge, so the offset from the edge carries over.
* **SMC2 and repositioning.** The prediction is mixed as it is, about the fingertip where the previous step
  decided, not moved with this step's repositioning. We first moved it by each commanded move (a Bayes
  filter's prediction step) and position errors grew 2 to 20 times: a repositioning move runs along the
  *perceived* edge normal, the first flat-started taps often misjudge the angle by tens of degrees, so the
  commanded displacement is a poor dead reckoning of the executed one; the perceiver's own belief recovers
  by evidence, a prediction cannot. Active repositioning brings the fingertip back to the fixation class from
  anywhere, so where the previous step decided describes where this one decides better. The threshold test
  and the reaction time stay those of the flat-started perception ("the weighted posterior ... is applied
  after the active Bayesian perception process has finished").
* **What "perception" is for learning (6.1, 6.11).** The step's *evidence*: the belief its taps give from
  a flat prior. For SMC2 that is the perceiver's own posterior; SMC1's posterior began from the weighted
  prior, which contains the prediction, so judging the forward model by it is circular. Adaptive SMC1
  therefore keeps a flat-started shadow of its perception (:meth:`StrategyBatch.update_evidence`; the
  stepwise :class:`Strategy` replays ``Perceiver.history``). With the prior-biased posterior instead (on
  the geometric circle's runs, 70 per threshold): alpha_t climbs to 0.43-0.94 at every threshold, as the
  thesis reports, but the biased perception confirms the initial "no change" forward model: Delta ends
  right in only 41/60/71/86 % of runs at thresholds 0.1/0.3/0.5/0.7 (99-100 % with the evidence), and the
  angle error is 6.0/5.0/4.1/2.4 degrees against 1.9/1.6/1.5/1.3.
* **Delta by PIG (6.1-6.3).** The "actions" a are the N candidate shifts d (N angle classes); at step t the
  previous step's final angle belief p (what the forward model was applied to) and this step's perceived
  angle belief q are compared. Eq. 6.2 is the information lost by predicting with shift d instead of what
  was perceived: ``L(d) = D_KL(q || p~_d)``, with ``p~_d`` = p shifted by d and mixed with
  :data:`PIG_SMOOTHING` of a flat belief (a confident belief would otherwise give every wrong shift an
  infinite divergence). Eq. 6.1's normaliser gamma scales the losses into [0, 1]: ``PIG(d) = L(d) / max_d
  L(d)``. Eq. 6.3: the observed event is ``a_t = argmin_d PIG(d)``. The reward the DBN needs "in [0, 1],
  varying with the accuracy of perception" is ``1 - PIG(a_t)``: near 1 when one shift explains the new
  belief far better than the worst, 0 when perception is uninformative (a flat q makes every shift equally
  good, e.g. in the air).
* **Delta by DBN (6.4-6.9).** X_t, the shift, takes N values. Eq. 6.7 is Cho et al.'s online estimate: each
  step the observed transition (X_{t-1} = a_{t-1}) -> (X_t = a_t) is rewarded with the PIG reward, all
  others with 0, in a running mean m_ij. Eqs. 6.6 and 6.8 normalise it into the transition matrix B_t; we
  read eta as the column normaliser (the only one that makes b_ij = P(X_t = i | X_{t-1} = j) a conditional
  probability). The running mean's 1/t cancels in that normalisation, so we keep the reward sums. Each
  column starts with :data:`DBN_PRIOR_REWARD` (one full reward) spread uniformly: a column never observed
  is uniform (no knowledge), and a column's first reward counts in proportion to its size rather than
  fixing the transition outright. Eq. 6.4 propagates P(X_t) = B_t P(X_{t-1}) from a uniform P(X_0), and
  6.9 takes ``Delta = argmax P(X_t)``: before any transition is seen that is shift 0, "no change"; a tie
  with the current estimate keeps it. Under a steady true shift the rewarded self-transition dominates and
  Delta locks onto it (tested on synthetic sequences, including with outliers).
* **alpha_t (6.11-6.15).** Eq. 6.14, ``alpha_t = (t-1)/t alpha_{t-1} + 1/t O_t(w_decision)``, is a running
  mean of an assessment in [0, 1]; 6.15 evaluates it at the class the forward model predicted,
  ``w_decision = argmax`` of the prediction. We take the assessment O_t as the perceived angle belief
  (eqs. 6.11-6.13 with the perception's term; O is a distribution, so eta is 1): O_t(w_decision) is the
  probability this step's evidence gives to what the forward model predicted, 1 for a certain agreement,
  0 when the evidence rules the prediction out. We leave out 6.12's (t-1)/t weight on the prediction
  itself: with it, O_t tends to the prediction as t grows and alpha_t would measure the prediction's
  *confidence*, not its accuracy (6.2's stated purpose), and rise under any forward model, right or wrong.
  alpha_0 = 0: no confidence before the first assessment, so adaptive runs start as chapter 4 and earn
  their experience. t counts assessments (steps that had a prediction). So alpha_t settles where the
  evidence a step gathers before deciding supports the prediction: higher for higher thresholds, and for
  SMC2 (which gathers chapter 4's evidence) than for SMC1 (which decides after 1-4 taps). Two rejected
  readings stay selectable, to compare (``StrategyConfig.assessment``): SMC1 judged by its own posterior,
  and 6.12 as printed.

One implementation, two drivers
-------------------------------
:class:`StrategyBatch` holds the state of many explorations at once, batch-first like
:mod:`perception.bayes`; the Monte Carlo engine (:func:`perception.montecarlo.simulate_contours`) drives it
directly. :class:`Strategy` is the stepwise wrapper (a batch of one) for :func:`perception.exploration.
perceive_in_world`, :class:`perception.exploration.ContourFollower` and the live active-perception module::

    strategy = Strategy(model, StrategyConfig("smc2", alpha=0.7))  # or alpha="adaptive"
    strategy.start_step(perceiver)            # instead of perceiver.reset()
    while True:
        perceiver.update(tap)
        decision = perceiver.decision(threshold)
        if decision.crossed or perceiver.taps >= max_taps:
            decision = strategy.finish_step(perceiver, decision)  # act on this one
            break
        move = reposition(...); ...execute...; perceiver.shift_position(move)
    strategy.start_step(perceiver)            # the next exploration step
    strategy.restart()                        # a new exploration: forget the experience

Strategies draw no random numbers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from perception import bayes
from perception.bayes import Decision, DecisionVariable, Perceiver
from perception.model import MeasurementModel
from tactile_mw.errors import ConfigError

FloatArray = npt.NDArray[np.floating[Any]]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
StrategyName = Literal["none", "smc1", "smc2"]
STRATEGY_NAMES: tuple[StrategyName, ...] = ("none", "smc1", "smc2")
#: How adaptive alpha_t judges a prediction (eqs. 6.11-6.15): ``evidence``, the probability the step's
#: flat-started evidence gives the predicted class (ours); ``posterior``, the same by SMC1's own prior-biased
#: posterior (SMC2's is its evidence already); ``as-written``, eq. 6.12 as printed, the prediction's own
#: probability weighted (t-1)/t beside the evidence's 1/t. docs/perception-library.md gives their figures.
Assessment = Literal["evidence", "posterior", "as-written"]
ASSESSMENTS: tuple[Assessment, ...] = ("evidence", "posterior", "as-written")
ADAPTIVE: Literal["adaptive"] = "adaptive"
#: Angle classes the known forward model shifts per exploration step: one (5 degrees) on the circle.
KNOWN_DELTA_CLASSES = 1
#: Flat probability mixed into the previous belief before eq. 6.2's divergence, so that classes a confident
#: belief ruled out give a large but finite loss (log(1e-3 / 72) = -11 nats at most).
PIG_SMOOTHING = 1e-3

#: Reward spread uniformly over each column of the DBN's transition estimate before any is observed: a
#: column's first reward would otherwise decide its transition whatever its size (a reward of 1e-9 from an
#: uninformative step as surely as a reward of 1).
DBN_PRIOR_REWARD = 1.0

_KIND = {"none": 0, "smc1": 1, "smc2": 2}


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)


@dataclass(frozen=True)
class StrategyConfig:
    """Which strategy, how much experience (alpha) and which forward model (Delta).

    ``alpha``: a number in [0, 1] (chapter 5) or ``"adaptive"`` (chapter 6, eqs. 6.11-6.17).
    ``delta_classes``: the forward model's shift in angle classes per exploration step, or ``"adaptive"``
    (PIG and DBN, eqs. 6.1-6.9); ``None`` means :data:`KNOWN_DELTA_CLASSES` with a numeric alpha and
    ``"adaptive"`` with an adaptive alpha. ``assessment``: how an adaptive alpha judges the predictions
    (:data:`Assessment`; the default is ours, the others the rejected readings, to compare).
    """

    strategy: StrategyName = "none"
    alpha: float | Literal["adaptive"] = 0.0
    delta_classes: int | Literal["adaptive"] | None = None
    assessment: Assessment = "evidence"

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGY_NAMES:
            raise ConfigError(f"strategy: must be one of {', '.join(STRATEGY_NAMES)}, got {self.strategy!r}")
        if isinstance(self.alpha, str):
            if self.alpha != ADAPTIVE:
                raise ConfigError(f"alpha: must be a number in [0, 1] or 'adaptive', got {self.alpha!r}")
        elif not _is_number(self.alpha) or not 0.0 <= float(self.alpha) <= 1.0:
            raise ConfigError(f"alpha: must be a number in [0, 1] or 'adaptive', got {self.alpha!r}")
        delta = self.delta_classes
        if isinstance(delta, str):
            if delta != ADAPTIVE:
                raise ConfigError(
                    f"delta: must be an integer number of angle classes or 'adaptive', got {delta!r}"
                )
        elif delta is not None and (isinstance(delta, bool) or not isinstance(delta, int | np.integer)):
            raise ConfigError(
                f"delta: must be an integer number of angle classes or 'adaptive', got {delta!r}"
            )
        if self.assessment not in ASSESSMENTS:
            raise ConfigError(f"assessment: must be one of {', '.join(ASSESSMENTS)}, got {self.assessment!r}")

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> StrategyConfig:
        """From a configuration mapping with keys ``strategy``, ``alpha``, ``delta`` and ``assessment`` (all
        optional)."""
        unknown = set(mapping) - {"strategy", "alpha", "delta", "assessment"}
        if unknown:
            raise ConfigError(f"strategy config: unknown keys {', '.join(sorted(unknown))}")
        return cls(
            strategy=mapping.get("strategy", "none"),
            alpha=mapping.get("alpha", 0.0),
            delta_classes=mapping.get("delta"),
            assessment=mapping.get("assessment", "evidence"),
        )

    @property
    def adaptive_alpha(self) -> bool:
        return self.alpha == ADAPTIVE

    @property
    def adaptive_delta(self) -> bool:
        return self.delta_classes == ADAPTIVE or (self.delta_classes is None and self.adaptive_alpha)

    @property
    def fixed_alpha(self) -> float:
        """The fixed alpha (0 when adaptive: alpha_0)."""
        return 0.0 if isinstance(self.alpha, str) else float(self.alpha)

    @property
    def known_delta_classes(self) -> int:
        """The known forward model's shift (the adaptive one's is learned)."""
        return self.delta_classes if isinstance(self.delta_classes, int) else KNOWN_DELTA_CLASSES

    def describe(self) -> str:
        if self.strategy == "none":
            return "none"
        delta = "adaptive" if self.adaptive_delta else f"{self.known_delta_classes}"
        described = f"{self.strategy}, alpha {self.alpha}, delta {delta}"
        if self.adaptive_alpha and self.assessment != "evidence":
            described += f", assessment {self.assessment}"
        return described


def circle_delta_classes(radius_mm: float, step_mm: float, n_angles: int) -> int:
    """The known forward model for contour following of a circle: the angle classes one exploration step of
    ``step_mm`` moves around it (1, 5 degrees, for the thesis's step of one class's arc), at least one."""
    if not (radius_mm > 0.0 and step_mm > 0.0 and n_angles > 0):
        raise ConfigError("radius_mm, step_mm, n_angles: must be positive")
    return max(1, round(step_mm / (2.0 * np.pi * radius_mm / n_angles)))


# --- eqs. 6.1-6.3: the Predicted Information Gain ----------------------------------------------------------
def information_loss(
    previous_angle: FloatArray, current_angle: FloatArray, smoothing: float = PIG_SMOOTHING
) -> npt.NDArray[np.float64]:
    """Eq. 6.2 for every candidate shift: ``L[b, d] = D_KL(current_b || previous_b shifted by d)``.

    Both inputs are angle beliefs (batch, N), normalised here; the previous one is mixed with ``smoothing``
    of a flat belief first. Shift d sends the mass of angle i to i + d (mod N), as the forward model does.
    """
    current = np.asarray(current_angle, dtype=np.float64)
    current = current / current.sum(axis=1, keepdims=True)
    previous = np.asarray(previous_angle, dtype=np.float64)
    previous = previous / previous.sum(axis=1, keepdims=True)
    n = previous.shape[1]
    log_previous = np.log((1.0 - smoothing) * previous + smoothing / n)
    # source[d, w] = w - d: the previous class that shift d moves onto class w.
    source = (np.arange(n)[None, :] - np.arange(n)[:, None]) % n
    cross = (current[:, None, :] * log_previous[:, source]).sum(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        self_term = np.where(current > 0.0, current * np.log(current), 0.0).sum(axis=1)
    return np.asarray(np.maximum(self_term[:, None] - cross, 0.0))


def pig_event(losses: FloatArray) -> tuple[IntArray, npt.NDArray[np.float64]]:
    """Eqs. 6.1 and 6.3: the observed shift ``argmin PIG`` and its reward ``1 - PIG`` for each row, with
    ``PIG = L / max L`` (gamma). All-zero losses (nothing to tell shifts apart) give shift 0, reward 0."""
    losses = np.asarray(losses, dtype=np.float64)
    largest = losses.max(axis=1)
    safe = np.where(largest > 0.0, largest, 1.0)
    pig = losses / safe[:, None]
    event = pig.argmin(axis=1)
    reward = np.where(largest > 0.0, 1.0 - pig[np.arange(pig.shape[0]), event], 0.0)
    return event.astype(np.int64), reward


def signed_shift(index: npt.ArrayLike, n_angles: int) -> IntArray:
    """A shift index in 0..N-1 as a signed number of classes in (-N/2, N/2]."""
    index = np.asarray(index, dtype=np.int64) % n_angles
    return np.asarray(np.where(index > n_angles // 2, index - n_angles, index), dtype=np.int64)


# --- eqs. 6.4-6.9: the dynamic Bayesian network over the shift ---------------------------------------------
def dbn_step(
    transition_sums: FloatArray,
    shift_belief: FloatArray,
    last_event: IntArray,
    event: IntArray,
    reward: FloatArray,
    current: IntArray,
) -> tuple[npt.NDArray[np.float64], IntArray]:
    """One online DBN step for a batch, in place on ``transition_sums`` (batch, N, N) [i, j: from j to i]
    and ``shift_belief`` (batch, N): reward the observed transition ``last_event -> event`` (rows with
    ``last_event < 0`` have none yet), form B_t (eqs. 6.6-6.8), propagate P(X_t) = B_t P(X_{t-1}) (6.4).
    Returns P(X_t) and the shift index of its maximum (6.9); where the ``current`` estimate ties with the
    maximum (within a relative 1e-9: rounding), it is kept, so an uninformative step changes nothing."""
    rows = np.flatnonzero(last_event >= 0)
    transition_sums[rows, event[rows], last_event[rows]] += reward[rows]
    n = shift_belief.shape[1]
    column = transition_sums.sum(axis=1) + DBN_PRIOR_REWARD  # (batch, j)
    transition = (transition_sums + DBN_PRIOR_REWARD / n) / column[:, None, :]
    belief = (transition * shift_belief[:, None, :]).sum(axis=2)
    belief /= belief.sum(axis=1, keepdims=True)
    shift_belief[...] = belief
    best = belief.argmax(axis=1)
    rows = np.arange(belief.shape[0])
    tied = belief[rows, current] >= belief[rows, best] * (1.0 - 1e-9)
    return belief, np.asarray(np.where(tied, current, best), dtype=np.int64)


# --- eq. 6.14: the confidence factor -----------------------------------------------------------------------
def running_confidence(alpha: FloatArray, count: IntArray, assessment: FloatArray) -> FloatArray:
    """Eq. 6.14 with ``count`` the new t (assessments so far, >= 1): (t-1)/t alpha + 1/t assessment."""
    t = np.asarray(count, dtype=np.float64)
    return np.asarray(alpha * ((t - 1.0) / t) + assessment / t, dtype=np.float64)


# --- per-run strategy settings for the engine --------------------------------------------------------------
@dataclass(frozen=True)
class RunStrategies:
    """One strategy per exploration run, as arrays (what :func:`simulate_contours` reads)."""

    kind: npt.NDArray[np.int8]
    """0 none, 1 SMC1, 2 SMC2."""
    alpha: npt.NDArray[np.float64]
    """Fixed alpha, or alpha_0 = 0 where adaptive."""
    adaptive_alpha: BoolArray
    delta: IntArray
    """Known shift in angle classes (ignored where adaptive)."""
    adaptive_delta: BoolArray
    assessment: npt.NDArray[np.int8]
    """Index in :data:`ASSESSMENTS`."""

    @classmethod
    def from_configs(cls, configs: Sequence[StrategyConfig]) -> RunStrategies:
        return cls(
            kind=np.array([_KIND[c.strategy] for c in configs], dtype=np.int8),
            alpha=np.array([c.fixed_alpha for c in configs], dtype=np.float64),
            adaptive_alpha=np.array([c.adaptive_alpha for c in configs], dtype=bool),
            delta=np.array([c.known_delta_classes for c in configs], dtype=np.int64),
            adaptive_delta=np.array([c.adaptive_delta for c in configs], dtype=bool),
            assessment=np.array([ASSESSMENTS.index(c.assessment) for c in configs], dtype=np.int8),
        )

    @property
    def size(self) -> int:
        return int(self.kind.size)


# --- the state of many explorations ------------------------------------------------------------------------
class StrategyBatch:
    """The strategies' state for ``size`` explorations (slots), advanced by batch operations.

    Per slot: the strategy settings, the prediction for the coming step (a normalised log belief), the
    alpha and Delta it uses, the adaptive estimators' state, and the last step's diagnostics. Slots are
    (re)assigned to runs with :meth:`assign` and compacted with :meth:`keep`.
    """

    def __init__(self, model: MeasurementModel, size: int, decide_on: DecisionVariable = "angle") -> None:
        n_angles, n_positions = model.class_shape
        self.n_angles = n_angles
        self.decide_on: DecisionVariable = decide_on
        self.flat = bayes.normalise(bayes.uniform_log_belief(n_angles, n_positions)[None])
        self.kind = np.zeros(size, dtype=np.int8)
        self.adaptive_alpha = np.zeros(size, dtype=bool)
        self.adaptive_delta = np.zeros(size, dtype=bool)
        self.alpha = np.zeros(size)
        self.delta = np.zeros(size, dtype=np.int64)
        self.has_prediction = np.zeros(size, dtype=bool)
        self.prediction = np.zeros((size, n_angles, n_positions), dtype=bayes.DTYPE)
        self.predicted_angle = np.zeros(size, dtype=np.int64)
        self.predicted_angle_belief = np.zeros((size, n_angles))
        self.assessment = np.zeros(size, dtype=np.int8)
        self.assessments = np.zeros(size, dtype=np.int64)
        self.has_previous = np.zeros(size, dtype=bool)
        self.previous_angle = np.zeros((size, n_angles))
        self.transition_sums = np.zeros((size, n_angles, n_angles))
        self.shift_belief = np.full((size, n_angles), 1.0 / n_angles)
        self.last_event = np.full(size, -1, dtype=np.int64)
        # Adaptive SMC1's flat-started shadow of the step's perception: its evidence without the prior.
        self.evidence = np.repeat(self.flat, size, axis=0)
        self.evidence_weights = bayes.probabilities(self.evidence)
        self.evidence_total = self.evidence_weights.sum(axis=(1, 2))
        # Diagnostics of each slot's last finished step.
        self.last_assessment = np.full(size, np.nan)
        self.last_reward = np.full(size, np.nan)
        # The row of the arrays above that holds each slot: dropping slots drops rows from this map only.
        self._row = np.arange(size)

    def assign(self, slots: IntArray, runs: RunStrategies, run_ids: IntArray) -> None:
        """Start fresh explorations in ``slots`` with the strategies of ``runs`` at ``run_ids``."""
        slots = self._row[slots]
        self.kind[slots] = runs.kind[run_ids]
        self.adaptive_alpha[slots] = runs.adaptive_alpha[run_ids]
        self.adaptive_delta[slots] = runs.adaptive_delta[run_ids]
        self.alpha[slots] = runs.alpha[run_ids]
        self.assessment[slots] = runs.assessment[run_ids]
        # The adaptive forward model starts at the maximum of a uniform P(X_0): shift 0.
        self.delta[slots] = np.where(runs.adaptive_delta[run_ids], 0, runs.delta[run_ids])
        self.has_prediction[slots] = False
        self.assessments[slots] = 0
        self.has_previous[slots] = False
        self.transition_sums[slots] = 0.0
        self.shift_belief[slots] = 1.0 / self.n_angles
        self.last_event[slots] = -1
        self.last_assessment[slots] = np.nan
        self.last_reward[slots] = np.nan
        self._reset_evidence(slots)

    def keep(self, mask: BoolArray) -> None:
        """Drop the slots where ``mask`` is False (the engine's batch shrank)."""
        self._row = self._row[mask]

    def alpha_of(self, slots: IntArray) -> npt.NDArray[np.float64]:
        """The alpha each of ``slots`` holds for its next step."""
        return np.asarray(self.alpha[self._row[slots]])

    def delta_of(self, slots: IntArray) -> IntArray:
        """The forward model's shift each of ``slots`` holds, angle classes."""
        return np.asarray(self.delta[self._row[slots]])

    # --- the start of a step: SMC1's weighted prior (eqs. 5.2, 6.16) ---------------------------------------
    def weighted_priors(self, slots: IntArray) -> tuple[BoolArray, FloatArray]:
        """Which of ``slots`` start from a weighted prior, and those priors (log, not yet normalised)."""
        slots = self._row[slots]
        uses = (self.kind[slots] == 1) & self.has_prediction[slots] & (self.alpha[slots] > 0.0)
        chosen = slots[uses]
        flat = np.broadcast_to(self.flat, (chosen.size, *self.flat.shape[1:]))
        return uses, bayes.mix_log_belief_batch(self.prediction[chosen], flat, self.alpha[chosen])

    def mixes(self, slots: IntArray) -> BoolArray:
        """Which of ``slots`` will decide on SMC2's weighted posterior when their step ends."""
        return self._mixes(self._row[slots])

    def _mixes(self, rows: IntArray) -> BoolArray:
        return np.asarray((self.kind[rows] == 2) & self.has_prediction[rows] & (self.alpha[rows] > 0.0))

    # --- during a step: adaptive SMC1 keeps the evidence apart from its prior -----------------------------
    def needs_evidence(self, slots: IntArray) -> BoolArray:
        """Which of ``slots`` learn from a perception biased by their own prediction (adaptive SMC1) and so
        keep a flat-started shadow of it: the forward model is judged by the evidence, not by itself."""
        return self._needs_evidence(self._row[slots])

    def _needs_evidence(self, rows: IntArray) -> BoolArray:
        return np.asarray((self.kind[rows] == 1) & (self.adaptive_alpha[rows] | self.adaptive_delta[rows]))

    def reset_evidence(self, slots: IntArray) -> None:
        """Start the shadows of ``slots`` from the flat prior, as :meth:`Perceiver.reset` does."""
        self._reset_evidence(self._row[slots])

    def _reset_evidence(self, slots: IntArray) -> None:
        self.evidence[slots] = self.flat
        self.evidence_weights[slots] = bayes.probabilities(self.flat)
        self.evidence_total[slots] = self.evidence_weights[slots].sum(axis=(1, 2))

    def update_evidence(self, slots: IntArray, log_likelihood: FloatArray) -> None:
        """One tap's log likelihood (k, A, P) into the shadows of ``slots`` (eqs. 3.6-3.7)."""
        slots = self._row[slots]
        relative, weights, total = bayes.update(self.evidence[slots], log_likelihood)
        self.evidence[slots], self.evidence_weights[slots], self.evidence_total[slots] = (
            relative,
            weights,
            total,
        )

    def move_evidence(self, slots: IntArray, shift_classes: npt.ArrayLike) -> None:
        """The fingertip moved: shift the shadows of ``slots`` as :meth:`Perceiver.shift_position` does."""
        slots = self._row[slots]
        moved = bayes.move_belief(self.evidence[slots], shift_classes, self.evidence_weights[slots])
        self.evidence[slots] = moved
        self.evidence_weights[slots] = bayes.probabilities(moved)
        self.evidence_total[slots] = self.evidence_weights[slots].sum(axis=(1, 2))

    # --- the end of a step: SMC2's weighted posterior, assessment, learning, the next prediction ----------
    def finish(
        self,
        slots: IntArray,
        log_belief: FloatArray,
        total: FloatArray,
        angle_marginal: FloatArray,
        angle_index: IntArray,
        position_index: IntArray,
        belief: FloatArray,
    ) -> tuple[IntArray, IntArray, FloatArray]:
        """Finish the steps of ``slots`` whose perceptions decided.

        Takes each perception's working state (``log_belief`` relative to its best class and ``total``, as
        :func:`perception.bayes.update` returns them), its angle marginal and its decision (MAP indices and
        the compared belief); returns the decision to act on (SMC2's comes from the mixed posterior).
        """
        slots = self._row[slots]
        angle_index, position_index = angle_index.copy(), position_index.copy()
        belief = np.asarray(belief, dtype=np.float64).copy()
        active = self.kind[slots] != 0
        if not active.any():
            return angle_index, position_index, belief
        rows = np.flatnonzero(active)
        s = slots[rows]
        posterior = log_belief[rows] - np.log(total[rows])[:, None, None]
        own_angle = np.asarray(angle_marginal[rows], dtype=np.float64)
        own_angle = own_angle / own_angle.sum(axis=1, keepdims=True)
        final, final_angle = posterior, own_angle.copy()
        perceived, shadowed = self._perceived_angle(s, own_angle)
        mixing = np.flatnonzero(self._mixes(s))
        if mixing.size:
            decided = self._weighted_posterior(s[mixing], posterior[mixing])
            mixed, angle, (a_map, p_map, confidence) = decided
            angle_index[rows[mixing]] = a_map
            position_index[rows[mixing]] = p_map
            belief[rows[mixing]] = confidence
            final = posterior.copy()
            final[mixing] = mixed
            final_angle[mixing] = angle
        self._assess(s, perceived, own_angle)
        self._learn_delta(s, perceived)
        self._predict(s, final, final_angle)
        if shadowed.size:
            self._reset_evidence(s[shadowed])
        return angle_index, position_index, belief

    def _perceived_angle(self, s: IntArray, own_angle: FloatArray) -> tuple[FloatArray, IntArray]:
        """What this step perceived: the perceiver's angle belief, or adaptive SMC1's flat-started shadow
        (rows of ``s`` with a shadow are returned too)."""
        perceived = own_angle.copy()
        shadowed = np.flatnonzero(self._needs_evidence(s))
        if shadowed.size:
            slot = s[shadowed]
            evidence_angle, _ = bayes.marginals(self.evidence_weights[slot], self.evidence_total[slot])
            evidence_angle = np.asarray(evidence_angle, dtype=np.float64)
            perceived[shadowed] = evidence_angle / evidence_angle.sum(axis=1, keepdims=True)
        return perceived, shadowed

    def _weighted_posterior(
        self, s: IntArray, posterior: FloatArray
    ) -> tuple[FloatArray, FloatArray, tuple[IntArray, IntArray, FloatArray]]:
        """Eqs. 5.4-5.8 (6.17): SMC2's weighted posterior, its normalised angle marginal and its decision."""
        mixed = bayes.normalise(bayes.mix_log_belief_batch(self.prediction[s], posterior, self.alpha[s]))
        angle, position = bayes.marginals(bayes.probabilities(mixed))
        _, a_map, p_map, confidence = bayes.decide(angle, position, 1.0, self.decide_on)
        angle64 = np.asarray(angle, dtype=np.float64)
        return mixed, angle64 / angle64.sum(axis=1, keepdims=True), (a_map, p_map, confidence)

    def _assess(self, s: IntArray, perceived: FloatArray, own_angle: FloatArray) -> None:
        """Eqs. 6.11-6.15: how much this step's perception believed what the forward model predicted."""
        assessed = np.flatnonzero(self.has_prediction[s])
        self.last_assessment[s] = np.nan
        if not assessed.size:
            return
        slot = s[assessed]
        predicted = self.predicted_angle[slot]
        reading = self.assessment[slot]
        score = perceived[assessed, predicted]
        by_posterior = np.flatnonzero(reading == ASSESSMENTS.index("posterior"))
        if by_posterior.size:
            score[by_posterior] = own_angle[assessed[by_posterior], predicted[by_posterior]]
        as_written = np.flatnonzero(reading == ASSESSMENTS.index("as-written"))
        if as_written.size:
            # Eq. 6.12 with the t of this assessment; both terms are distributions, so 6.13's eta is 1.
            t = (self.assessments[slot[as_written]] + 1).astype(np.float64)
            own = self.predicted_angle_belief[slot[as_written], predicted[as_written]]
            score[as_written] = (t - 1.0) / t * own + score[as_written] / t
        self.last_assessment[slot] = score
        learn = self.adaptive_alpha[slot]
        if learn.any():
            learning = slot[learn]
            self.assessments[learning] += 1
            self.alpha[learning] = running_confidence(
                self.alpha[learning], self.assessments[learning], score[learn]
            )

    def _learn_delta(self, s: IntArray, perceived: FloatArray) -> None:
        """Eqs. 6.1-6.9: the shift the forward model learns from the previous belief and this perception."""
        self.last_reward[s] = np.nan
        learning_delta = np.flatnonzero(self.adaptive_delta[s] & self.has_previous[s])
        if not learning_delta.size:
            return
        slot = s[learning_delta]
        losses = information_loss(self.previous_angle[slot], perceived[learning_delta])
        event, reward = pig_event(losses)
        sums, shift_belief = self.transition_sums[slot], self.shift_belief[slot]
        current = self.delta[slot] % self.n_angles
        _, best = dbn_step(sums, shift_belief, self.last_event[slot], event, reward, current)
        self.transition_sums[slot], self.shift_belief[slot] = sums, shift_belief
        self.last_event[slot] = event
        self.last_reward[slot] = reward
        self.delta[slot] = signed_shift(best, self.n_angles)

    def _predict(self, s: IntArray, final: FloatArray, final_angle: FloatArray) -> None:
        """Eq. 5.1 (6.10): the prediction for the next step."""
        self.previous_angle[s] = final_angle
        self.has_previous[s] = True
        self.prediction[s] = bayes.shift_angles(final, self.delta[s])
        source = (np.arange(self.n_angles)[None, :] - self.delta[s][:, None]) % self.n_angles
        predicted = np.take_along_axis(final_angle, source, axis=1)
        self.predicted_angle_belief[s] = predicted
        self.predicted_angle[s] = predicted.argmax(axis=1)
        self.has_prediction[s] = True


# --- the stepwise strategy ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class StrategyStep:
    """What a strategy did in the step it just finished (diagnostics; the live module may publish them)."""

    alpha_used: float
    """The alpha this step used (0 when it had no prediction)."""
    delta_used: int | None
    """The shift of the prediction this step used, angle classes (None: no prediction yet)."""
    mixed: bool
    """Whether the decision came from SMC2's weighted posterior."""
    assessment: float | None
    """O_t(w_decision): the perceived probability of the predicted angle class (None: no prediction)."""
    pig_reward: float | None
    """The PIG reward of the observed shift (None: Delta not learned this step)."""
    alpha_next: float
    delta_next: int
    """Alpha and Delta for the next step."""


_ONE = np.zeros(1, dtype=np.int64)


class Strategy:
    """A strategy for one exploration, used step by step (batch of one :class:`StrategyBatch`).

    Call order: :meth:`start_step` (instead of ``perceiver.reset()``), then the perception's taps and moves,
    then :meth:`finish_step` with the perceiver and its deciding :class:`Decision`; act on what it returns;
    :meth:`restart` begins a new exploration.
    """

    def __init__(
        self,
        model: MeasurementModel,
        config: StrategyConfig | None = None,
        *,
        decide_on: DecisionVariable = "angle",
    ) -> None:
        self.model = model
        self.config = config if config is not None else StrategyConfig()
        self._runs = RunStrategies.from_configs([self.config])
        self._state = StrategyBatch(model, 1, decide_on)
        self.last: StrategyStep | None = None
        self.restart()

    def restart(self) -> None:
        """Forget the experience: the next step has no prediction; adaptive estimates start again."""
        self._state.assign(_ONE, self._runs, _ONE)
        self.last = None

    @property
    def alpha(self) -> float:
        """The alpha the next step will use."""
        return float(self._state.alpha[0]) if self._state.has_prediction[0] else 0.0

    @property
    def delta_classes(self) -> int:
        """The forward model's current shift, angle classes."""
        return int(self._state.delta[0])

    @property
    def prediction(self) -> FloatArray | None:
        """The forward model's prediction for the next step (probabilities (A, P)), if any."""
        if not self._state.has_prediction[0] or self.config.strategy == "none":
            return None
        return np.asarray(bayes.probabilities(self._state.prediction[:1])[0], dtype=np.float64)

    def start_step(self, perceiver: Perceiver) -> None:
        """Reset ``perceiver`` for a new exploration step: flat, or SMC1's weighted prior."""
        uses, priors = self._state.weighted_priors(_ONE)
        if uses[0]:
            perceiver.reset(log_prior=priors[0])
        else:
            perceiver.reset()

    def finish_step(self, perceiver: Perceiver, decision: Decision) -> Decision:
        """The step decided (crossed or capped): return the decision to act on and learn for the next step."""
        state = self._state
        if self.config.strategy == "none":
            return decision
        alpha_used = self.alpha
        delta_used = int(state.delta[0]) if state.has_prediction[0] else None
        mixes = bool(state.mixes(_ONE)[0])
        if state.needs_evidence(_ONE)[0]:
            # Replay the step without its prior, exactly as the engine's shadow followed it tap by tap.
            state.reset_evidence(_ONE)
            for event in perceiver.history:
                if isinstance(event, float):
                    state.move_evidence(_ONE, np.array([event]))
                else:
                    state.update_evidence(_ONE, event[None])
        log_belief, weights, total = perceiver.working_state
        angle_marginal, _ = bayes.marginals(weights, total)
        angle_index, position_index, belief = state.finish(
            _ONE,
            log_belief,
            total,
            angle_marginal,
            np.array([decision.angle_index]),
            np.array([decision.position_index]),
            np.array([decision.belief]),
        )
        assessment, reward = float(state.last_assessment[0]), float(state.last_reward[0])
        self.last = StrategyStep(
            alpha_used=alpha_used,
            delta_used=delta_used,
            mixed=mixes,
            assessment=None if np.isnan(assessment) else assessment,
            pig_reward=None if np.isnan(reward) else reward,
            alpha_next=float(state.alpha[0]),
            delta_next=int(state.delta[0]),
        )
        if not mixes:
            return decision
        a, p = int(angle_index[0]), int(position_index[0])
        return replace(
            decision,
            angle_index=a,
            position_index=p,
            angle_deg=float(self.model.angles_deg[a]),
            position_mm=float(self.model.position_centres_mm[p]),
            belief=float(belief[0]),
        )
