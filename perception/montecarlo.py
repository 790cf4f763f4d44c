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
    out = Trajectories(
        belief=np.full((n_trials, max_taps), np.nan),
        angle_index=np.full((n_trials, max_taps), -1, dtype=np.int64),
        position_index=np.full((n_trials, max_taps), -1, dtype=np.int64),
        true_position=np.full((n_trials, max_taps), -1, dtype=np.int64),
        true_angle=start_angle.copy(),
        last_tap=np.full(n_trials, max_taps - 1, dtype=np.int64),
    )
    chunk = _TrajectoryChunk(
        model, table, test, uniforms, mode, target_position_mm, decide_on, stop_threshold, policy, out
    )
    for start in range(0, n_trials, CHUNK):
        trial = np.arange(start, min(start + CHUNK, n_trials))
        chunk.run(trial, start_angle[trial], start_position[trial].copy())
        if progress is not None:
            progress(trial.size)
    return out


class _TrajectoryChunk:
    """:func:`simulate_trajectories` for one chunk of trials, recording into its :class:`Trajectories`."""

    def __init__(
        self,
        model: MeasurementModel,
        table: npt.NDArray[np.float32],
        test: TactileDataset,
        uniforms: FloatArray,
        mode: Mode,
        target_position_mm: float,
        decide_on: bayes.DecisionVariable,
        stop_threshold: float,
        policy: InformationGainPolicy | None,
        out: Trajectories,
    ) -> None:
        self.model, self.table, self.test, self.uniforms = model, table, test, uniforms
        self.mode, self.target_position_mm, self.decide_on = mode, target_position_mm, decide_on
        self.stop_threshold, self.policy, self.out = stop_threshold, policy, out
        self.source = DatasetTapSource(test)
        self.flat = initial_log_belief(model)

    def run(self, trial: IntArray, angle: IntArray, position: IntArray) -> None:
        """Live trials are kept in compact arrays; a trial that stops is dropped from them."""
        n_angles, n_positions = self.model.class_shape
        tpp = self.test.taps_per_position
        max_taps = self.uniforms.shape[1]
        out = self.out
        log_belief = np.repeat(self.flat, trial.size, axis=0)
        for tap in range(max_taps):
            choice = self.source.choose(self.uniforms[trial, tap])
            log_lik = self.table[angle, position * tpp + choice].reshape(-1, n_angles, n_positions)
            log_belief, weights, total = bayes.update(log_belief, log_lik)
            angle_marginal, position_marginal = bayes.marginals(weights, total)
            _, a_map, p_map, confidence = bayes.decide(angle_marginal, position_marginal, 1.0, self.decide_on)
            out.belief[trial, tap] = confidence
            out.angle_index[trial, tap] = a_map
            out.position_index[trial, tap] = p_map
            out.true_position[trial, tap] = position
            stop = confidence > self.stop_threshold
            if stop.any():
                out.last_tap[trial[stop]] = tap
                keep = ~stop
                trial, angle, position = trial[keep], angle[keep], position[keep]
                log_belief, weights, total, p_map = log_belief[keep], weights[keep], total[keep], p_map[keep]
                if trial.size == 0:
                    return
            if self.mode == "active" and tap < max_taps - 1:
                log_belief = self._reposition(log_belief, weights, total, p_map, position)

    def _reposition(
        self,
        log_belief: FloatArray,
        weights: FloatArray,
        total: FloatArray,
        p_map: IntArray,
        position: IntArray,
    ) -> FloatArray:
        """Active trials move to the fixation class (eq. 3.12), or where the policy chooses; ``position``
        (the true classes) moves in place, the moved beliefs are returned."""
        width = self.model.position_width_mm
        if self.policy is None:
            move = self.target_position_mm - self.model.position_centres_mm[p_map]
        else:
            move = self.policy.moves(log_belief, weights, total, p_map)
        moving = move != 0.0
        if not moving.any():
            return log_belief
        shift = bayes.whole_shift(move[moving] / width)
        if moving.all():
            log_belief = bayes.move_belief(log_belief, shift, weights)
        else:
            log_belief[moving] = bayes.move_belief(log_belief[moving], shift, weights[moving])
        step = np.rint(move[moving] / width).astype(np.int64)
        position[moving] = np.clip(position[moving] + step, 0, self.model.n_positions - 1)
        return log_belief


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

    @classmethod
    def empty(cls, n_runs: int, n_steps: int, with_strategies: bool) -> ContourBatch:
        """Zeroed arrays for :func:`simulate_contours` to fill in place."""
        shape = (n_runs, n_steps)
        return cls(
            np.zeros(shape, dtype=np.int64),
            np.zeros(shape, dtype=np.int64),
            np.zeros(shape),
            np.zeros(shape),
            np.zeros(shape, dtype=np.int64),
            np.zeros(shape, dtype=bool),
            np.zeros((*shape, 2)),
            np.zeros(shape) if with_strategies else None,
            np.zeros(shape, dtype=np.int64) if with_strategies else None,
        )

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
    if strategies is not None and strategies.size != n_runs:
        raise ConfigError("strategies: need one strategy per run")
    simulation = _ContourSimulation(
        model,
        table,
        test,
        worlds,
        _points(start_poses),
        uniforms=uniforms,
        rows_of=rows_of,
        thresholds=np.asarray(thresholds, dtype=np.float64),
        active=np.asarray(active, dtype=bool),
        n_steps=n_steps,
        step_mm=step_mm,
        target_position_mm=target_position_mm,
        max_taps=max_taps,
        strategies=strategies,
    )
    simulation.begin(min(batch_size, n_runs))
    while simulation.run.size:
        simulation.advance(progress)
    return simulation.out


