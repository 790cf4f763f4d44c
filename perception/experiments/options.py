"""What the experiments share: the thresholds and alphas studied, the options, and the random streams.

Randomness. ``SeedSequence(seed)`` gives each experiment its own stream, keyed by name through
:data:`STREAM_KEYS`: a pinned number per experiment (its child ``spawn_key``), so a stream never depends on
where an experiment sits in the registry or on which others run; running one alone gives the numbers it
gives in ``all``. A new experiment takes the next free key. Within an experiment, named conditions (the
contour objects) are keyed the same way (:data:`CONTOUR_OBJECT_KEYS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from perception.episode import DEFAULT_MAX_TAPS
from perception.strategies import StrategyConfig
from perception.world import LANDINGS, Landing
from tactile_mw.errors import ConfigError

StrategyObject = Literal["class-circle", "circle"]
#: The objects the chapter 5-6 experiments run on (:attr:`ExperimentOptions.strategy_object`).
STRATEGY_OBJECTS: tuple[StrategyObject, ...] = ("class-circle", "circle")

#: The thesis's belief thresholds: 0, 0.05, ..., 0.95 and 0.99.
THRESHOLDS: tuple[float, ...] = (*(round(0.05 * i, 2) for i in range(20)), 0.99)

#: Chapter 5's confidence factors: 0, 0.1, ..., 1.0.
ALPHAS: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(11))

#: Each experiment's stream: ``SeedSequence(seed, spawn_key=(key,))``, the key-th child of
#: ``SeedSequence(seed)``. Pinned: never renumber (the results of a seed would change).
STREAM_KEYS: dict[str, int] = {
    "passive-discrimination": 0,
    "active-discrimination": 1,
    "edge-detection": 2,
    "contour-following": 3,
    "smc1": 4,
    "smc2": 5,
    "adaptive": 6,
    "infogain": 7,
    "fingertips": 100,
}

#: The contour objects' streams within contour-following's (pinned likewise).
CONTOUR_OBJECT_KEYS: dict[str, int] = {"line": 0, "circle": 1, "class-circle": 2}


def experiment_stream(seed: int, experiment: str, *condition: int) -> np.random.SeedSequence:
    """The stream of ``experiment`` (a name of :data:`STREAM_KEYS`), or of one of its conditions."""
    if experiment not in STREAM_KEYS:
        raise ConfigError(f"experiment: no stream key for {experiment!r}; add one to STREAM_KEYS")
    return np.random.SeedSequence(seed, spawn_key=(STREAM_KEYS[experiment], *condition))


@dataclass(frozen=True)
class ExperimentOptions:
    """Options shared by every experiment."""

    trials: int = 10_000
    seed: int = 0
    thresholds: tuple[float, ...] = THRESHOLDS
    max_taps: int = DEFAULT_MAX_TAPS
    low_threshold: float = 0.0
    """The thesis's "low" threshold (chapter 4)."""
    high_threshold: float = 0.99
    """The thesis's "high" threshold: 1 in simulation, 0.9 on the robot; 1 never crosses (eq. 3.10 is
    strict), so the highest studied threshold is used."""
    circle_radius_mm: float = 20.0
    """The simulated circle: the thesis's real objects were 2 and 4 cm discs."""
    contour_steps: int = 72
    """Exploration steps per contour run: one lap of the circle at one angle class (5 degrees) per step."""
    step_mm: float | None = None
    """Exploration step along the edge; None: the arc of one angle class on the circle (1.75 mm)."""
    examples: int = 30
    """Trials drawn in the trajectory figures."""
    strategy_object: StrategyObject = "class-circle"
    """The object of the chapter 5-6 experiments: ``class-circle``, the thesis's circle "constructed with real
    tactile data" (:class:`perception.world.ClassContour`: one angle class per step), or ``circle``, the
    geometric circle of ``contour-following`` (its runs, so alpha 0 is that experiment's active curve)."""
    class_landing: Landing = "random"
    """Where each exploration step on the class-built circle lands: ``random``, a random offset (Algorithm
    2's "initial random location" of every perception), or ``carried``, the previous step's offset moved
    by the exploration move (see :class:`perception.world.ClassContour`)."""
    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    """The chapter 5-6 strategy of ``contour-following`` (both modes, both objects); a known forward model
    without a ``delta`` shifts 0 classes per step on the line and :func:`known_delta_classes` on the circle.
    The ``smc1``, ``smc2`` and ``adaptive`` experiments choose their own."""

    def __post_init__(self) -> None:
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 1:
            raise ConfigError(f"trials: must be a positive integer, got {self.trials!r}")
        if not self.thresholds or any(not 0.0 <= t <= 1.0 for t in self.thresholds):
            raise ConfigError("thresholds: need one or more values in [0, 1]")
        if self.max_taps < 1 or self.contour_steps < 1:
            raise ConfigError("max_taps and contour_steps: must be positive")
        if not self.circle_radius_mm > 0.0:
            raise ConfigError(f"circle_radius_mm: must be positive, got {self.circle_radius_mm}")
        if self.class_landing not in LANDINGS:
            raise ConfigError(f"landing: must be one of {', '.join(LANDINGS)}, got {self.class_landing!r}")
        if self.strategy_object not in STRATEGY_OBJECTS:
            raise ConfigError(
                f"object: must be one of {', '.join(STRATEGY_OBJECTS)}, got {self.strategy_object!r}"
            )

    @property
    def stop_threshold(self) -> float:
        return max(*self.thresholds, self.high_threshold, self.low_threshold)
