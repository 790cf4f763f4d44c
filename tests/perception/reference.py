"""Small, obviously correct reference implementations of the thesis's equations (loops, no tricks).

The fast library must agree with these on small cases.
"""

from __future__ import annotations

import math

import numpy as np

from perception.dataset import TactileDataset


def histogram_model(train: TactileDataset, n_bins: int, floor: float) -> np.ndarray:
    """Eq. 3.4 with the floor: P[a, p, k, b]."""
    n_positions = train.n_positions
    prob = np.zeros((train.n_angles, n_positions, train.n_taxels, n_bins))
    for a in range(train.n_angles):
        for p in range(n_positions):
            taps = train.class_taps(a, p)
            for k in range(train.n_taxels):
                counts = [0] * n_bins
                for tap in taps:
                    for value in tap[k]:
                        counts[int(value) * n_bins // 256] += 1
                total = sum(counts)
                for b in range(n_bins):
                    prob[a, p, k, b] = (counts[b] / total + floor) / (1 + n_bins * floor)
    return prob


def log_likelihood(prob: np.ndarray, tap: np.ndarray) -> np.ndarray:
    """Eq. 3.5: the mean over taxels and samples of log P(b_k(j) | c, k)."""
    n_angles, n_positions, n_taxels, n_bins = prob.shape
    out = np.zeros((n_angles, n_positions))
    for a in range(n_angles):
        for p in range(n_positions):
            total = 0.0
            for k in range(n_taxels):
                for value in tap[k]:
                    total += math.log(prob[a, p, k, int(value) * n_bins // 256])
            out[a, p] = total / (n_taxels * tap.shape[1])
    return out


def update(prior: np.ndarray, log_lik: np.ndarray) -> np.ndarray:
    """Eqs. 3.6-3.7 in probability space (fine for the few taps of a reference case)."""
    joint = [
        [prior[a, p] * math.exp(log_lik[a, p]) for p in range(prior.shape[1])] for a in range(prior.shape[0])
    ]
    norm = sum(sum(row) for row in joint)
    return np.array([[value / norm for value in row] for row in joint])


def marginals(posterior: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 3.8-3.9."""
    n_angles, n_positions = posterior.shape
    angle = np.array([sum(posterior[a, p] for p in range(n_positions)) for a in range(n_angles)])
    position = np.array([sum(posterior[a, p] for a in range(n_angles)) for p in range(n_positions)])
    return angle, position


def shift_positions(posterior: np.ndarray, shift: int) -> np.ndarray:
    """Move every class's mass ``shift`` positions, clamping at the ends."""
    n_angles, n_positions = posterior.shape
    out = np.zeros_like(posterior)
    for a in range(n_angles):
        for p in range(n_positions):
            destination = min(max(p + shift, 0), n_positions - 1)
            out[a, destination] += posterior[a, p]
    return out
