"""The messages the sensorimotor modules exchange (thesis Fig. 4.10).

Positions are in millimetres in the plane of the object (the robot's x, y); angles in degrees. An edge
angle is the direction of the edge's outward normal (from the object into the air); the *offset* is the
fingertip's displacement along that normal in the data-collection protocol's frame (0 = full contact on
the flat, increasing toward the air). Every message is a :class:`tactile_mw.messages.Message`, so it travels
in the documented wire format and is validated on arrival (NaN, shape, dtype).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from tactile_mw.messages import Array, Message
from tactile_mw.views import View, heat_map

Taxels = Annotated[np.ndarray, Array("uint8", (None, None))]
Vector = Annotated[np.ndarray, Array("float64", (None,))]


def _fingertip_views() -> list[View]:
    """The tap as an image for Foxglove's Image panel: a row band per taxel, time left to right."""
    return [heat_map("taxels", description="taxels (rows, taxel 0 on top) x samples (left to right), 0-255")]


class SkinTap(Message):
    """One tap as a sensor backend delivers it: taxels x samples, 0 = no contact, higher = more pressure."""

    schema_name = "tactile.SkinTap"
    taxels: Taxels
    command_id: int = Field(default=0, ge=0, description="the motor command whose tap this is, 0 if unknown")
    sample_rate_hz: float = Field(default=50.0, gt=0)

    @classmethod
    def foxglove_views(cls) -> list[View]:
        return _fingertip_views()


class Tap(Message):
    """A tap with the pose it was taken at, after contact detection: sensory feedback for perception."""

    schema_name = "tactile.Tap"
    taxels: Taxels
    x_mm: float
    y_mm: float
    command_id: int = Field(default=0, ge=0)
    contact: bool
    max_pressure: float = Field(ge=0)

    @classmethod
    def foxglove_views(cls) -> list[View]:
        return _fingertip_views()


class Reflex(Message):
    """Dangerous pressure: motor command must withdraw before anything else."""

    schema_name = "tactile.Reflex"
    pressure: float = Field(ge=0)
    taxel: int = Field(ge=0)
    command_id: int = Field(default=0, ge=0)
    reason: str = ""


Purpose = Literal["start", "tap", "reposition", "explore", "withdraw"]


class MoveCommand(Message):
    """Move the fingertip, then tap if asked. ``command_id`` must increase.

    A move is polar: ``distance_mm`` toward ``direction_deg`` (0 = +x, counter-clockwise), the form both
    repositioning (along the edge normal) and exploration (along the edge) take, so the simulated world
    applies exactly the arithmetic of the in-process simulation. With ``to_x_mm``/``to_y_mm`` set, the
    move goes to that position instead.
    """

    schema_name = "motor.Move"
    command_id: int = Field(ge=1)
    distance_mm: float = 0.0
    direction_deg: float = 0.0
    to_x_mm: float | None = None
    to_y_mm: float | None = None
    tap: bool = True
    purpose: Purpose = "tap"
    step: int = Field(default=0, ge=0, description="exploration step this move belongs to")

    @model_validator(mode="after")
    def _target_whole(self) -> MoveCommand:
        if (self.to_x_mm is None) != (self.to_y_mm is None):
            raise ValueError("to_x_mm and to_y_mm go together")
        return self

    @property
    def absolute(self) -> bool:
        return self.to_x_mm is not None


MotorStatus = Literal["moving", "arrived", "tapped", "refused", "stopped", "withdrawn"]


class MotorState(Message):
    """What motor command did: where the fingertip is now and what became of a command."""

    schema_name = "motor.State"
    command_id: int = Field(ge=0)
    status: MotorStatus
    x_mm: float
    y_mm: float
    detail: str = ""


class Belief(Message):
    """Marginal beliefs after a tap (eqs. 3.8-3.9)."""

    schema_name = "perception.Belief"
    step: int = Field(ge=0)
    taps: int = Field(ge=0, description="taps accumulated in this perception")
    angle_marginal: Vector
    position_marginal: Vector


DecisionKind = Literal["decided", "reposition", "tap_again"]


class Decision(Message):
    """What active perception concluded from a tap: a decision, or a request to tap again (moved or not)."""

    schema_name = "perception.Decision"
    step: int = Field(ge=0)
    taps: int = Field(ge=1)
    kind: DecisionKind
    angle_deg: float = Field(description="MAP angle (eq. 3.10)")
    position_mm: float = Field(description="MAP offset along the perceived normal")
    angle_belief: float = Field(ge=0, le=1)
    position_belief: float = Field(ge=0, le=1)
    move_mm: float = Field(default=0.0, description="repositioning along the perceived normal (eq. 3.12)")
    command_id: int = Field(default=0, ge=0, description="the command whose tap this decision answers")


class StepControl(Message):
    """The controller's word after a decision: go on to the next exploration step, or stop."""

    schema_name = "controller.StepControl"
    step: int = Field(ge=0)
    proceed: bool
    reason: str = ""


class WorldState(Message):
    """Ground truth from the simulated world (never used by perception; for results and plots)."""

    schema_name = "world.State"
    command_id: int = Field(default=0, ge=0, description="the command whose tap this state describes")
    x_mm: float
    y_mm: float
    true_angle_deg: float
    true_offset_mm: float
    on_object: bool
    taps: int = Field(ge=0)
    sim_time_s: float = Field(ge=0)


class Clock(Message):
    """Simulated time, published by the world at each tap."""

    schema_name = "world.Clock"
    sim_time_s: float = Field(ge=0)


class RobotRequest(Message):
    """Robot backend ``sim`` to the world: the move of a :class:`MoveCommand`, then a tap if asked."""

    schema_name = "world.RobotRequest"
    distance_mm: float = 0.0
    direction_deg: float = 0.0
    to_x_mm: float | None = None
    to_y_mm: float | None = None
    tap: bool
    command_id: int = Field(ge=0)


class RobotReply(Message):
    schema_name = "world.RobotReply"
    x_mm: float
    y_mm: float
    tapped: bool
