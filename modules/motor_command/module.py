"""Motor command: executes movements on the robot backend, safely.

- Reflexes pre-empt everything: a reflex aborts the motion in flight, drops queued commands and lifts the
  fingertip.
- Workspace limits: a move whose target lies outside is refused with a clear state, never executed.
- Commands carry increasing ids; a repeated or older id is ignored, so no command runs twice (e.g. when a
  publisher re-sends after a router restart).
- Watchdog: while a motion is in flight, if no command has arrived for ``watchdog_s``, the robot stops.
- A restarted process keeps the last command id it accepted and the fingertip's pose: one checkpoint as
  each motion starts, with its target, so every id it executed is behind it and a command re-sent across
  the restart is still ignored. The motion in flight at the crash is not resumed: the controller's
  recovery asks for a new one.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from modules.backends import RobotBackend, RobotBackendConfig
from modules.messages import MotorState, MotorStatus, MoveCommand, Reflex, RobotReply, RobotRequest
from tactile_mw.module import Client, Input, Module, ModuleConfig, Output
from tactile_mw.ports import COMMAND, Fifo


class Workspace(BaseModel):
    model_config = ConfigDict(extra="forbid")
    x_min_mm: float = -100.0
    x_max_mm: float = 100.0
    y_min_mm: float = -100.0
    y_max_mm: float = 100.0

    @model_validator(mode="after")
    def _ordered(self) -> Workspace:
        if self.x_min_mm >= self.x_max_mm or self.y_min_mm >= self.y_max_mm:
            raise ValueError("workspace minimums must be below maximums")
        return self

    def contains(self, x: float, y: float) -> bool:
        return self.x_min_mm <= x <= self.x_max_mm and self.y_min_mm <= y <= self.y_max_mm

    def describe(self) -> str:
        return (
            f"x in [{self.x_min_mm:g}, {self.x_max_mm:g}] mm, y in [{self.y_min_mm:g}, {self.y_max_mm:g}] mm"
        )


class MotorCommandConfig(ModuleConfig):
    period_s: float | None = 0.05
    backend: RobotBackendConfig = Field(default_factory=lambda: RobotBackendConfig(id="sim"))
    workspace: Workspace = Field(default_factory=Workspace)
    watchdog_s: float = Field(
        default=5.0, gt=0, description="stop a motion when no command came for this long"
    )
    start_x_mm: float = 0.0
    start_y_mm: float = 0.0


class MotorCommand(Module[MotorCommandConfig]):
    """Moves the fingertip through the robot backend; reflexes first, limits always."""

    config_model = MotorCommandConfig
    default_name = "motor_command"
    runtime_params = ("watchdog_s",)

    #: ``commands`` reads one owner of the motor commands, named by the application: action generation
    #: during an exploration, the controller in a data collection (see docs/operations.md).
    default_connections = {
        "commands": "action_generation/moves",
        "reflexes": "tactile_sensor/reflex",
        "world": "sim_world/robot",
    }
    commands = Input(MoveCommand, buffering=Fifo(256), handler="on_command")
    reflexes = Input(Reflex, buffering=Fifo(64), handler="on_reflex")
    world = Client(RobotRequest, RobotReply, timeout=5.0)
    state = Output(MotorState, "state", qos=COMMAND)

    def on_start(self) -> None:
        self.robot: RobotBackend = self.config.backend.build()
        self.robot.connect_world(self.world)
        self.robot.open(self.node, self.call_soon)
        saved: dict[str, Any] = self.restored_state() or {}
        self.x = float(saved.get("x_mm", self.config.start_x_mm))
        self.y = float(saved.get("y_mm", self.config.start_y_mm))
        self.last_id = int(saved.get("last_id", 0))
        self.queue: deque[MoveCommand] = deque()
        self.in_flight: MoveCommand | None = None
        self.last_command_at = time.monotonic()
        self.counts = {"executed": 0, "refused": 0, "duplicates": 0, "reflexes": 0, "watchdog_stops": 0}

    def on_stop(self) -> None:
        self.robot.stop()
        self.robot.close()

    def on_command(self, cmd: MoveCommand) -> None:
        self.last_command_at = time.monotonic()
        if cmd.command_id <= self.last_id:
            self.counts["duplicates"] += 1
            return
        self.last_id = cmd.command_id
        self.queue.append(cmd)
        self._next()

    def _next(self) -> None:
        # A motion aborted a moment ago may still be winding down; its done() calls _next again.
        while self.in_flight is None and self.queue and not self.robot.busy:
            cmd = self.queue.popleft()
            x, y = self._target(cmd)
            if not self.config.workspace.contains(x, y):
                self.counts["refused"] += 1
                self._publish(
                    cmd.command_id,
                    "refused",
                    f"target ({x:.2f}, {y:.2f}) mm is outside the workspace "
                    f"({self.config.workspace.describe()}); the move was not executed",
                )
                continue
            self.in_flight = cmd
            # Before it starts: a restarted process never executes this id or an older one again.
            self.save_state({"last_id": self.last_id, "x_mm": x, "y_mm": y})
            self._publish(cmd.command_id, "moving")
            self.robot.start_move(cmd, x, y, self._done_from_backend(cmd))

    def _target(self, cmd: MoveCommand) -> tuple[float, float]:
        if cmd.to_x_mm is not None and cmd.to_y_mm is not None:
            return cmd.to_x_mm, cmd.to_y_mm
        theta = math.radians(cmd.direction_deg)
        return self.x + cmd.distance_mm * math.cos(theta), self.y + cmd.distance_mm * math.sin(theta)

    def _done_from_backend(self, cmd: MoveCommand) -> Any:
        def done(x: float, y: float, tapped: bool, problem: str) -> None:
            self.call_soon(lambda: self._finished(cmd, x, y, tapped, problem))

        return done

    def _finished(self, cmd: MoveCommand, x: float, y: float, tapped: bool, problem: str) -> None:
        if self.in_flight is not cmd:  # pre-empted by a reflex or the watchdog, already reported
            # The backend knows where the interrupted motion left the fingertip: adopt it, or the next
            # relative move (and the tactile sensor's pose) would start from the pose before it.
            self.x, self.y = x, y
            self.save_state({"last_id": self.last_id, "x_mm": x, "y_mm": y})
            self._next()
            return
        self.in_flight = None
        self.x, self.y = x, y
        if problem:
            self._publish(cmd.command_id, "stopped", problem)
        else:
            self.counts["executed"] += 1
            self._publish(cmd.command_id, "tapped" if tapped else "arrived")
        self._next()

    def on_reflex(self, reflex: Reflex) -> None:
        self.counts["reflexes"] += 1
        self.robot.withdraw()
        self.queue.clear()
        interrupted = self.in_flight
        self.in_flight = None
        cid = interrupted.command_id if interrupted is not None else reflex.command_id
        self._publish(cid, "withdrawn", f"reflex: pressure {reflex.pressure:g} on taxel {reflex.taxel}")

    def update(self) -> None:
        if self.in_flight is not None and time.monotonic() - self.last_command_at > self.config.watchdog_s:
            self.counts["watchdog_stops"] += 1
            self.robot.stop()
            cmd = self.in_flight
            self.in_flight = None
            self.queue.clear()
            self._publish(cmd.command_id, "stopped", f"watchdog: no command for {self.config.watchdog_s:g} s")

    def _publish(self, command_id: int, status: MotorStatus, detail: str = "") -> None:
        self.state.publish(
            MotorState(command_id=command_id, status=status, x_mm=self.x, y_mm=self.y, detail=detail)
        )

    def status(self) -> dict[str, Any]:
        backend = getattr(self.robot, "status", None)  # a hardware backend's link counters, if it has them
        extra = {"backend": backend()} if callable(backend) else {}
        return {
            "x_mm": self.x,
            "y_mm": self.y,
            "busy": self.in_flight is not None,
            "last_id": self.last_id,
            **self.counts,
            **extra,
        }
