"""The vectorised Monte Carlo engines: many trials at once, the same decisions as the stepwise loops.

Two ideas make 10,000 trials per threshold cheap:

* **A fixed likelihood table.** Every test tap's log likelihood against every class is computed once
  (:meth:`perception.model.MeasurementModel.log_likelihood_table`); a trial's tap is a row lookup.
* **One trajectory serves every threshold.** In offline discrimination, nothing a trial does before it
  stops depends on the threshold: passive trials stay put, active ones move after every tap that did not
  cross. So each trial is run once, until its belief exceeds the *highest* threshold studied (or the tap
  cap), recording the belief and MAP estimates after every tap; the decision at any lower threshold is read
  off at its first crossing. With common random numbers (the same start classes and tap draws for every
  threshold and both modes) this is exactly what separate runs per threshold would give.

Contour following is different: where a step decides changes where the next begins, so runs for different
thresholds are simulated side by side in one batch instead.

Both engines call the batch functions of :mod:`perception.bayes` that the stepwise :class:`Perceiver` calls,
on the same inputs, so their decisions agree with :mod:`perception.exploration` trial by trial (tested).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from perception import bayes
from perception.dataset import TactileDataset
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.policies import Mode, circular_error_deg
from perception.strategies import RunStrategies, StrategyBatch
from perception.world import DatasetTapSource, World, _points
from tactile_mw.errors import ConfigError

FloatArray = npt.NDArray[np.floating[Any]]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
#: Trials advanced together: large enough to amortise numpy's per-call cost, small enough that a chunk's
#: beliefs (128 x 1296 float32, 660 kB) stay in the processor's cache.
CHUNK = 128


def random_starts(
    model: MeasurementModel, rng: np.random.Generator, n_trials: int, max_taps: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """Trials from random classes, for :func:`simulate_trajectories`: start angles, start positions
    (``n_trials`` integers each), then the tap variates (``(n_trials, max_taps)`` uniforms), drawn from
    ``rng`` in that order."""
    start_angle = rng.integers(0, model.n_angles, n_trials)
    start_position = rng.integers(0, model.n_positions, n_trials)
    return start_angle, start_position, rng.random((n_trials, max_taps))


def initial_log_belief(model: MeasurementModel) -> FloatArray:
    """The flat prior exactly as :meth:`Perceiver.reset` builds it, shape (1, A, P)."""
    return bayes.normalise(bayes.uniform_log_belief(*model.class_shape)[None])


# --- offline discrimination (chapter 3) and edge detection (Algorithm 1) -----------------------------------
@dataclass(frozen=True)
class Trajectories:
    """Per trial and tap: the compared belief, the MAP classes and the true position class.

    Entries after a trial's last tap are -1 (indices) or NaN (belief).
    """

    belief: FloatArray
    angle_index: IntArray
    position_index: IntArray
    true_position: IntArray
    true_angle: IntArray
    last_tap: IntArray


@dataclass(frozen=True)
class Decisions:
    """The decision each trial makes at one threshold."""

    threshold: float
    taps: IntArray
    angle_index: IntArray
    position_index: IntArray
    true_angle: IntArray
    true_position: IntArray
    capped: BoolArray
    angle_error_deg: FloatArray
    position_error_mm: FloatArray


def simulate_trajectories(
    model: MeasurementModel,
    table: npt.NDArray[np.float32],
    test: TactileDataset,
    start_angle: IntArray,
    start_position: IntArray,
    *,
    uniforms: FloatArray,
    mode: Mode,
    target_position_mm: float,
    decide_on: bayes.DecisionVariable = "angle",
    stop_threshold: float = 0.99,
    policy: InformationGainPolicy | None = None,
    progress: Callable[[int], None] | None = None,
) -> Trajectories:
    """Run trials (start classes, one uniform per tap in ``uniforms`` (n_trials, max_taps)) until each
    one's belief exceeds ``stop_threshold`` or reaches ``max_taps = uniforms.shape[1]``. Active trials move
    to the fixation class (eq. 3.12), or where ``policy`` chooses."""
    if mode not in ("passive", "active"):
        raise ConfigError(f"mode: must be 'passive' or 'active', got {mode!r}")
    n_trials, max_taps = uniforms.shape
    n_angles, n_positions = model.class_shape
    tpp = test.taps_per_position
    centres = model.position_centres_mm
    width = model.position_width_mm
    source = DatasetTapSource(test)
    belief = np.full((n_trials, max_taps), np.nan)
    angle_map = np.full((n_trials, max_taps), -1, dtype=np.int64)
    position_map = np.full((n_trials, max_taps), -1, dtype=np.int64)
    true_position = np.full((n_trials, max_taps), -1, dtype=np.int64)
    last_tap = np.full(n_trials, max_taps - 1, dtype=np.int64)
    flat = initial_log_belief(model)
    for start in range(0, n_trials, CHUNK):
        # Live trials are kept in compact arrays; a trial that stops is dropped from them.
        trial = np.arange(start, min(start + CHUNK, n_trials))
        angle = start_angle[trial]
        position = start_position[trial].copy()
        log_belief = np.repeat(flat, trial.size, axis=0)
        for tap in range(max_taps):
            choice = source.choose(uniforms[trial, tap])
            log_lik = table[angle, position * tpp + choice].reshape(-1, n_angles, n_positions)
            log_belief, weights, total = bayes.update(log_belief, log_lik)
            angle_marginal, position_marginal = bayes.marginals(weights, total)
            _, a_map, p_map, confidence = bayes.decide(angle_marginal, position_marginal, 1.0, decide_on)
            belief[trial, tap] = confidence
            angle_map[trial, tap] = a_map
            position_map[trial, tap] = p_map
            true_position[trial, tap] = position
            stop = confidence > stop_threshold
            if stop.any():
                last_tap[trial[stop]] = tap
                keep = ~stop
                trial, angle, position = trial[keep], angle[keep], position[keep]
                log_belief, weights, total, p_map = log_belief[keep], weights[keep], total[keep], p_map[keep]
                if trial.size == 0:
                    break
            if mode == "active" and tap < max_taps - 1:
                if policy is None:
                    move = target_position_mm - centres[p_map]
                else:
                    move = policy.moves(log_belief, weights, total, p_map)
                moving = move != 0.0
                if moving.any():
                    shift = bayes.whole_shift(move[moving] / width)
                    if moving.all():
                        log_belief = bayes.move_belief(log_belief, shift, weights)
                    else:
                        log_belief[moving] = bayes.move_belief(log_belief[moving], shift, weights[moving])
                    step = np.rint(move[moving] / width).astype(np.int64)
                    position[moving] = np.clip(position[moving] + step, 0, n_positions - 1)
        if progress is not None:
            progress(min(start + CHUNK, n_trials) - start)
    return Trajectories(belief, angle_map, position_map, true_position, start_angle.copy(), last_tap)


def decisions_at(
    trajectories: Trajectories, threshold: float, model: MeasurementModel, test: TactileDataset
) -> Decisions:
    """Each trial's decision at ``threshold``: its first tap whose belief exceeds it, else its last tap."""
    threshold = bayes.check_threshold(threshold)
    crossed = trajectories.belief > threshold  # NaN compares False
    any_crossed = crossed.any(axis=1)
    tap = np.where(any_crossed, crossed.argmax(axis=1), trajectories.last_tap)
    rows = np.arange(tap.size)
    angle_index = trajectories.angle_index[rows, tap]
    position_index = trajectories.position_index[rows, tap]
    true_position = trajectories.true_position[rows, tap]
    angle_error = circular_error_deg(model.angles_deg[angle_index], test.angles_deg[trajectories.true_angle])
    position_error = np.abs(
        model.position_centres_mm[position_index] - test.position_centres_mm[true_position]
    )
    return Decisions(
        threshold=threshold,
        taps=tap + 1,
        angle_index=angle_index,
        position_index=position_index,
        true_angle=trajectories.true_angle,
        true_position=true_position,
        capped=np.asarray(~any_crossed),
        angle_error_deg=np.asarray(angle_error, dtype=np.float64),
        position_error_mm=position_error,
    )


