"""Sensor backends: the simulated fingertip (taps from ``sim_world``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pydantic import Field

from modules.backends import BackendParams, SensorBackend
from modules.messages import SkinTap
from tactile_mw.ports import Fifo


class SimSensorParams(BackendParams):
    skin_port: str = Field(default="/sim_world/skin", description="where the simulated world publishes taps")


class SimSensor(SensorBackend):
    """Taps published by the simulated world, as the iCub skin would deliver them."""

    Params = SimSensorParams
    params: SimSensorParams

    def open(self, node: Any, call_soon: Callable[[Callable[[], None]], None]) -> None:
        def on_tap(tap: SkinTap) -> None:
            call_soon(lambda: self.deliver(tap))

        # Taps are rare (one per 2 s) and each one matters: keep them all, in order.
        self._sub = node.subscriber(self.params.skin_port, SkinTap, Fifo(64), callback=on_tap)
