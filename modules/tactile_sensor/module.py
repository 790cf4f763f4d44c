"""Tactile sensor: reads taps from its backend, detects contact, fires reflexes, publishes feedback.

For every tap, in this order: if any sample exceeds ``safety_limit`` a :class:`Reflex` goes to motor
command *before anything else* (the fingertip is protected before perception hears of the tap); then the
tap is stamped with the pose it was taken at (from motor command's state for the tap's command) and
``contact`` (``max pressure > contact_threshold``), and published for perception.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np
from pydantic import Field, model_validator

from modules.backends import SensorBackend, SensorBackendConfig
from modules.messages import MotorState, Reflex, SkinTap, Tap
from tactile_mw.module import Input, Module, ModuleConfig, Output
from tactile_mw.ports import COMMAND, SAFETY, Fifo

POSES_KEPT = 64


class TactileSensorConfig(ModuleConfig):
    backend: SensorBackendConfig = Field(default_factory=lambda: SensorBackendConfig(id="sim"))
    contact_threshold: float = Field(
        default=10.0, ge=0, description="pressure above which a tap is a contact"
    )
    safety_limit: float = Field(default=254.0, ge=0, description="pressure that triggers a reflex")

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
        self.counts = {"taps": 0, "contacts": 0, "reflexes": 0}
        self.sensor: SensorBackend = self.config.backend.build()
        self.sensor.bind(self.on_skin_tap)
        self.sensor.open(self.node, self.call_soon)

    def on_stop(self) -> None:
        self.sensor.close()

    def on_motor_state(self, state: MotorState) -> None:
        self.pose = (state.x_mm, state.y_mm)
        if state.status in ("moving", "arrived", "tapped"):
            self.poses[state.command_id] = self.pose
            while len(self.poses) > POSES_KEPT:
                self.poses.popitem(last=False)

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
        x, y = self.poses.get(skin.command_id, self.pose)
        contact = peak > self.config.contact_threshold
        self.counts["taps"] += 1
        self.counts["contacts"] += int(contact)
        self.taps.publish(
            Tap(taxels=taxels, x_mm=x, y_mm=y, command_id=skin.command_id, contact=contact, max_pressure=peak)
        )

    def status(self) -> dict[str, Any]:
        return dict(self.counts)