# --- contour following (chapter 4) -------------------------------------------------------------------------
class LineBundle:
    """Many line worlds at once, one line angle per run, with the arithmetic of :class:`World` over a
    :class:`perception.world.Line` through the origin."""

    def __init__(
        self, angles_deg: FloatArray, edge_offset_mm: float, offset_limits_mm: tuple[float, float]
    ) -> None:
        self.angles_deg = np.asarray(angles_deg, dtype=np.float64)
        self.edge_offset_mm = edge_offset_mm
        self.offset_limits_mm = offset_limits_mm
        theta = np.deg2rad(self.angles_deg)
        self.normals = np.stack([np.cos(theta), np.sin(theta)], axis=1)

    def true_edges(self, poses: FloatArray, runs: IntArray) -> tuple[FloatArray, FloatArray]:
        normal = self.normals[runs]
        distance = poses[:, 0] * normal[:, 0] + poses[:, 1] * normal[:, 1]
        return self.angles_deg[runs] % 360.0, self.edge_offset_mm + distance

    def move(
        self, poses: FloatArray, runs: IntArray, distance_mm: FloatArray, direction_deg: FloatArray
    ) -> FloatArray:
        theta = np.deg2rad(direction_deg)
        moved = poses + np.stack([distance_mm * np.cos(theta), distance_mm * np.sin(theta)], axis=-1)
        normal = self.normals[runs]
        distance = moved[:, 0] * normal[:, 0] + moved[:, 1] * normal[:, 1]
        nearest = moved - distance[:, None] * normal
        low, high = (limit - self.edge_offset_mm for limit in self.offset_limits_mm)
        clipped = np.clip(distance, low, high)
        angle = np.deg2rad(self.angles_deg[runs] % 360.0)
        normals = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return np.where((clipped != distance)[:, None], nearest + clipped[:, None] * normals, moved)

    draws_landing = False

    def advance(
        self,
        poses: FloatArray,
        runs: IntArray,
        distance_mm: FloatArray,
        direction_deg: FloatArray,
        landing: FloatArray | None = None,
    ) -> FloatArray:
        """The exploration move: on a line, a move like any other."""
        return self.move(poses, runs, distance_mm, direction_deg)


