"""Two small modules that ship with the middleware, for the README's tour and the tests.

- ``ticker`` publishes a :class:`Tick` every period on ``/<name>/ticks``;
- ``relay`` republishes every tick its ``ticks_in`` reads (by default ``ticker/ticks``) on
  ``/<name>/ticks``, scaled by ``gain`` (settable at run time).
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import Field

from tactile_mw.messages import Array, Message
from tactile_mw.module import Input, Module, ModuleConfig, Output, rpc_command
from tactile_mw.ports import Fifo


class Tick(Message):
    """A counter and a vector of values: the smallest message with both kinds of field."""

    schema_name = "tmw.Tick"
    count: int
    values: Annotated[np.ndarray, Array("float64", (None,))]
    label: str = ""


class TickerConfig(ModuleConfig):
    period_s: float | None = 0.1
    size: int = Field(default=3, ge=0, description="length of each tick's values")
    limit: int = Field(default=0, ge=0, description="stop after this many ticks (0: never)")
    label: str = ""


class Ticker(Module[TickerConfig]):
    """Publishes a counter every period."""

    config_model = TickerConfig
    default_name = "ticker"
    runtime_params = ("label", "limit")
    ticks = Output(Tick, "ticks")

    def on_start(self) -> None:
        self.count = 0

    def update(self) -> None:
        self.count += 1
        values = np.arange(self.config.size, dtype=np.float64) + self.count
        self.ticks.publish(Tick(count=self.count, values=values, label=self.config.label))
        if self.config.limit and self.count >= self.config.limit:
            self.request_stop(f"published {self.count} ticks")

    def status(self) -> dict[str, Any]:
        return {"count": self.count}

    @rpc_command("reset", "restart the count from zero")
    def reset(self) -> int:
        self.count = 0
        return self.count


class RelayConfig(ModuleConfig):
    gain: float = Field(default=1.0, description="factor applied to every value")


class Relay(Module[RelayConfig]):
    """Scales and republishes ticks."""

    config_model = RelayConfig
    default_name = "relay"
    runtime_params = ("gain",)
    default_connections = {"ticks_in": "ticker/ticks"}
    ticks_in = Input(Tick, buffering=Fifo(64), handler="on_tick")
    ticks_out = Output(Tick, "ticks")

    def on_tick(self, tick: Tick) -> None:
        self.ticks_out.publish(
            Tick(count=tick.count, values=tick.values * self.config.gain, label=tick.label, stamp=tick.stamp)
        )
