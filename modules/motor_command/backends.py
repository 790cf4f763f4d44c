"""Robot backends for motor command."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from pydantic import Field

from modules.backends import BackendParams, MoveDone, RobotBackend, ThreadedRobot
from modules.messages import MoveCommand, RobotReply, RobotRequest
from tactile_mw.errors import ModuleError, RpcError, RpcNoServer, RpcTimeout
from tactile_mw.node import NodeProtocol
from tactile_mw.rpc import Executor

log = logging.getLogger("modules.motor_command")

WORLD_RETRY_INTERVAL_S = 0.1


class SimRobotParams(BackendParams):
    speed_mm_s: float | None = Field(default=None, gt=0, description="travel speed; None: instantaneous")
    tap_duration_s: float = Field(default=0.0, ge=0, description="time a tap takes (2.0 at real speed)")
    timeout_s: float = Field(default=5.0, gt=0)
    world_retry_s: float = Field(
        default=5.0,
        ge=0,
        description="how long a move waits for a world that is gone (restarting) before it fails",
    )


class SimRobot(ThreadedRobot):
    """The thesis's XY table and z axis, simulated: motions go to a simulated world over RPC, through the
    module's ``world`` client (connected to the world's ``robot`` service by the application).

    Travel and tap times are waited out on the backend's thread with an abortable wait, so a reflex or the
    watchdog can stop a motion in flight, as on the real robot. A world that is briefly gone (restarted
    after a crash) is waited for, up to ``world_retry_s``: the move is asked again until it answers. The
    world executes a repeated command id once, so asking again never taps twice.
    """

    thread_name = "sim-robot"
    Params = SimRobotParams
    params: SimRobotParams

    def __init__(self, params: SimRobotParams) -> None:
        super().__init__(params)
        self._abort = threading.Event()
        self._client: Any = None
        self._x = 0.0
        self._y = 0.0

    def connect_world(self, world: Any) -> None:
        self._client = world

    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        if self._client is None:
            raise ModuleError("the sim robot backend needs the module's world client; none was given")

    def _arm(self) -> None:
        self._abort.clear()

    def _move(self, command: MoveCommand, x_mm: float, y_mm: float, done: MoveDone) -> None:
        travel = ((x_mm - self._x) ** 2 + (y_mm - self._y) ** 2) ** 0.5
        duration = (travel / self.params.speed_mm_s if self.params.speed_mm_s else 0.0) + (
            self.params.tap_duration_s if command.tap else 0.0
        )
        if duration > 0 and self._abort.wait(duration):
            done(self._x, self._y, False, "aborted")
            return
        try:
            # The polar form, so the world moves with the same arithmetic as the in-process simulation.
            request = RobotRequest(
                distance_mm=command.distance_mm,
                direction_deg=command.direction_deg,
                to_x_mm=command.to_x_mm,
                to_y_mm=command.to_y_mm,
                tap=command.tap,
                command_id=command.command_id,
            )
            reply = self._call_world(request)
        except RpcError as exc:
            done(self._x, self._y, False, f"the simulated world did not execute the move: {exc}")
            return
        self._x, self._y = reply.x_mm, reply.y_mm
        done(reply.x_mm, reply.y_mm, reply.tapped, "")

    def _call_world(self, request: RobotRequest) -> RobotReply:
        deadline = time.monotonic() + self.params.world_retry_s
        attempts = 0
        while True:
            attempts += 1
            try:
                reply: RobotReply = self._client.call(request, timeout=self.params.timeout_s)
            except (RpcNoServer, RpcTimeout) as exc:
                if time.monotonic() >= deadline or self._abort.is_set():
                    raise
                if attempts == 1:
                    log.warning("%s; asking again for up to %g s", exc, self.params.world_retry_s)
                if isinstance(exc, RpcNoServer) and self._abort.wait(WORLD_RETRY_INTERVAL_S):
                    raise
                continue
            if attempts > 1:
                log.info("the world answered command %d after %d attempts", request.command_id, attempts)
            return reply

    def withdraw(self) -> None:
        self._abort.set()

    def stop(self) -> None:
        self._abort.set()

    def close(self) -> None:
        self._abort.set()
        if self._worker is not None:
            self._worker.join(timeout=self.params.timeout_s + 1)


class KinematicRobotParams(BackendParams):
    start_x_mm: float = 0.0
    start_y_mm: float = 0.0


class KinematicRobot(RobotBackend):
    """A robot that goes exactly where it is told, with no world behind it (replays, dry runs)."""

    Params = KinematicRobotParams
    params: KinematicRobotParams

    def __init__(self, params: KinematicRobotParams) -> None:
        super().__init__(params)
        self._x, self._y = params.start_x_mm, params.start_y_mm

    @property
    def busy(self) -> bool:
        return False

    def start_move(self, command: MoveCommand, x_mm: float, y_mm: float, done: MoveDone) -> None:
        self._x, self._y = x_mm, y_mm
        done(x_mm, y_mm, command.tap, "")

    def withdraw(self) -> None:
        """Nothing is in flight: every motion completes at once."""

    def stop(self) -> None:
        """Nothing is in flight: every motion completes at once."""
