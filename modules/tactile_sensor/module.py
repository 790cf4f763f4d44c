"""Tactile sensor: reads taps from its backend, detects contact, fires reflexes, publishes feedback.

For every tap, in this order: if any sample exceeds ``safety_limit`` a :class:`Reflex` goes to motor
command *before anything else* (the fingertip is protected before perception hears of the tap); then the
tap is stamped with the pose it was taken at and ``contact`` (``max pressure > contact_threshold``), and
published for perception.

The pose comes from motor command's state for the tap's command, which may arrive after the tap itself
(the robot reports where it ended once the tap is over). A tap waits for it up to ``pose_wait_s`` (a
:class:`tactile_mw.join.Join`), then goes out with the last known pose and is counted in ``status`` as
``pose_unknown``.

Inputs (connected by the application; defaults for ``tmw run`` alone in ``default_connections``):
``motor_state`` (motor command's state: the poses, and what a backend needs of the robot, e.g. the
replay's "one tap per tap the robot makes") and ``world_skin`` (a simulated world's skin, for the ``sim``
backend; ``null`` on a real fingertip). The module owns the ports; each backend gets what it needs from
it through :meth:`SensorBackend.robot_state` and :meth:`SensorBackend.world_skin`.

Layouts. ``fingertip`` (the default): a tap is one fingertip's 12 taxels, published as it came. ``hand``: a
tap is the iCub hand's 192-row skin (``/icub/skin/right_hand`` order, :mod:`modules.hand`); the reflex
watches all of it (palm included), and the tap published for perception holds the rows of ``fingers``
stacked in that order (12 each), what :class:`perception.fusion.FusedPerceiver` reads. A hand tap without
192 rows is counted as ``malformed``, logged, and dropped.
"""

from __future__ import annotations

import logging
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from modules.backends import SensorBackend, SensorBackendConfig
from modules.hand import Finger, stack_fingertips
from modules.messages import MotorState, Reflex, SkinTap, Tap
from tactile_mw.errors import DataError
from tactile_mw.join import Found, Join
from tactile_mw.module import Input, Module, ModuleConfig, Output
from tactile_mw.ports import COMMAND, SAFETY, Fifo

log = logging.getLogger("modules.tactile_sensor")
POSES_KEPT = 64


class TactileSensorConfig(ModuleConfig):
    period_s: float | None = 0.1
    backend: SensorBackendConfig = Field(default_factory=lambda: SensorBackendConfig(id="sim"))
    contact_threshold: float = Field(
        default=10.0, ge=0, description="pressure above which a tap is a contact"
    )
    safety_limit: float = Field(default=254.0, ge=0, description="pressure that triggers a reflex")
    pose_wait_s: float = Field(default=1.0, ge=0, description="how long a tap waits for its pose")
    layout: Literal["fingertip", "hand"] = Field(
        default="fingertip", description="one fingertip's 12 taxels, or the iCub hand's 192"
    )
    fingers: list[Finger] = Field(
        default_factory=lambda: list[Finger](["index"]),
        min_length=1,
        description="hand layout: the fingertips published for perception, stacked in this order",
    )

    @model_validator(mode="after")
    def _ordered(self) -> TactileSensorConfig:
        if self.safety_limit <= self.contact_threshold:
            raise ValueError("safety_limit must be above contact_threshold")
        return self


class TactileSensor(Module[TactileSensorConfig]):
    """The fingertip: contact detection, reflex, sensory feedback."""

    config_model = TactileSensorConfig
    default_name = "tactile_sensor"
    runtime_params = ("contact_threshold", "safety_limit")

    default_connections = {"motor_state": "motor_command/state", "world_skin": "sim_world/skin"}
    motor_state = Input(MotorState, buffering=Fifo(256), handler="on_motor_state")
    world_skin = Input(SkinTap, buffering=Fifo(64), handler="on_world_skin")
    taps = Output(Tap, "taps", qos=COMMAND)
    reflex = Output(Reflex, "reflex", qos=SAFETY)

    def on_start(self) -> None:
        self.pose = (0.0, 0.0)
        # A tap (with its peak) waits for the pose of its command; id 0 (no command) waits for nothing.
        self.waiting: Join[tuple[SkinTap, float]] = Join(
            needs=("pose",),
            key=lambda item: item[0].command_id or None,
            release=self._publish,
            wait_s=self.config.pose_wait_s,
            keep=POSES_KEPT,
        )
        self.counts = {"taps": 0, "contacts": 0, "reflexes": 0, "pose_unknown": 0}
        if self.config.layout == "hand":
            self.counts["malformed"] = 0
        self.sensor: SensorBackend = self.config.backend.build()
        self.sensor.bind(self.on_skin_tap)
        self.sensor.open(self.node, self.call_soon)

    def on_stop(self) -> None:
        self.sensor.close()

    def on_motor_state(self, state: MotorState) -> None:
        self.pose = (state.x_mm, state.y_mm)
        if state.status in ("arrived", "tapped"):
            self.waiting.offer("pose", state.command_id, self.pose)
        self.sensor.robot_state(state)

    def on_world_skin(self, skin: SkinTap) -> None:
        self.sensor.world_skin(skin)

    def update(self) -> None:
        self.waiting.expire()

    def on_skin_tap(self, skin: SkinTap) -> None:
        taxels = skin.taxels
        peak_index = int(np.argmax(taxels))
        peak = float(taxels.flat[peak_index])
        if peak > self.config.safety_limit:
            self.counts["reflexes"] += 1
            taxel = peak_index // taxels.shape[1]
            self.reflex.publish(
                Reflex(
                    pressure=peak,
                    taxel=taxel,
                    command_id=skin.command_id,
                    reason="pressure over safety limit",
                )
            )
        if self.config.layout == "hand":
            try:
                fingertips = stack_fingertips(taxels, self.config.fingers)
            except DataError as error:
                self.counts["malformed"] += 1
                log.warning("dropped a tap: %s", error)
                return
            skin = skin.model_copy(update={"taxels": fingertips})
        self.waiting.add((skin, peak))

    def _publish(self, item: tuple[SkinTap, float], found: Found) -> None:
        skin, peak = item
        taxels = skin.taxels
        pose = found.get("pose")
        if pose is None:
            self.counts["pose_unknown"] += 1
            pose = self.pose
        x, y = pose
        contact = peak > self.config.contact_threshold
        self.counts["taps"] += 1
        self.counts["contacts"] += int(contact)
        self.taps.publish(
            Tap(taxels=taxels, x_mm=x, y_mm=y, command_id=skin.command_id, contact=contact, max_pressure=peak)
        )

    def status(self) -> dict[str, Any]:
        backend = self.sensor.status()  # a hardware backend's link counters and state, if it has any
        return {**self.counts, "backend": backend} if backend else dict(self.counts)
