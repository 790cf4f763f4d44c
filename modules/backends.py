"""The two kinds of hardware behind the sensorimotor modules: tactile sensors and robots.

Each kind has a base class here and a registry keyed by name (see :mod:`tactile_mw.backends`): the
backends of this package are registered below; another package adds its own through the entry-point
group ``tactile_mw.sensor_backends`` or ``tactile_mw.robot_backends``, with one line of its
``pyproject.toml``. An unknown name fails at config load with the known names; a backend whose SDK is
missing fails with the install line.
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable
from typing import Any, ClassVar

from modules.messages import MotorState, MoveCommand, SkinTap
from tactile_mw.backends import Backend, BackendConfig, BackendParams, BackendRegistry
from tactile_mw.errors import ModuleError


class SensorBackend(Backend):
    """Delivers taps: calls ``deliver(tap)`` (on the module's thread, via ``call_soon``) for each one."""

    deliver: Callable[[SkinTap], None]

    def bind(self, deliver: Callable[[SkinTap], None]) -> None:
        self.deliver = deliver

    # The module owns the ports; it hands each backend what it reads (on the module's thread).
    def robot_state(self, state: MotorState) -> None:
        """Motor command's state, from the module's ``motor_state`` input (the replay taps on each tap)."""

    def world_skin(self, tap: SkinTap) -> None:
        """A simulated world's skin tap, from the module's ``world_skin`` input (the ``sim`` backend)."""


#: ``done(x_mm, y_mm, tapped, problem)``: where the motion ended; ``problem`` is empty on success.
MoveDone = Callable[[float, float, bool, str], None]


class RobotBackend(Backend, abc.ABC):
    """Moves the fingertip. Motions run on the backend's own thread and report through ``done``."""

    def connect_world(self, world: Any) -> None:
        """The module's ``world`` client (a simulated world's ``robot`` service), for the ``sim`` backend;
        given before ``open``. Other backends ignore it."""

    @abc.abstractmethod
    def start_move(self, command: MoveCommand, x_mm: float, y_mm: float, done: MoveDone) -> None:
        """Begin ``command`` (whose target is (x, y)) and its tap; call ``done`` when finished, aborted or
        failed. A backend may execute the polar form of the command instead of the target."""

    @abc.abstractmethod
    def withdraw(self) -> None:
        """Lift the fingertip off at once, aborting any motion (reflex)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop any motion where it is (watchdog)."""

    @property
    @abc.abstractmethod
    def busy(self) -> bool:
        """Whether a motion is in flight."""


class ThreadedRobot(RobotBackend):
    """A robot backend whose motions each run on a thread of their own, one at a time: subclasses give
    ``_move`` (the motion, calling ``done``) and ``_arm`` (clear what aborted the last one)."""

    thread_name: ClassVar[str] = "robot-move"

    def __init__(self, params: BackendParams) -> None:
        super().__init__(params)
        self._worker: threading.Thread | None = None

    @property
    def busy(self) -> bool:
        return self._worker is not None and self._worker.is_alive()

    def start_move(self, command: MoveCommand, x_mm: float, y_mm: float, done: MoveDone) -> None:
        if self.busy:
            raise ModuleError("the robot is already moving; wait for the current motion to finish")
        self._arm()
        self._worker = threading.Thread(
            target=self._move, args=(command, x_mm, y_mm, done), name=self.thread_name, daemon=True
        )
        self._worker.start()

    @abc.abstractmethod
    def _arm(self) -> None:
        """Make ready for a new motion: forget the abort of the previous one."""

    @abc.abstractmethod
    def _move(self, command: MoveCommand, x_mm: float, y_mm: float, done: MoveDone) -> None:
        """Run the motion on this thread; end by calling ``done`` exactly once."""


sensor_backends: BackendRegistry[SensorBackend] = BackendRegistry(
    "sensor backend", SensorBackend, group="tactile_mw.sensor_backends"
)
sensor_backends.register("sim", "modules.tactile_sensor.backends:SimSensor")
sensor_backends.register("replay", "modules.tactile_sensor.backends:ReplaySensor")
sensor_backends.register(
    "yarp",
    "modules.tactile_sensor.yarp_skin:YarpSkin",
    install_hint="the YARP Python bindings: make install-yarp",
)
sensor_backends.register(
    "serial",
    "modules.tactile_sensor.serial_board:SerialBoard",
    install_hint="pip install 'tactile-mw[serial]'",
)

robot_backends: BackendRegistry[RobotBackend] = BackendRegistry(
    "robot backend", RobotBackend, group="tactile_mw.robot_backends"
)
robot_backends.register("sim", "modules.motor_command.backends:SimRobot")
robot_backends.register("kinematic", "modules.motor_command.backends:KinematicRobot")
robot_backends.register(
    "grbl", "modules.motor_command.grbl:GrblRobot", install_hint="pip install 'tactile-mw[serial]'"
)
robot_backends.register("yarp", "modules.motor_command.yarp_robot:YarpRobot")


class SensorBackendConfig(BackendConfig):
    registry = sensor_backends


class RobotBackendConfig(BackendConfig):
    registry = robot_backends