@dataclass
class _TapResult:
    """One tap of every slot of the batch: the truth, the working belief and the decision."""

    true_angle: FloatArray
    true_offset: FloatArray
    weights: FloatArray
    total: FloatArray
    angle_marginal: FloatArray
    crossed: BoolArray
    angle_index: IntArray
    position_index: IntArray
    confidence: FloatArray


class _ContourSimulation:
    """The batch of :func:`simulate_contours`: slots of runs advancing together, refilled as runs end.

    ``run[i]`` is the run in slot i; each slot holds its pose, log belief, step and tap counts.
    """

    def __init__(
        self,
        model: MeasurementModel,
        table: npt.NDArray[np.float32],
        test: TactileDataset,
        worlds: LineBundle | SharedWorld,
        starts: FloatArray,
        *,
        uniforms: FloatArray,
        rows_of: IntArray,
        thresholds: FloatArray,
        active: BoolArray,
        n_steps: int,
        step_mm: float,
        target_position_mm: float,
        max_taps: int,
        strategies: RunStrategies | None,
    ) -> None:
        self.model, self.table, self.test, self.worlds, self.starts = model, table, test, worlds, starts
        self.uniforms, self.rows_of, self.thresholds, self.active = uniforms, rows_of, thresholds, active
        self.n_steps, self.step_mm, self.max_taps = n_steps, step_mm, max_taps
        self.target_position_mm = target_position_mm
        self.strategies = strategies
        self.source = DatasetTapSource(test)
        self.flat = initial_log_belief(model)
        self.out = ContourBatch.empty(starts.shape[0], n_steps, strategies is not None)
        self.state: StrategyBatch | None = None

    def begin(self, size: int) -> None:
        """Fill the first ``size`` slots with the first runs."""
        self.run = np.arange(size)
        self.pending = size
        self.pose = self.starts[self.run].copy()
        self.log_belief = np.repeat(self.flat, size, axis=0)
        self.step = np.zeros(size, dtype=np.int64)
        self.taps_in_step = np.zeros(size, dtype=np.int64)
        self.taps_in_run = np.zeros(size, dtype=np.int64)
        if self.strategies is not None:
            self.state = StrategyBatch(self.model, size)
            self.state.assign(np.arange(size), self.strategies, self.run)

    def advance(self, progress: Callable[[int], None] | None) -> None:
        """One tap in every slot: decide, record the steps that decided, reposition the others."""
        tap = self._tap()
        self.taps_in_step += 1
        self.taps_in_run += 1
        finished = tap.crossed | (self.taps_in_step >= self.max_taps)
        if finished.any():
            self._finish_steps(finished, tap)
        self._reposition(self.active[self.run] & ~finished, tap)
        over = np.flatnonzero(self.step >= self.n_steps)
        if over.size:
            if progress is not None:
                progress(int(over.size))
            self._release(over)

    def _tap(self) -> _TapResult:
        n_angles, n_positions = self.model.class_shape
        run, state = self.run, self.state
        true_angle, true_offset = self.worlds.true_edges(self.pose, run)
        angle_index, position_index = self.source.locate(true_angle, true_offset)
        choice = self.source.choose(self.uniforms[self.rows_of[run], self.taps_in_run])
        rows = angle_index, position_index * self.test.taps_per_position + choice
        log_lik = self.table[rows].reshape(-1, n_angles, n_positions)
        self.log_belief, weights, total = bayes.update(self.log_belief, log_lik)
        if state is not None:
            shadowed = np.flatnonzero(state.needs_evidence(np.arange(run.size)))
            if shadowed.size:
                state.update_evidence(shadowed, log_lik[shadowed])
        angle_marginal, position_marginal = bayes.marginals(weights, total)
        crossed, a_map, p_map, confidence = bayes.decide(
            angle_marginal, position_marginal, self.thresholds[run]
        )
        return _TapResult(
            true_angle, true_offset, weights, total, angle_marginal, crossed, a_map, p_map, confidence
        )

    def _finish_steps(self, finished: BoolArray, tap: _TapResult) -> None:
        """Record the steps that decided, move along the perceived edge, start the next step (flat prior,
        or the strategy's weighted prior)."""
        out, state = self.out, self.state
        done, k = self.run[finished], self.step[finished]
        slots = np.flatnonzero(finished)
        decided_angle, decided_position = tap.angle_index[finished], tap.position_index[finished]
        if state is not None and out.alpha is not None and out.delta_classes is not None:
            decided_angle, decided_position, _ = state.finish(
                slots,
                self.log_belief[finished],
                tap.total[finished],
                tap.angle_marginal[finished],
                decided_angle,
                decided_position,
                tap.confidence[finished],
            )
            out.alpha[done, k] = state.alpha_of(slots)
            out.delta_classes[done, k] = state.delta_of(slots)
        out.angle_index[done, k] = decided_angle
        out.position_index[done, k] = decided_position
        out.true_angle_deg[done, k] = tap.true_angle[finished]
        out.true_offset_mm[done, k] = tap.true_offset[finished]
        out.taps[done, k] = self.taps_in_step[finished]
        out.capped[done, k] = ~tap.crossed[finished]
        out.decision_pose[done, k] = self.pose[finished]
        direction = self.model.angles_deg[decided_angle] + 90.0
        landing = None
        if self.worlds.draws_landing:
            # The landing offset takes the run's next variate, as the stepwise follower's rng.random().
            landing = self.uniforms[self.rows_of[done], self.taps_in_run[finished]]
            self.taps_in_run[finished] += 1
        distance = np.full(done.size, self.step_mm)
        self.pose[finished] = self.worlds.advance(self.pose[finished], done, distance, direction, landing)
        self.log_belief[finished] = self.flat
        if state is not None:
            weighted, priors = state.weighted_priors(slots)
            if weighted.any():
                self.log_belief[slots[weighted]] = bayes.normalise(priors)
        self.taps_in_step[finished] = 0
        self.step[finished] += 1

    def _reposition(self, perceiving_active: BoolArray, tap: _TapResult) -> None:
        """Steps still perceiving: active ones reposition along the perceived edge normal (eq. 3.12)."""
        centres = self.model.position_centres_mm
        move = np.where(perceiving_active, self.target_position_mm - centres[tap.position_index], 0.0)
        moving = move != 0.0
        if not moving.any():
            return
        shift = bayes.whole_shift(move[moving] / self.model.position_width_mm)
        self.log_belief[moving] = bayes.move_belief(self.log_belief[moving], shift, tap.weights[moving])
        if self.state is not None:
            movers = np.flatnonzero(moving)
            shadowed_movers = self.state.needs_evidence(movers)
            if shadowed_movers.any():
                self.state.move_evidence(movers[shadowed_movers], shift[shadowed_movers])
        direction = self.model.angles_deg[tap.angle_index[moving]]
        self.pose[moving] = self.worlds.move(self.pose[moving], self.run[moving], move[moving], direction)

    def _release(self, over: IntArray) -> None:
        """Runs done with all their steps give their slots to pending runs, or the batch shrinks."""
        n_runs = self.starts.shape[0]
        fresh = np.arange(self.pending, min(self.pending + over.size, n_runs))
        self.pending += fresh.size
        refill, drop = over[: fresh.size], over[fresh.size :]
        self.run[refill] = fresh
        self.pose[refill] = self.starts[fresh]
        self.log_belief[refill] = self.flat
        self.step[refill] = 0
        self.taps_in_step[refill] = 0
        self.taps_in_run[refill] = 0
        if self.state is not None and self.strategies is not None:
            self.state.assign(refill, self.strategies, fresh)
        if drop.size:
            keep = np.ones(self.run.size, dtype=bool)
            keep[drop] = False
            self.run, self.pose, self.log_belief = self.run[keep], self.pose[keep], self.log_belief[keep]
            self.step, self.taps_in_step = self.step[keep], self.taps_in_step[keep]
            self.taps_in_run = self.taps_in_run[keep]
            if self.state is not None:
                self.state.keep(keep)
