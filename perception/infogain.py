"""Beyond the thesis: repositioning by expected information gain about the edge angle.

Active perception (eq. 3.12) always moves the position MAP to one fixed fixation class, the one where passive
perception was best on average. :class:`InformationGainPolicy` instead chooses, after each tap, the move
whose next tap is expected to reduce the entropy of the *angle* belief the most (the thesis's future work:
"repositioning towards the places with more interesting information"), given what the belief already knows.

How the expectation is formed (the choices, and why):

* **Candidate moves.** One per position class j: the move that brings the position MAP to class j,
  ``centre_j - x_MAP``, as eq. 3.12 does for the fixation class alone. Staying put is among them.
* **What the fingertip would feel.** The measurement model predicts a tap from class c: its expected log
  likelihood against every class c' is ``E[c, c'] = mean over taxels of sum_b P(b | c, k) log P(b | c', k)``
  (eq. 3.5 averages log P over a tap's samples, so this is its expectation under the model; one product of
  the model's tables, computed once). The predicted posterior if the truth is c is ``b_j * exp(E[c])``,
  normalised, with ``b_j`` the belief moved by candidate j's shift (the perceiver's motion model).
* **Which truths.** The expectation over c uses the ``truths`` most probable classes of ``b_j`` (4 by
  default), weighted by their renormalised probabilities: the classes that carry the belief, at a fixed
  cost per tap. With 2, 4 or 8 the decisions' errors and reaction times agree within the Monte Carlo noise
  (1000 trials); 4 costs half of 8.
* **The score.** The expected entropy (nats) of the predicted angle marginal; the move with the lowest
  wins (the current entropy is the same for every move, so this maximises the expected gain). Ties go to
  the smaller move, and so do differences under :data:`ENTROPY_TOLERANCE` (a certain belief stays put).

The mean evidence E is what the model expects of its own training taps, so it is optimistic about how much
one tap separates neighbouring classes; only the ranking of moves matters here. No randomness.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from perception import bayes
from perception.bayes import Perceiver
from perception.model import MeasurementModel
from tactile_mw.errors import ConfigError

FloatArray = npt.NDArray[np.floating[Any]]
IntArray = npt.NDArray[np.int64]
#: Expected entropies closer than this (nats) to the lowest count as equal; the smallest such move wins.
ENTROPY_TOLERANCE = 1e-6
#: Belief rows evaluated together: (rows x candidates x truths x classes) float32 stays near 5 MB.
ROWS_PER_PASS = 16


def expected_log_likelihood(model: MeasurementModel) -> npt.NDArray[np.float32]:
    """``E[c, c']``: the expected eq. 3.5 log likelihood of class c' for a tap from class c, (C, C)."""
    n_classes = model.n_angles * model.n_positions
    log_prob = model.log_prob.reshape(n_classes, model.n_taxels * model.n_bins)
    expected = (np.exp(log_prob) @ log_prob.T) / model.n_taxels
    return np.asarray(expected, dtype=np.float32)


class InformationGainPolicy:
    """Chooses each repositioning move by the expected reduction of the angle belief's entropy."""

    def __init__(self, model: MeasurementModel, *, truths: int = 4) -> None:
        n_classes = model.n_angles * model.n_positions
        if isinstance(truths, bool) or not isinstance(truths, int) or not 1 <= truths <= n_classes:
            raise ConfigError(f"truths: must be an integer in 1..{n_classes}, got {truths!r}")
        self.model = model
        self.truths = truths
        self.expected = expected_log_likelihood(model)

    def move(self, perceiver: Perceiver) -> float:
        """The move (mm) for the perceiver's current belief: what the live module calls instead of
        :func:`perception.policies.active_move`."""
        log_belief, weights, total = perceiver.working_state
        position_index = np.asarray([int(perceiver.position_marginal.argmax())])
        return float(self.moves(log_belief, weights, total, position_index)[0])

    def moves(
        self, log_belief: FloatArray, weights: FloatArray, total: FloatArray, position_index: IntArray
    ) -> npt.NDArray[np.float64]:
        """The chosen move (mm) for each belief of a batch, given in :func:`perception.bayes.update`'s
        working form, with its position MAP index."""
        centres = self.model.position_centres_mm
        width = self.model.position_width_mm
        n_rows = log_belief.shape[0]
        out = np.zeros(n_rows)
        if width <= 0.0:
            return out
        # Candidates in order of distance from the MAP, so that argmin's first-of-equals is the smaller move.
        for start in range(0, n_rows, ROWS_PER_PASS):
            rows = slice(start, min(start + ROWS_PER_PASS, n_rows))
            candidate_moves = centres[None, :] - centres[position_index[rows]][:, None]  # (r, J)
            order = np.argsort(np.abs(candidate_moves), axis=1, kind="stable")
            candidate_moves = np.take_along_axis(candidate_moves, order, axis=1)
            entropy = self._expected_entropy(log_belief[rows], weights[rows], total[rows], candidate_moves)
            # The nearest move within ENTROPY_TOLERANCE of the best: smaller differences are no information.
            near_best = entropy <= entropy.min(axis=1, keepdims=True) + ENTROPY_TOLERANCE
            best = near_best.argmax(axis=1)
            out[rows] = candidate_moves[np.arange(best.size), best]
        return out

    def _expected_entropy(
        self, log_belief: FloatArray, weights: FloatArray, total: FloatArray, moves_mm: FloatArray
    ) -> npt.NDArray[np.float64]:
        """Expected angle entropy after the next tap, (rows, candidates)."""
        n_rows, n_candidates = moves_mm.shape
        n_angles, n_positions = self.model.class_shape
        posterior = log_belief - np.log(total)[:, None, None]
        repeated = np.repeat(posterior, n_candidates, axis=0)
        shift = bayes.whole_shift(moves_mm.reshape(-1) / self.model.position_width_mm)
        # The shift alone: the motion slip's 1e-3 would not change the ranking of moves.
        probability = np.repeat(bayes.probabilities(posterior), n_candidates, axis=0)
        moved = bayes.shift_positions(repeated, shift, probability).reshape(n_rows, n_candidates, -1)
        # The classes carrying each moved belief, and their renormalised weights.
        truth = np.argpartition(-moved, self.truths - 1, axis=2)[:, :, : self.truths]  # (r, J, K)
        truth_log = np.take_along_axis(moved, truth, axis=2)
        truth_weight = np.exp(truth_log - truth_log.max(axis=2, keepdims=True))
        truth_weight /= truth_weight.sum(axis=2, keepdims=True)
        # Predicted log posterior for each truth: moved belief + that truth's expected evidence.
        predicted = moved[:, :, None, :] + self.expected[truth]  # (r, J, K, C)
        predicted -= predicted.max(axis=3, keepdims=True)
        np.maximum(predicted, bayes.EXP_FLOOR, out=predicted)
        np.exp(predicted, out=predicted)
        angle = predicted.reshape(n_rows, n_candidates, self.truths, n_angles, n_positions).sum(axis=4)
        angle /= angle.sum(axis=3, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            entropy = -np.where(angle > 0.0, angle * np.log(angle), 0.0).sum(axis=3)  # (r, J, K)
        return np.asarray((entropy * truth_weight).sum(axis=2), dtype=np.float64)
