"""Sensor backends: the simulated fingertip (taps from ``sim_world``) and the replay of a recording."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from modules.backends import BackendParams, SensorBackend
from modules.messages import MotorState, SkinTap
from tactile_mw.errors import ModuleError
from tactile_mw.node import NodeProtocol
from tactile_mw.recording import read_messages
from tactile_mw.rpc import Executor

log = logging.getLogger("modules.tactile_sensor")


class SimSensor(SensorBackend):
    """Taps published by the simulated world, as the iCub skin would deliver them: the module's
    ``world_skin`` input (connected to the world's ``skin`` output) hands each one over."""

    def world_skin(self, tap: SkinTap) -> None:
        self.deliver(tap)


class ReplaySensorParams(BackendParams):
    recording: Path = Field(description="an .mcap recording made by `tmw record` or `tmw launch --record`")
    port: str = Field(default="/sim_world/skin", description="the recorded port holding the taps")
    loop: bool = Field(default=False, description="start again at the first tap when the recording runs out")


class ReplaySensor(SensorBackend):
    """The taps of a recorded run, one each time the robot taps: a recorded experiment fed to a live pipeline.

    Each time motor command reports ``tapped`` for a command (the module's ``motor_state`` input hands the
    state over), the next recorded tap is delivered with that command's id, so the pipeline downstream
    stamps it with the live pose. When the recording runs out the backend logs it and delivers nothing more
    (or starts again with ``loop``); its ``status`` then says ``exhausted`` (a tap was asked for and none
    was left), which the controller takes as the end of the run.
    """

    Params = ReplaySensorParams
    params: ReplaySensorParams

    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        frames = [r.frame for r in read_messages(self.params.recording) if r.port == self.params.port]
        self.taps = [np.ascontiguousarray(f.arrays["taxels"]) for f in frames if "taxels" in f.arrays]
        if not self.taps:
            raise ModuleError(
                f"{self.params.recording} has no taps on {self.params.port}; "
                "pass backend params.port as the recorded skin or taps port"
            )
        self.next_index = 0
        self.asked_beyond_end = False

    def robot_state(self, state: MotorState) -> None:
        if state.status == "tapped":
            self._replay(state.command_id)

    def _replay(self, command_id: int) -> None:
        if self.next_index >= len(self.taps):
            if not self.params.loop:
                if not self.asked_beyond_end:
                    log.warning("replay: all %d recorded taps delivered; no more taps", len(self.taps))
                    self.asked_beyond_end = True
                return
            self.next_index = 0
        tap = self.taps[self.next_index]
        self.next_index += 1
        self.deliver(SkinTap(taxels=tap, command_id=command_id))

    def status(self) -> dict[str, Any]:
        taps = getattr(self, "taps", [])
        return {
            "recorded_taps": len(taps),
            "delivered_taps": min(getattr(self, "next_index", 0), len(taps)),
            "exhausted": getattr(self, "asked_beyond_end", False),
        }
