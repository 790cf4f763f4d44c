"""Robot backend for a Cartesian controller reached through YARP RPC (``id: yarp``).

The controller serves one YARP RPC port (``rpc_port``) and answers Bottles; positions in mm, speeds in
mm/s, in the frame of the object plane (z up, the fingertip touches at ``tap_z_mm``):

==========================  ==================================  ==========================================
request                     reply                               meaning
==========================  ==================================  ==========================================
``move x y z speed``        ``ok`` or ``fail <reason...>``      start a straight motion; it runs while the
                                                                controller answers other requests
``done``                    ``yes`` or ``no``                   whether the last motion has finished
``where``                   ``x y z``                           the current position
``stop``                    ``ok``                              halt where it is
==========================  ==================================  ==========================================

A move command goes up to ``travel_z_mm`` first if needed, across at ``speed_mm_s``, and, for a tap, down
to ``tap_z_mm`` and back up at ``tap_speed_mm_s``. Each motion is polled with ``done`` every ``poll_s`` and
given its travel time plus ``margin_s``; a reflex sends ``stop`` and lifts to ``travel_z_mm``, the watchdog
sends ``stop``. A controller that is not reachable, refuses a move, or does not answer in ``timeout_s`` ends
the command as ``stopped`` with the reason; the next command reconnects first.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

from pydantic import Field

from modules.backends import BackendParams, MoveDone, ThreadedRobot
from modules.messages import MoveCommand
from tactile_mw.bridge.yarp_support import import_yarp, open_port, release, start_network
from tactile_mw.errors import ModuleError
from tactile_mw.node import NodeProtocol
from tactile_mw.rpc import Executor

log = logging.getLogger("modules.motor_command.yarp")


class ControllerProblem(ModuleError):
    """The controller could not be reached, refused, or did not answer; the message says which."""


class YarpRobotParams(BackendParams):
    rpc_port: str = Field(default="/cartesian/rpc", description="the Cartesian controller's YARP RPC port")
    local_port: str = Field(default="/tactile_mw/robot/rpc:o", description="the YARP port this backend opens")
    travel_z_mm: float = Field(default=10.0, description="height of the moves between taps")
    tap_z_mm: float = Field(default=0.0, description="height a tap goes down to")
    speed_mm_s: float = Field(default=20.0, gt=0, description="speed of the moves between taps")
    tap_speed_mm_s: float = Field(default=10.0, gt=0, description="speed of a tap's descent and rise")
    tap_dwell_s: float = Field(default=0.0, ge=0, description="time the fingertip stays down in a tap")
    poll_s: float = Field(default=0.02, gt=0, description="time between `done` polls")
    margin_s: float = Field(default=5.0, gt=0, description="a motion's allowance beyond its travel time")
    timeout_s: float = Field(default=2.0, gt=0, description="how long to wait for a reply")
    name_server_timeout_s: float = Field(default=3.0, gt=0)


class YarpRobot(ThreadedRobot):
    """Moves the fingertip through a Cartesian controller's YARP RPC port (protocol in the module doc)."""

    thread_name = "yarp-robot"
    Params = YarpRobotParams
    params: YarpRobotParams

    def __init__(self, params: YarpRobotParams) -> None:
        super().__init__(params)
        self._abort = threading.Event()
        self._lock = threading.Lock()  # one request at a time on the RPC port
        self._yarp: Any = None
        self._port: Any = None
        self.position = (0.0, 0.0, params.travel_z_mm)
        self.counts = {"requests": 0, "refused": 0, "unreachable": 0}

    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        yarp = import_yarp("the yarp robot backend")
        start_network(yarp, self.params.name_server_timeout_s, "this module")
        self._yarp = yarp
        port = yarp.Port()
        port.setTimeout(self.params.timeout_s)
        try:
            open_port(port, self.params.local_port, "params.local_port")
        except ModuleError:
            self.close()
            raise
        self._port = port
        try:
            self.position = self._where()
        except ControllerProblem as exc:
            log.warning("yarp robot: %s; the first command will try again", exc)

    def close(self) -> None:
        self._abort.set()
        if self._worker is not None:
            self._worker.join(timeout=self.params.timeout_s + 1)
        release(self._yarp, self._port)
        self._port = self._yarp = None

    def status(self) -> dict[str, Any]:
        connected = self._port is not None and self._port.getOutputCount() > 0
        return {"connected": connected, "rpc_port": self.params.rpc_port, **self.counts}

    # -- RPC ----------------------------------------------------------------------------------------
    def _call(self, *words: str | float) -> list[Any]:
        """Send one request; the reply's values as Python strings and floats."""
        yarp, p = self._yarp, self.params
        with self._lock:
            if self._port.getOutputCount() == 0 and not yarp.Network.connect(
                p.local_port, p.rpc_port, "", True
            ):
                self.counts["unreachable"] += 1
                raise ControllerProblem(
                    f"the Cartesian controller {p.rpc_port} is not reachable over YARP (is it running? "
                    "`yarp name list` shows the ports)"
                )
            request, reply = yarp.Bottle(), yarp.Bottle()
            for word in words:
                if isinstance(word, str):
                    request.addString(word)
                else:
                    request.addFloat64(float(word))
            self.counts["requests"] += 1
            if not self._port.write(request, reply) or reply.size() == 0:
                self.counts["unreachable"] += 1
                raise ControllerProblem(
                    f"the Cartesian controller {p.rpc_port} did not answer `{request.toString()}` "
                    f"within {p.timeout_s:g} s"
                )
        values = [reply.get(i) for i in range(reply.size())]
        return [v.asString() if v.isString() else v.asFloat64() for v in values]

    def _where(self) -> tuple[float, float, float]:
        reply = self._call("where")
        if len(reply) != 3 or any(isinstance(v, str) for v in reply):
            raise ControllerProblem(f"`where` should answer `x y z`, the controller said {reply}")
        return float(reply[0]), float(reply[1]), float(reply[2])

    def _motion(self, x: float, y: float, z: float, speed: float) -> None:
        """One straight motion to (x, y, z), waited for; raises ControllerProblem, or returns on abort."""
        reply = self._call("move", x, y, z, speed)
        if not reply or reply[0] != "ok":
            self.counts["refused"] += 1
            reason = " ".join(str(v) for v in reply[1:]) or "no reason given"
            raise ControllerProblem(f"the controller refused the move to ({x:g}, {y:g}, {z:g}) mm: {reason}")
        distance = math.dist(self.position, (x, y, z))
        deadline = time.monotonic() + distance / speed + self.params.margin_s
        while not self._abort.wait(self.params.poll_s):
            if self._call("done")[:1] == ["yes"]:
                self.position = self._where()
                return
            if time.monotonic() > deadline:
                self._call("stop")
                raise ControllerProblem(
                    f"the move to ({x:g}, {y:g}, {z:g}) mm did not finish within "
                    f"{distance / speed + self.params.margin_s:.1f} s; the controller was told to stop"
                )

    # -- the backend ---------------------------------------------------------------------------------
    def _arm(self) -> None:
        self._abort.clear()

    def _move(self, command: MoveCommand, x_mm: float, y_mm: float, done: MoveDone) -> None:
        p = self.params
        steps = []
        if not math.isclose(self.position[2], p.travel_z_mm, abs_tol=1e-6):
            steps.append((self.position[0], self.position[1], p.travel_z_mm, p.speed_mm_s))
        steps.append((x_mm, y_mm, p.travel_z_mm, p.speed_mm_s))
        try:
            for step in steps:
                self._motion(*step)
                if self._abort.is_set():
                    break
            if command.tap and not self._abort.is_set():
                self._motion(x_mm, y_mm, p.tap_z_mm, p.tap_speed_mm_s)
                if p.tap_dwell_s:
                    self._abort.wait(p.tap_dwell_s)
                if not self._abort.is_set():
                    self._motion(x_mm, y_mm, p.travel_z_mm, p.tap_speed_mm_s)
        except ControllerProblem as exc:
            done(self.position[0], self.position[1], False, str(exc))
            return
        if self._abort.is_set():
            done(self.position[0], self.position[1], False, "aborted")
            return
        done(self.position[0], self.position[1], command.tap, "")

    def withdraw(self) -> None:
        self._abort.set()
        try:
            self._call("stop")
            x, y, _ = self._where()
            if self._call("move", x, y, self.params.travel_z_mm, self.params.speed_mm_s)[:1] != ["ok"]:
                log.error("yarp robot: the controller refused to lift the fingertip after a reflex")
        except ControllerProblem as exc:
            log.error("yarp robot: could not withdraw: %s", exc)

    def stop(self) -> None:
        self._abort.set()
        if self._port is None:
            return
        try:
            self._call("stop")
        except ControllerProblem as exc:
            log.error("yarp robot: could not stop: %s", exc)
