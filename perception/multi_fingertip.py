"""Several fingertips on the simulated circle: taps to decision and accuracy against the number of fingertips.

The experiment of the thesis's future work ("multiple fingertip sensors ... two fingers for a gripper and
five fingers for a robotic hand"), with the fusion of :mod:`perception.fusion`. A trial is chapter 4's
active perception on contour-following's geometric circle (``World.for_dataset(Circle(R), test)``, taps from
the nearest test class): the reference fingertip starts at a random boundary point and a random offset; each
tap presses every fingertip of the assembly at once; the fused belief decides at the threshold, or the
reference fingertip is repositioned to the fixation class along the perceived normal (eq. 3.12), the
assembly with it.

The assembly. The fingertips sit on the assembly's axis at ``0, -s, +s`` mm (1, 2 or 3 fingertips; ``s`` =
:attr:`FingertipsOptions.spacing_mm`), the reference first (or side by side across the axis, along the
edge, with ``direction="across"``). The robot holds the axis along the edge normal it
last perceived (the direction it repositions along); before the first tap along the true normal at the start
(the start pose is placed along it). Every fingertip's true edge comes from the world's geometry at its own
position, so a misjudged axis costs what it would on a robot. The fusion is told the axis of every tap.

Common random numbers: every layout sees the same start poses and, fingertip by fingertip, the same tap
variates; as in :mod:`perception.montecarlo`, each trial runs once to the highest threshold (or the cap)
and every threshold's decision is read off its first crossing.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict

from perception import bayes
from perception.experiments.context import Context, Progress
from perception.experiments.options import ExperimentOptions, experiment_stream
from perception.fusion import FingertipOffset, Fusion
from perception.montecarlo import initial_log_belief
from perception.policies import circular_error_deg
from perception.world import Circle, DatasetTapSource, World
from tactile_mw.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
#: Trials advanced together.
CHUNK = 256
FINGERTIP_COUNTS = (1, 2, 3)


class FingertipsOptions(BaseModel):
    """The experiment's own parameters (the shared ones come from :class:`ExperimentOptions`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    spacing_mm: float = 2.0
    """Between neighbouring fingertips on the assembly's axis: at the fixation class (9.4 mm) the others
    tap at 7.4 and 11.4 mm, where one tap still errs by only 3-4 degrees (the calibration table)."""
    counts: tuple[int, ...] = FINGERTIP_COUNTS
    curvature: Literal["known", "straight"] = "known"
    """What the fusion assumes of the edge between the fingertips: the circle's curvature (1/R, known in
    simulation, as the relative poses are), or a straight edge (:mod:`perception.fusion`)."""
    direction: Literal["along", "across"] = "along"
    """Where the fingertips sit: on the assembly's axis (across the edge, the default), or side by side
    perpendicular to it (along the edge, as the fingers of a hand laid on it). Across a 20 mm circle's edge
    the neighbours then see the edge turned by about atan(s / R): the fusion's straight-edge model is off by
    that much, which the comparison measures."""


class ThresholdRecord(BaseModel):
    """The decisions of one layout at one threshold (means unless named otherwise)."""

    threshold: float
    angle_error_deg: float
    position_error_mm: float
    reaction_time_taps: float
    angle_error_deg_median: float
    reaction_time_taps_median: float
    capped_fraction: float
    trials: int


class LayoutResult(BaseModel):
    fingertips: int
    offsets_mm: list[float]
    records: list[ThresholdRecord]

    def at(self, threshold: float) -> ThresholdRecord:
        return min(self.records, key=lambda record: abs(record.threshold - threshold))

    @property
    def mean_reaction_time_taps(self) -> float:
        return float(np.mean([record.reaction_time_taps for record in self.records]))


class FingertipsResult(BaseModel):
    """The experiment's result: one :class:`LayoutResult` per number of fingertips."""

    circle_radius_mm: float
    spacing_mm: float
    direction: str
    curvature: str
    trials: int
    layouts: list[LayoutResult]

    def layout(self, fingertips: int) -> LayoutResult:
        for layout in self.layouts:
            if layout.fingertips == fingertips:
                return layout
        raise ConfigError(f"fingertips: no layout with {fingertips} fingertips in this result")

    def ours(self) -> dict[str, Any]:
        """The headline figures: reaction time and angle error at 0.5, 0.9, 0.99 per layout."""
        headline: dict[str, Any] = {}
        for threshold in (0.5, 0.9, 0.99):
            headline[f"reaction_time_taps_at_{threshold:g}"] = {
                f"{layout.fingertips} tips": layout.at(threshold).reaction_time_taps
                for layout in self.layouts
            }
            headline[f"angle_error_deg_at_{threshold:g}"] = {
                f"{layout.fingertips} tips": layout.at(threshold).angle_error_deg for layout in self.layouts
            }
        headline["mean_reaction_time_taps"] = {
            f"{layout.fingertips} tips": layout.mean_reaction_time_taps for layout in self.layouts
        }
        return headline