class SharedWorld:
    """One world for every run, behind the same interface as :class:`LineBundle`."""

    def __init__(self, world: World) -> None:
        self.world = world

    def true_edges(self, poses: FloatArray, runs: IntArray) -> tuple[FloatArray, FloatArray]:
        return self.world.true_edges(poses)

    def move(
        self, poses: FloatArray, runs: IntArray, distance_mm: FloatArray, direction_deg: FloatArray
    ) -> FloatArray:
        return self.world.move(poses, distance_mm, direction_deg)

    @property
    def draws_landing(self) -> bool:
        return self.world.draws_landing

    def advance(
        self,
        poses: FloatArray,
        runs: IntArray,
        distance_mm: FloatArray,
        direction_deg: FloatArray,
        landing: FloatArray | None = None,
    ) -> FloatArray:
        return self.world.advance(poses, distance_mm, direction_deg, landing)


@dataclass(frozen=True)
class ContourBatch:
    """Per run and exploration step: the decision, the truth at the deciding tap, the taps taken."""

    angle_index: IntArray
    position_index: IntArray
    true_angle_deg: FloatArray
    true_offset_mm: FloatArray
    taps: IntArray
    capped: BoolArray
    decision_pose: FloatArray
    """(runs, steps, 2): where each step decided."""
    alpha: FloatArray | None = None
    """With strategies: the alpha each run holds after each step (the next step's; chapter 6's alpha_t)."""
    delta_classes: IntArray | None = None
    """With strategies: the forward model's shift after each step, angle classes (signed)."""

    def angle_error_deg(self, model: MeasurementModel) -> FloatArray:
        return np.asarray(circular_error_deg(model.angles_deg[self.angle_index], self.true_angle_deg))

    def position_error_mm(self, model: MeasurementModel) -> FloatArray:
        centres = model.position_centres_mm
        true_class = np.abs(centres[None, None, :] - self.true_offset_mm[:, :, None]).argmin(axis=2)
        return np.asarray(np.abs(centres[self.position_index] - centres[true_class]))

    def offset_error_mm(self, model: MeasurementModel) -> FloatArray:
        return np.asarray(np.abs(model.position_centres_mm[self.position_index] - self.true_offset_mm))


