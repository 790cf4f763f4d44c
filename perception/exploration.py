"""Stepwise perception and exploration: one trial, one tap at a time (thesis Fig. 3.11/3.13, Algorithms 1-2).

These loops are the reference behaviour the live modules reproduce over the network and the vectorised
Monte Carlo engine (:mod:`perception.montecarlo`) must agree with. Every random draw comes from the
Generator passed in, in this order within each tap: the tap source's draws (one ``rng.random()`` for a
dataset source), nothing else. Start poses and start classes are arguments, drawn by the caller.

What a **reaction time** counts: the taps of one perception, from the first after a reset to the one whose
belief crosses the threshold, repositioning moves not counted. A perception that reaches ``max_taps``
without crossing decides there by MAP (the thesis gives no cap; theta = 1 could otherwise never end, and on
the flat or in the air, where the angle is not observable, high thresholds are rarely reached); its
reaction time is ``max_taps`` (20 by default, twice the slowest reaction time the thesis reports)
and it is flagged ``capped``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from perception.bayes import Decision, Perceiver
from perception.dataset import TactileDataset
from perception.episode import DEFAULT_MAX_TAPS, PerceptionEpisode, PerceptionSettings, fixation_target_mm
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.policies import circular_error_deg
from perception.strategies import Strategy, StrategyConfig
from perception.world import DatasetTapSource, TapSource, World
from tactile_mw.errors import ConfigError, DataError

FloatArray = npt.NDArray[np.float64]
__all__ = [
    "DEFAULT_MAX_TAPS",
    "ContourFollower",
    "ContourStep",
    "DatasetTrial",
    "PerceptionSettings",
    "TapEvent",
    "WorldPerception",
    "check_same_classes",
    "discrimination_trial",
    "fixation_target_mm",
    "perceive_episode",
    "perceive_in_world",
    "score",
]


def check_same_classes(model: MeasurementModel, test: TactileDataset) -> None:
    """Offline discrimination scores decisions against the test set's classes: the grids must match."""
    if test.angles_deg.shape != model.angles_deg.shape or not np.allclose(test.angles_deg, model.angles_deg):
        raise DataError("angles_deg: the test set's angle classes differ from the training set's")
    centres = test.position_centres_mm
    if centres.shape != model.position_centres_mm.shape or not np.allclose(
        centres, model.position_centres_mm
    ):
        raise DataError("offsets_mm: the test set's position classes differ from the training set's")


# --- perception over the classes of a test set (thesis chapter 3, Algorithm 1) ------------------------------
@dataclass(frozen=True)
class DatasetTrial:
    """One trial of offline discrimination: the decision, where the fingertip truly was, and its path."""

    decision: Decision
    capped: bool
    true_angle_index: int
    true_position_index: int
    """True position class when the decision was made (active trials move)."""
    positions: tuple[int, ...]
    """True position class at each tap."""
    angle_error_deg: float
    position_error_mm: float


def discrimination_trial(
    perceiver: Perceiver,
    test: TactileDataset,
    start_angle_index: int,
    start_position_index: int,
    *,
    rng: np.random.Generator,
    settings: PerceptionSettings,
    policy: InformationGainPolicy | None = None,
) -> DatasetTrial:
    """One Monte Carlo trial of section 3.5 (or Algorithm 1 with ``decide_on='position'``).

    The fingertip starts at a test class; each tap is one of that class's taps (one ``rng.random()``);
    active repositioning moves it across position classes without changing the angle, clamped to the range:
    to the fixation class (eq. 3.12), or where the information-gain ``policy`` chooses.
    """
    episode = PerceptionEpisode(perceiver.model, settings, policy=policy, perceiver=perceiver)
    source = DatasetTapSource(test)
    tpp = test.taps_per_position
    width = perceiver.model.position_width_mm
    angle_index, position = start_angle_index, start_position_index
    positions = []
    episode.begin()
    while True:
        positions.append(position)
        choice = int(source.choose(rng.random()))
        outcome = episode.tap(test.taps[angle_index, position * tpp + choice])
        if outcome.decided:
            break
        if outcome.move_mm != 0.0:
            position = int(np.clip(position + round(outcome.move_mm / width), 0, test.n_positions - 1))
    decision, capped = outcome.decision, outcome.capped
    true_angle = float(test.angles_deg[angle_index])
    return DatasetTrial(
        decision=decision,
        capped=capped,
        true_angle_index=angle_index,
        true_position_index=position,
        positions=tuple(positions),
        angle_error_deg=float(circular_error_deg(decision.angle_deg, true_angle)),
        position_error_mm=abs(decision.position_mm - float(test.position_centres_mm[position])),
    )


# --- perception in a geometric world (thesis chapter 4) -----------------------------------------------------
@dataclass(frozen=True)
class TapEvent:
    """One tap of a perception in the world."""

    pose: tuple[float, float]
    true_angle_deg: float
    true_offset_mm: float
    decision: Decision
    move_mm: float
    """Repositioning along the perceived edge normal after this tap (0 when it decided)."""


@dataclass(frozen=True)
class WorldPerception:
    """A finished perception in the world: the decision and the taps that led to it."""

    decision: Decision
    capped: bool
    taps: tuple[TapEvent, ...]

    @property
    def pose(self) -> FloatArray:
        return np.asarray(self.taps[-1].pose)

    @property
    def true_angle_deg(self) -> float:
        return self.taps[-1].true_angle_deg

    @property
    def true_offset_mm(self) -> float:
        return self.taps[-1].true_offset_mm