def mode_name(fingertips: int) -> str:
    return f"{fingertips} fingertip" + ("s" if fingertips > 1 else "")


def layout_offsets(fingertips: int, spacing_mm: float) -> list[float]:
    """The assembly's offsets along its axis: 0, -s, +s, -2s, +2s, ... (the reference first)."""
    if isinstance(fingertips, bool) or not isinstance(fingertips, int) or fingertips < 1:
        raise ConfigError(f"fingertips: must be a positive integer, got {fingertips!r}")
    offsets = [0.0]
    ring = 1
    while len(offsets) < fingertips:
        offsets.append(-ring * spacing_mm)
        if len(offsets) < fingertips:
            offsets.append(ring * spacing_mm)
        ring += 1
    return offsets


def _assembly_poses(
    reference: FloatArray, axis_deg: FloatArray, along_mm: FloatArray, across_mm: FloatArray
) -> FloatArray:
    """(batch, N, 2) fingertip positions: the reference plus each offset in the assembly's frame."""
    theta = np.deg2rad(axis_deg)
    along = np.stack([np.cos(theta), np.sin(theta)], axis=1)[:, None, :]  # (batch, 1, 2)
    across = np.stack([-np.sin(theta), np.cos(theta)], axis=1)[:, None, :]
    return np.asarray(
        reference[:, None, :] + along_mm[None, :, None] * along + across_mm[None, :, None] * across
    )


def _simulate(
    ctx: Context,
    world: World,
    fusion: Fusion,
    starts: FloatArray,
    uniforms: FloatArray,
    stop_threshold: float,
    progress: Progress,
) -> dict[str, FloatArray]:
    """Run every trial to ``stop_threshold`` or the tap cap; per trial and tap: the compared belief, the
    MAP classes and the reference fingertip's true angle and offset (NaN / -1 after the last tap)."""
    model, test = ctx.model, ctx.test
    source = DatasetTapSource(test)
    n_trials, max_taps, _ = uniforms.shape
    n_tips = fusion.n_fingertips
    along = np.array([offset.along_mm for offset in fusion.offsets])
    across = np.array([offset.across_mm for offset in fusion.offsets])
    tpp = test.taps_per_position
    belief = np.full((n_trials, max_taps), np.nan)
    angle_map = np.full((n_trials, max_taps), -1, dtype=np.int64)
    position_map = np.full((n_trials, max_taps), -1, dtype=np.int64)
    true_angle = np.full((n_trials, max_taps), np.nan)
    true_offset = np.full((n_trials, max_taps), np.nan)
    flat = initial_log_belief(model)
    for start in range(0, n_trials, CHUNK):
        trial = np.arange(start, min(start + CHUNK, n_trials))
        reference = starts[trial].copy()
        axis, _ = world.true_edges(reference)
        log_belief = np.repeat(flat, trial.size, axis=0)
        for tap in range(max_taps):
            poses = _assembly_poses(reference, axis, along, across).reshape(-1, 2)
            angles, offsets = world.true_edges(poses)
            angle_index, position_index = source.locate(angles, offsets)
            choice = source.choose(uniforms[trial, tap, :n_tips].ravel())
            rows = ctx.table[angle_index, position_index * tpp + choice]
            lls = rows.reshape(trial.size, n_tips, *model.class_shape)
            fused = fusion.fuse(lls, axis).astype(bayes.DTYPE)
            log_belief, weights, total = bayes.update(log_belief, fused)
            angle_marginal, position_marginal = bayes.marginals(weights, total)
            _, a_map, p_map, confidence = bayes.decide(angle_marginal, position_marginal, 1.0, "angle")
            belief[trial, tap] = confidence
            angle_map[trial, tap] = a_map
            position_map[trial, tap] = p_map
            true_angle[trial, tap] = angles.reshape(trial.size, n_tips)[:, 0]
            true_offset[trial, tap] = offsets.reshape(trial.size, n_tips)[:, 0]
            keep = ~(confidence > stop_threshold)
            if not keep.all():
                trial, reference, axis = trial[keep], reference[keep], axis[keep]
                log_belief, weights, a_map, p_map = log_belief[keep], weights[keep], a_map[keep], p_map[keep]
                if trial.size == 0:
                    break
            if tap == max_taps - 1:
                break
            reference, axis, log_belief = _reposition(
                ctx, world, reference, axis, log_belief, weights, a_map, p_map
            )
        progress.advance(min(start + CHUNK, n_trials) - start)
    return {
        "belief": belief,
        "angle_map": angle_map,
        "position_map": position_map,
        "true_angle": true_angle,
        "true_offset": true_offset,
    }


