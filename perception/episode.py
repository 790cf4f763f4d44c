"""One perception, pushed tap by tap: the single home of the per-tap protocol (thesis Fig. 3.11/3.13).

A :class:`PerceptionEpisode` owns the perceiver, the strategy (chapters 5-6, or none), the repositioning
policy (the fixation point of eq. 3.12, information gain, or none when passive) and the tap cap. The caller
starts a perception with :meth:`PerceptionEpisode.begin`, gives it each tap with
:meth:`PerceptionEpisode.tap` and acts on the :class:`TapOutcome` it returns:

* ``reposition``: move the fingertip by ``move_mm`` along the perceived edge normal, then tap again (the
  belief is already shifted by that move, eq. 3.13's prediction step);
* ``tap_again``: passive perception, tap where you are;
* ``decided``: the perception is over; ``decision`` is what to act on (SMC2 may decide otherwise than the
  perceiver, ``perceived`` is the perceiver's own). Call :meth:`begin` before the next perception's taps.

Within one tap the order is fixed here and nowhere else: update the belief with the tap, read the decision
at the threshold, decide anyway at the tap cap, and otherwise choose the move and shift the belief by it.
The stepwise loops of :mod:`perception.exploration` (the reference the vectorised engines are tested against)
and the live ``active_perception`` module all drive this class. It draws no random numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from perception.bayes import Decision, DecisionVariable, Perceiver, check_threshold
from perception.infogain import InformationGainPolicy
from perception.model import MeasurementModel
from perception.policies import Mode, reposition
from perception.strategies import Strategy, StrategyConfig
from tactile_mw.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
#: Taps after which a perception decides by MAP without crossing: twice the slowest reaction time the
#: thesis reports (theta = 1 could otherwise never end).
DEFAULT_MAX_TAPS = 20

OutcomeKind = Literal["reposition", "tap_again", "decided"]


@dataclass(frozen=True)
class PerceptionSettings:
    """How one perception runs: threshold, passive or active, fixation target, tap cap, decision variable."""

    threshold: float
    mode: Mode = "active"
    target_position_mm: float = 9.4
    max_taps: int = DEFAULT_MAX_TAPS
    decide_on: DecisionVariable = "angle"

    def __post_init__(self) -> None:
        check_threshold(self.threshold)
        if self.mode not in ("passive", "active"):
            raise ConfigError(f"mode: must be 'passive' or 'active', got {self.mode!r}")
        if isinstance(self.max_taps, bool) or not isinstance(self.max_taps, int) or self.max_taps < 1:
            raise ConfigError(f"max_taps: must be a positive integer, got {self.max_taps!r}")
        if self.decide_on not in ("angle", "position"):
            raise ConfigError(f"decide_on: must be 'angle' or 'position', got {self.decide_on!r}")


def fixation_target_mm(model: MeasurementModel, edge_offset_mm: float) -> float:
    """The fixation point: the position class whose centre is nearest the edge-under-the-centre offset
    (9.4 mm, the thesis's 9 mm class, for the default data)."""
    centres = model.position_centres_mm
    return float(centres[int(np.argmin(np.abs(centres - edge_offset_mm)))])


@dataclass(frozen=True)
class TapOutcome:
    """What one tap of a perception asks for next, and the belief it left (before any move's shift)."""

    kind: OutcomeKind
    decision: Decision
    """What to act on: for ``decided`` the strategy's decision (SMC2's weighted posterior), else the
    perceiver's."""
    perceived: Decision
    """The perceiver's own decision at this tap."""
    move_mm: float
    """Repositioning along the perceived edge normal (0 unless ``reposition``; may be 0 then too)."""
    capped: bool
    """Decided at the tap cap without crossing the threshold."""
    angle_marginal: FloatArray
    position_marginal: FloatArray

    @property
    def decided(self) -> bool:
        return self.kind == "decided"

    @property
    def taps(self) -> int:
        return self.perceived.taps


class PerceptionEpisode:
    """The per-tap protocol of one perception: tap, update, decide (or cap), reposition.

    ``strategy`` (a :class:`Strategy` to share, or a :class:`StrategyConfig`) chooses each perception's
    prior and may revise its decision; without one every perception starts from ``prior`` (flat by
    default). ``policy`` replaces active perception's fixation move by information gain.
    """

    def __init__(
        self,
        model: MeasurementModel,
        settings: PerceptionSettings,
        *,
        strategy: Strategy | StrategyConfig | None = None,
        policy: InformationGainPolicy | None = None,
        perceiver: Perceiver | None = None,
    ) -> None:
        self.model = model
        self.settings = settings
        self.perceiver = perceiver or Perceiver(model, decide_on=settings.decide_on)
        if isinstance(strategy, StrategyConfig):
            strategy = Strategy(model, strategy, decide_on=settings.decide_on)
        self.strategy = strategy
        self.policy = policy

    def configure(self, **changes: Any) -> None:
        """Change settings between taps (the live module's runtime parameters), validated."""
        self.settings = replace(self.settings, **changes)

    def begin(self, prior: npt.ArrayLike | None = None) -> None:
        """Start a perception: the strategy's prior (chapters 5-6), else ``prior`` (flat when None)."""
        if self.strategy is None:
            self.perceiver.reset(prior)
        elif prior is not None:
            raise ConfigError("prior: a strategy chooses the prior; give one or the other")
        else:
            self.strategy.start_step(self.perceiver)

    def restart(self) -> None:
        """A new exploration (object): the strategy forgets its experience, and a perception begins."""
        if self.strategy is not None:
            self.strategy.restart()
        self.begin()

    @property
    def taps(self) -> int:
        return self.perceiver.taps

    def tap(self, taxels: npt.ArrayLike) -> TapOutcome:
        """One tap's evidence; returns what to do next."""
        perceiver, settings = self.perceiver, self.settings
        perceiver.update(taxels)
        perceived = perceiver.decision(settings.threshold)
        capped = not perceived.crossed and perceiver.taps >= settings.max_taps
        angle_marginal = np.array(perceiver.angle_marginal, dtype=np.float64)
        position_marginal = np.array(perceiver.position_marginal, dtype=np.float64)
        if perceived.crossed or capped:
            final = perceived if self.strategy is None else self.strategy.finish_step(perceiver, perceived)
            return TapOutcome("decided", final, perceived, 0.0, capped, angle_marginal, position_marginal)
        if settings.mode == "active":
            move = self._active_move(perceived)
            kind: OutcomeKind = "reposition"
        else:
            move = reposition("passive", perceived.position_mm, settings.target_position_mm)
            kind = "tap_again"
        if move != 0.0:
            perceiver.shift_position(move)
        return TapOutcome(kind, perceived, perceived, move, False, angle_marginal, position_marginal)

    def _active_move(self, perceived: Decision) -> float:
        if self.policy is not None:
            return self.policy.move(self.perceiver)
        return reposition("active", perceived.position_mm, self.settings.target_position_mm)