def perceive_in_world(
    perceiver: Perceiver,
    world: World,
    source: TapSource,
    pose: npt.ArrayLike,
    *,
    rng: np.random.Generator,
    settings: PerceptionSettings,
    prior: npt.ArrayLike | None = None,
    strategy: Strategy | None = None,
    policy: InformationGainPolicy | None = None,
) -> WorldPerception:
    """Tap, update, decide, and (active) reposition along the perceived edge normal until a decision.

    Active repositioning goes to the fixation class (eq. 3.12), or where the information-gain ``policy``
    chooses.

    With a ``strategy`` (chapters 5-6) the perception starts from :meth:`Strategy.start_step` instead of a
    reset to ``prior``, and the decision returned is the one :meth:`Strategy.finish_step` makes of the
    deciding tap's (SMC2's weighted posterior); the last :class:`TapEvent` keeps the perceiver's own.
    """
    episode = PerceptionEpisode(
        perceiver.model, settings, strategy=strategy, policy=policy, perceiver=perceiver
    )
    return perceive_episode(episode, world, source, pose, rng=rng, prior=prior)


def perceive_episode(
    episode: PerceptionEpisode,
    world: World,
    source: TapSource,
    pose: npt.ArrayLike,
    *,
    rng: np.random.Generator,
    prior: npt.ArrayLike | None = None,
) -> WorldPerception:
    """:func:`perceive_in_world` with an episode that already holds the perceiver, strategy and policy."""
    episode.begin(prior)
    current = np.asarray(pose, dtype=np.float64)
    events = []
    while True:
        angle, offset = world.true_edge(current)
        outcome = episode.tap(source.tap(angle, offset, rng))
        pose_now = (float(current[0]), float(current[1]))
        events.append(TapEvent(pose_now, angle, offset, outcome.perceived, outcome.move_mm))
        if outcome.decided:
            return WorldPerception(outcome.decision, outcome.capped, tuple(events))
        if outcome.move_mm != 0.0:
            current = world.move(current, outcome.move_mm, outcome.perceived.angle_deg)[0]


@dataclass(frozen=True)
class ContourStep:
    """One exploration step of Algorithm 2 and how good its decision was."""

    perception: WorldPerception
    angle_error_deg: float
    position_error_mm: float
    """Between the decided position class and the class of the true offset."""
    offset_error_mm: float
    """Between the decided class centre and the true offset itself."""


def score(model: MeasurementModel, perception: WorldPerception) -> ContourStep:
    decision = perception.decision
    centres = model.position_centres_mm
    true_class = int(np.argmin(np.abs(centres - perception.true_offset_mm)))
    return ContourStep(
        perception=perception,
        angle_error_deg=float(circular_error_deg(decision.angle_deg, perception.true_angle_deg)),
        position_error_mm=abs(decision.position_mm - float(centres[true_class])),
        offset_error_mm=abs(decision.position_mm - perception.true_offset_mm),
    )


class ContourFollower:
    """The exploration controller of Algorithm 2: perceive, decide, move along the edge.

    Each :meth:`step` perceives from a flat prior (chapter 4), or as the ``strategy`` says (chapters 5-6:
    a :class:`perception.strategies.StrategyConfig`, default none), then moves ``step_mm`` in the direction
    of the decided angle + 90 degrees.
    """

    def __init__(
        self,
        model: MeasurementModel,
        world: World,
        source: TapSource,
        settings: PerceptionSettings,
        step_mm: float,
        strategy: StrategyConfig | None = None,
        policy: InformationGainPolicy | None = None,
    ) -> None:
        if not step_mm > 0.0:
            raise ConfigError(f"step_mm: must be positive, got {step_mm}")
        self.model = model
        self.world = world
        self.source = source
        self.settings = settings
        self.step_mm = float(step_mm)
        self.episode = PerceptionEpisode(
            model, settings, strategy=strategy or StrategyConfig(), policy=policy
        )

    @property
    def perceiver(self) -> Perceiver:
        return self.episode.perceiver

    @property
    def strategy(self) -> Strategy:
        if self.episode.strategy is None:  # the constructor always gives one
            raise RuntimeError("ContourFollower: no strategy")
        return self.episode.strategy

    def step(self, pose: npt.ArrayLike, rng: np.random.Generator) -> tuple[ContourStep, FloatArray]:
        """One exploration step from ``pose``: returns its outcome and the next step's start pose."""
        perception = perceive_episode(self.episode, self.world, self.source, pose, rng=rng)
        # A world whose moves land at random offsets draws after the step's taps, as the engine does.
        landing = np.array([rng.random()]) if self.world.draws_landing else None
        direction = perception.decision.angle_deg + 90.0
        next_pose = self.world.advance(perception.pose, self.step_mm, direction, landing)[0]
        return score(self.model, perception), next_pose

    def run(self, start_pose: npt.ArrayLike, n_steps: int, rng: np.random.Generator) -> list[ContourStep]:
        """``n_steps`` exploration steps from ``start_pose``, a new exploration (the strategy restarts)."""
        self.strategy.restart()
        pose = np.asarray(start_pose, dtype=np.float64)
        steps = []
        for _ in range(n_steps):
            outcome, pose = self.step(pose, rng)
            steps.append(outcome)
        return steps