def _reposition(
    ctx: Context,
    world: World,
    reference: FloatArray,
    axis: FloatArray,
    log_belief: npt.NDArray[np.floating[Any]],
    weights: npt.NDArray[np.floating[Any]],
    a_map: npt.NDArray[np.int64],
    p_map: npt.NDArray[np.int64],
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.floating[Any]]]:
    """Move each trial's reference fingertip to the fixation class along its perceived normal (eq. 3.12)
    and shift its belief by the move."""
    model = ctx.model
    move = ctx.target_mm - model.position_centres_mm[p_map]
    moving = move != 0.0
    if moving.any():
        direction = model.angles_deg[a_map[moving]]
        reference[moving] = world.move(reference[moving], move[moving], direction)
        axis = axis.copy()
        axis[moving] = direction
        shift = bayes.whole_shift(move[moving] / model.position_width_mm)
        log_belief[moving] = bayes.move_belief(log_belief[moving], shift, weights[moving])
    return reference, axis, log_belief


def _record(ctx: Context, runs: dict[str, FloatArray], threshold: float) -> ThresholdRecord:
    belief = runs["belief"]
    crossed = belief > threshold  # NaN compares False
    any_crossed = crossed.any(axis=1)
    last_tap = np.isfinite(belief).sum(axis=1) - 1
    tap = np.where(any_crossed, crossed.argmax(axis=1), last_tap)
    rows = np.arange(tap.size)
    centres = ctx.model.position_centres_mm
    decided_angle = ctx.model.angles_deg[runs["angle_map"][rows, tap]]
    angle_error = circular_error_deg(decided_angle, runs["true_angle"][rows, tap])
    offset = runs["true_offset"][rows, tap]
    true_class = np.abs(centres[None, :] - offset[:, None]).argmin(axis=1)
    position_error = np.abs(centres[runs["position_map"][rows, tap]] - centres[true_class])
    taps = tap + 1
    return ThresholdRecord(
        threshold=threshold,
        angle_error_deg=float(angle_error.mean()),
        position_error_mm=float(position_error.mean()),
        reaction_time_taps=float(taps.mean()),
        angle_error_deg_median=float(np.median(angle_error)),
        reaction_time_taps_median=float(np.median(taps)),
        capped_fraction=float((~any_crossed).mean()),
        trials=int(tap.size),
    )


class _Silent:
    def start(self, description: str, total: int) -> None:
        return None

    def advance(self, amount: int) -> None:
        return None


def fingertips_experiment(
    ctx: Context,
    options: ExperimentOptions,
    progress: Progress | None = None,
    fingertips: FingertipsOptions | None = None,
) -> FingertipsResult:
    """Active perception on the geometric circle with 1, 2 and 3 fingertips (module docstring)."""
    progress = progress or _Silent()
    fingertips = fingertips or FingertipsOptions()
    world = World.for_dataset(Circle(options.circle_radius_mm), ctx.test)
    rng = np.random.default_rng(experiment_stream(options.seed, "fingertips"))
    most = max(fingertips.counts)
    # Start poses as World.start_pose draws them (a boundary point, then an offset), all at once.
    phase = rng.random(options.trials)
    start_offset = rng.uniform(*world.offset_limits_mm, options.trials)
    uniforms = rng.random((options.trials, options.max_taps, most))
    phi = 2.0 * np.pi * phase
    radial = options.circle_radius_mm + start_offset - world.edge_offset_mm
    starts = np.stack([radial * np.cos(phi), radial * np.sin(phi)], axis=1)
    layouts = []
    for count in fingertips.counts:
        offsets = layout_offsets(count, fingertips.spacing_mm)
        if fingertips.direction == "along":
            placements = [FingertipOffset(along_mm=value) for value in offsets]
        else:
            placements = [FingertipOffset(across_mm=value) for value in offsets]
        curvature = 1.0 / options.circle_radius_mm if fingertips.curvature == "known" else 0.0
        fusion = Fusion(ctx.model, placements, curvature)
        progress.start(f"fingertips: {count}", options.trials)
        runs = _simulate(ctx, world, fusion, starts, uniforms, options.stop_threshold, progress)
        records = [_record(ctx, runs, threshold) for threshold in options.thresholds]
        layouts.append(LayoutResult(fingertips=count, offsets_mm=offsets, records=records))
    return FingertipsResult(
        circle_radius_mm=options.circle_radius_mm,
        spacing_mm=fingertips.spacing_mm,
        direction=fingertips.direction,
        curvature=fingertips.curvature,
        trials=options.trials,
        layouts=layouts,
    )
