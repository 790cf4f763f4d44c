"""Tactile sensor: reads taps from its backend, detects contact, fires reflexes, publishes feedback.

For every tap, in this order: if any sample exceeds ``safety_limit`` a :class:`Reflex` goes to motor
command *before anything else* (the fingertip is protected before perception hears of the tap); then the
tap is stamped with the pose it was taken at and ``contact`` (``max pressure > contact_threshold``), and
published for perception.

The pose comes from motor command's state for the tap's command, which may arrive after the tap itself
(the robot reports where it ended once the tap is over). A tap waits for it up to ``pose_wait_s``, then
goes out with the last known pose and is counted in ``status`` as ``pose_unknown``.

Layouts. ``fingertip`` (the default): a tap is one fingertip's 12 taxels, published as it came. ``hand``: a
tap is the iCub hand's 192-row skin (``/icub/skin/right_hand`` order, :mod:`modules.hand`); the reflex
watches all of it (palm included), and the tap published for perception holds the rows of ``fingers``
stacked in that order (12 each), what :class:`perception.fusion.FusedPerceiver` reads. A hand tap without
192 rows is counted as ``malformed``, logged, and dropped.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from modules.backends import SensorBackend, SensorBackendConfig
from modules.hand import Finger, stack_fingertips
from modules.messages import MotorState, Reflex, SkinTap, Tap
from tactile_mw.errors import DataError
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

    motor_state = Input(MotorState, "/motor_command/state", buffering=Fifo(256), handler="on_motor_state")
    taps = Output(Tap, "taps", qos=COMMAND)
    reflex = Output(Reflex, "reflex", qos=SAFETY)

    def on_start(self) -> None:
        self.poses: OrderedDict[int, tuple[float, float]] = OrderedDict()
        self.pose = (0.0, 0.0)
        self.waiting: list[tuple[float, SkinTap, float]] = []  # (arrival, tap, peak)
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
            self.poses[state.command_id] = self.pose
            while len(self.poses) > POSES_KEPT:
                self.poses.popitem(last=False)
            self._release(lambda item: self._pose_known(item[1]))

    def _pose_known(self, skin: SkinTap) -> bool:
        return skin.command_id == 0 or skin.command_id in self.poses

    def update(self) -> None:
        deadline = time.monotonic() - self.config.pose_wait_s
        self._release(lambda item: item[0] <= deadline)

    def _release(self, ready: Callable[[tuple[float, SkinTap, float]], bool]) -> None:
        # In arrival order: a tap never overtakes an earlier one.
        while self.waiting and ready(self.waiting[0]):
            _, skin, peak = self.waiting.pop(0)
            self._publish(skin, peak)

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
        if self.waiting or not self._pose_known(skin):
            self.waiting.append((time.monotonic(), skin, peak))
            return
        self._publish(skin, peak)

    def _publish(self, skin: SkinTap, peak: float) -> None:
        taxels = skin.taxels
        pose = self.poses.get(skin.command_id)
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
