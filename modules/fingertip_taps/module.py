"""Fingertip taps: the taps of a finger assembly's fingertips, one tactile sensor each, joined tap by tap.

Every tap of the robot presses all the fingertips at once, and each tactile sensor instance publishes its
own fingertip's :class:`Tap` with the command id of that tap. Its inputs ``fingertip_0`` (the reference
fingertip) to ``fingertip_4`` are connected by the application to the sensors' taps, from ``fingertip_0``
on without gaps; those left unconnected (``null``, the default) are not waited for. It waits until every
connected input has delivered the tap of one command id, then publishes one
:class:`Tap` whose taxels are the fingertips' stacked in that order (N x 12 rows): the input of active
perception with ``fingertips`` set (:class:`perception.fusion.FusedPerceiver`). The pose is the reference
fingertip's; ``contact`` is any fingertip's; ``max_pressure`` the largest.

A set still incomplete ``wait_s`` after its first tap arrived is dropped and counted (``incomplete``): a
fingertip whose sensor stopped cannot stall perception for ever, and a partial set would be perceived as
if the missing fingertip had read nothing. A tap whose shape differs from the first fingertip's is counted
as ``malformed``, logged, and its set dropped.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from modules.messages import Tap
from tactile_mw.errors import ModuleError
from tactile_mw.module import Input, Module, ModuleConfig, Output
from tactile_mw.ports import COMMAND, Fifo

log = logging.getLogger("modules.fingertip_taps")


FINGERTIP_INPUTS = ("fingertip_0", "fingertip_1", "fingertip_2", "fingertip_3", "fingertip_4")


class FingertipTapsConfig(ModuleConfig):
    period_s: float | None = 0.1
    wait_s: float = Field(
        default=2.0, gt=0, description="how long a set of taps waits for its last fingertip"
    )


class FingertipTaps(Module[FingertipTapsConfig]):
    """Joins one tap per fingertip (same command id) into a stacked tap."""

    config_model = FingertipTapsConfig
    default_name = "fingertip_taps"

    default_connections: ClassVar[dict[str, str | None]] = dict.fromkeys(FINGERTIP_INPUTS)
    fingertip_0 = Input(Tap, buffering=Fifo(64), handler="on_fingertip_0")
    fingertip_1 = Input(Tap, buffering=Fifo(64), handler="on_fingertip_1")
    fingertip_2 = Input(Tap, buffering=Fifo(64), handler="on_fingertip_2")
    fingertip_3 = Input(Tap, buffering=Fifo(64), handler="on_fingertip_3")
    fingertip_4 = Input(Tap, buffering=Fifo(64), handler="on_fingertip_4")
    taps = Output(Tap, "taps", qos=COMMAND)

    def on_start(self) -> None:
        # command id -> (arrival of its first tap, the fingertips' taps so far by input index)
        self.pending: OrderedDict[int, tuple[float, dict[int, Tap]]] = OrderedDict()
        self.counts = {"joined": 0, "incomplete": 0, "malformed": 0}
        connected = [self.connection(name) for name in FINGERTIP_INPUTS]
        self.sources = [port for port in connected if port is not None]
        if not self.sources or connected[: len(self.sources)] != self.sources:
            raise ModuleError(
                f"{self.name}: connect inputs fingertip_0 .. fingertip_{len(FINGERTIP_INPUTS) - 1} from "
                f"fingertip_0 on, without gaps (got {dict(zip(FINGERTIP_INPUTS, connected, strict=True))})"
            )
        if len(set(self.sources)) != len(self.sources):
            raise ModuleError(f"{self.name}: each fingertip needs its own tap port, got {self.sources}")

    def on_fingertip_0(self, tap: Tap) -> None:
        self.on_fingertip_tap(0, tap)

    def on_fingertip_1(self, tap: Tap) -> None:
        self.on_fingertip_tap(1, tap)

    def on_fingertip_2(self, tap: Tap) -> None:
        self.on_fingertip_tap(2, tap)

    def on_fingertip_3(self, tap: Tap) -> None:
        self.on_fingertip_tap(3, tap)

    def on_fingertip_4(self, tap: Tap) -> None:
        self.on_fingertip_tap(4, tap)

    def on_fingertip_tap(self, index: int, tap: Tap) -> None:
        _, taps = self.pending.setdefault(tap.command_id, (time.monotonic(), {}))
        taps[index] = tap
        if len(taps) < len(self.sources):
            return
        del self.pending[tap.command_id]
        ordered = [taps[i] for i in range(len(self.sources))]
        shape = ordered[0].taxels.shape
        odd = [self.sources[i] for i, t in enumerate(ordered) if t.taxels.shape != shape]
        if odd:
            self.counts["malformed"] += 1
            log.warning(
                "dropped the taps of command %d: %s differ in shape from %s", tap.command_id, odd, shape
            )
            return
        reference = ordered[0]
        self.counts["joined"] += 1
        self.taps.publish(
            Tap(
                taxels=np.ascontiguousarray(np.vstack([t.taxels for t in ordered])),
                x_mm=reference.x_mm,
                y_mm=reference.y_mm,
                command_id=reference.command_id,
                contact=any(t.contact for t in ordered),
                max_pressure=max(t.max_pressure for t in ordered),
            )
        )

    def update(self) -> None:
        deadline = time.monotonic() - self.config.wait_s
        while self.pending:
            command_id, (arrived, taps) = next(iter(self.pending.items()))
            if arrived > deadline:
                break
            del self.pending[command_id]
            self.counts["incomplete"] += 1
            missing = [port for i, port in enumerate(self.sources) if i not in taps]
            log.warning(
                "dropped the taps of command %d: nothing from %s in %.1f s",
                command_id,
                missing,
                self.config.wait_s,
            )

    def status(self) -> dict[str, Any]:
        return {**self.counts, "waiting": len(self.pending)}