def simulate_contours(
    model: MeasurementModel,
    table: npt.NDArray[np.float32],
    test: TactileDataset,
    worlds: LineBundle | SharedWorld,
    start_poses: FloatArray,
    *,
    uniforms: FloatArray,
    thresholds: FloatArray,
    active: BoolArray,
    n_steps: int,
    step_mm: float,
    target_position_mm: float,
    max_taps: int,
    uniform_rows: IntArray | None = None,
    strategies: RunStrategies | None = None,
    batch_size: int = 4 * CHUNK,
    progress: Callable[[int], None] | None = None,
) -> ContourBatch:
    """Run contour-following runs side by side, each with its own threshold and mode.

    Run r's k-th tap (counted over the whole run) uses ``uniforms[uniform_rows[r], k]`` (``uniform_rows``
    defaults to r) to pick a tap of the nearest test class, as :class:`perception.world.DatasetTapSource`
    does with ``rng.random()``; runs that share a row share their draws. Up to ``batch_size`` runs advance
    together; a run that finishes its steps hands its slot to the next pending run, so batches stay full.
    ``strategies`` gives each run a chapter 5-6 strategy (:class:`perception.strategies.StrategyBatch`
    does the work, the same object the stepwise :class:`perception.strategies.Strategy` drives).
    """
    n_runs = start_poses.shape[0]
    rows_of = np.arange(n_runs) if uniform_rows is None else np.asarray(uniform_rows, dtype=np.int64)
    if rows_of.shape != (n_runs,) or rows_of.min() < 0 or rows_of.max() >= uniforms.shape[0]:
        raise ConfigError("uniform_rows: need one valid row of uniforms per run")
    needed = n_steps * (max_taps + 1) if worlds.draws_landing else n_steps * max_taps
    if uniforms.shape[1] < needed:
        raise ConfigError(
            f"uniforms: need at least {needed} columns (n_steps * max_taps, and one per step for landings)"
        )
    n_angles, n_positions = model.class_shape
    tpp = test.taps_per_position
    centres = model.position_centres_mm
    width = model.position_width_mm
    source = DatasetTapSource(test)
    flat = initial_log_belief(model)
    starts = _points(start_poses)
    thresholds = np.asarray(thresholds, dtype=np.float64)
    active = np.asarray(active, dtype=bool)
    shape = (n_runs, n_steps)
    out_angle = np.zeros(shape, dtype=np.int64)
    out_position = np.zeros(shape, dtype=np.int64)
    out_true_angle = np.zeros(shape)
    out_true_offset = np.zeros(shape)
    out_taps = np.zeros(shape, dtype=np.int64)
    out_capped = np.zeros(shape, dtype=bool)
    out_pose = np.zeros((*shape, 2))
    if strategies is not None and strategies.size != n_runs:
        raise ConfigError("strategies: need one strategy per run")
    out_alpha = np.zeros(shape) if strategies is not None else None
    out_delta = np.zeros(shape, dtype=np.int64) if strategies is not None else None

    # Slots of the batch; ``run[i]`` is the run in slot i.
    pending = 0
    run = np.arange(min(batch_size, n_runs))
    pending = run.size
    pose = starts[run].copy()
    log_belief = np.repeat(flat, run.size, axis=0)
    step = np.zeros(run.size, dtype=np.int64)
    taps_in_step = np.zeros(run.size, dtype=np.int64)
    taps_in_run = np.zeros(run.size, dtype=np.int64)
    state = StrategyBatch(model, run.size) if strategies is not None else None
    if state is not None and strategies is not None:
        state.assign(np.arange(run.size), strategies, run)
    while run.size:
        threshold, is_active = thresholds[run], active[run]
        true_angle, true_offset = worlds.true_edges(pose, run)
        angle_index, position_index = source.locate(true_angle, true_offset)
        choice = source.choose(uniforms[rows_of[run], taps_in_run])
        log_lik = table[angle_index, position_index * tpp + choice].reshape(-1, n_angles, n_positions)
        log_belief, weights, total = bayes.update(log_belief, log_lik)
        if state is not None:
            shadowed = np.flatnonzero(state.needs_evidence(np.arange(run.size)))
            if shadowed.size:
                state.update_evidence(shadowed, log_lik[shadowed])
        angle_marginal, position_marginal = bayes.marginals(weights, total)
        crossed, a_map, p_map, confidence = bayes.decide(angle_marginal, position_marginal, threshold)
        taps_in_step += 1
        taps_in_run += 1
        finished = crossed | (taps_in_step >= max_taps)

        # Steps that decided: record, move along the perceived edge, start the next step from a flat prior.
        if finished.any():
            done, k = run[finished], step[finished]
            slots = np.flatnonzero(finished)
            decided_angle, decided_position = a_map[finished], p_map[finished]
            if state is not None and out_alpha is not None and out_delta is not None:
                decided_angle, decided_position, _ = state.finish(
                    slots,
                    log_belief[finished],
                    total[finished],
                    angle_marginal[finished],
                    decided_angle,
                    decided_position,
                    confidence[finished],
                )
                out_alpha[done, k] = state.alpha_of(slots)
                out_delta[done, k] = state.delta_of(slots)
            out_angle[done, k] = decided_angle
            out_position[done, k] = decided_position
            out_true_angle[done, k] = true_angle[finished]
            out_true_offset[done, k] = true_offset[finished]
            out_taps[done, k] = taps_in_step[finished]
            out_capped[done, k] = ~crossed[finished]
            out_pose[done, k] = pose[finished]
            direction = model.angles_deg[decided_angle] + 90.0
            landing = None
            if worlds.draws_landing:
                # The landing offset takes the run's next variate, as the stepwise follower's rng.random().
                landing = uniforms[rows_of[done], taps_in_run[finished]]
                taps_in_run[finished] += 1
            pose[finished] = worlds.advance(
                pose[finished], done, np.full(done.size, step_mm), direction, landing
            )
            log_belief[finished] = flat
            if state is not None:
                weighted, priors = state.weighted_priors(slots)
                if weighted.any():
                    log_belief[slots[weighted]] = bayes.normalise(priors)
            taps_in_step[finished] = 0
            step[finished] += 1
        # Steps still perceiving: active ones reposition along the perceived edge normal.
        move = np.where(is_active & ~finished, target_position_mm - centres[p_map], 0.0)
        moving = move != 0.0
        if moving.any():
            shift = bayes.whole_shift(move[moving] / width)
            log_belief[moving] = bayes.move_belief(log_belief[moving], shift, weights[moving])
            if state is not None:
                movers = np.flatnonzero(moving)
                shadowed_movers = state.needs_evidence(movers)
                if shadowed_movers.any():
                    state.move_evidence(movers[shadowed_movers], shift[shadowed_movers])
            direction = model.angles_deg[a_map[moving]]
            pose[moving] = worlds.move(pose[moving], run[moving], move[moving], direction)
        # Runs done with all their steps give their slots to pending runs, or the batch shrinks.
        over = np.flatnonzero(step >= n_steps)
        if over.size:
            if progress is not None:
                progress(int(over.size))
            fresh = np.arange(pending, min(pending + over.size, n_runs))
            pending += fresh.size
            refill, drop = over[: fresh.size], over[fresh.size :]
            run[refill] = fresh
            pose[refill] = starts[fresh]
            log_belief[refill] = flat
            step[refill] = 0
            taps_in_step[refill] = 0
            taps_in_run[refill] = 0
            if state is not None and strategies is not None:
                state.assign(refill, strategies, fresh)
            if drop.size:
                keep = np.ones(run.size, dtype=bool)
                keep[drop] = False
                run, pose, log_belief, step = run[keep], pose[keep], log_belief[keep], step[keep]
                taps_in_step, taps_in_run = taps_in_step[keep], taps_in_run[keep]
                if state is not None:
                    state.keep(keep)
    return ContourBatch(
        out_angle,
        out_position,
        out_true_angle,
        out_true_offset,
        out_taps,
        out_capped,
        out_pose,
        out_alpha,
        out_delta,
    )
