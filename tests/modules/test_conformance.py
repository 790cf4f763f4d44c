"""Every registered module and backend, ours and any other installed package's, keeps the runtime's contract.

The lists come from the registries at collection time, so a package that adds a module or a backend through
its entry points (``tactile_mw.modules``, ``tactile_mw.sensor_backends``, ``tactile_mw.robot_backends``)
gets it checked here with its defaults. Backends that need a device get an emulated one; the YARP backends
are opened only where YARP is installed (tests/yarp), and checked for their declarations elsewhere.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from modules.backends import robot_backends, sensor_backends
from modules.messages import SkinTap
from tactile_mw.backends import BackendRegistry
from tactile_mw.module import modules
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.recording import Recorder
from tactile_mw.testing import check_backend, check_module
from tests.conftest import wait_until
from tests.hardware.board_emulator import BoardEmulator, TapPlayer
from tests.hardware.conftest import TIME_SCALE, quick_params
from tests.hardware.grbl_emulator import GrblEmulator

BACKEND_REGISTRIES: dict[str, BackendRegistry[Any]] = {"sensor": sensor_backends, "robot": robot_backends}


#: Modules that do nothing useful unconnected: checked as an application would connect them.
MODULE_CONFIGS: dict[str, dict[str, Any]] = {
    "fingertip_taps": {"inputs": {"fingertip_0": "tactile_sensor/taps"}}
}


@pytest.mark.parametrize("name", modules.names())
def test_every_registered_module_conforms(name: str) -> None:
    check_module(name, MODULE_CONFIGS.get(name))


@contextlib.contextmanager
def _recording_of_two_taps(tmp_path: Path, network: NetworkConfig) -> Iterator[dict[str, Any]]:
    recording = tmp_path / "taps.mcap"
    with Node("conformance_recorder", network) as node:
        recorder = Recorder(node, recording, ["/sim_world/skin"])
        skin = node.publisher("/sim_world/skin", SkinTap)
        assert wait_until(lambda: skin.has_subscribers, 10.0)
        for command_id in (1, 2):
            skin.publish(SkinTap(taxels=np.full((12, 100), 80, np.uint8), command_id=command_id))
        assert wait_until(lambda: recorder.stats.messages == 2, 10.0)
        recorder.close()
    yield {"recording": str(recording)}


@contextlib.contextmanager
def _board() -> Iterator[dict[str, Any]]:
    emulator = BoardEmulator(TapPlayer(), time_scale=TIME_SCALE).start()
    try:
        yield {"port": emulator.port, "trigger": "contact"}
    finally:
        emulator.close()


@contextlib.contextmanager
def _grbl_machine() -> Iterator[dict[str, Any]]:
    emulator = GrblEmulator(time_scale=TIME_SCALE).start()
    try:
        yield quick_params(emulator.port).model_dump()
    finally:
        emulator.close()


@pytest.mark.parametrize(
    ("kind", "name"),
    [(kind, name) for kind, registry in BACKEND_REGISTRIES.items() for name in registry.names()],
)
def test_every_registered_backend_conforms(kind: str, name: str, request: pytest.FixtureRequest) -> None:
    registry = BACKEND_REGISTRIES[kind]
    rigs: dict[tuple[str, str], Any] = {
        ("sensor", "replay"): lambda: _recording_of_two_taps(
            request.getfixturevalue("tmp_path"), request.getfixturevalue("network")
        ),
        ("sensor", "serial"): _board,
        ("robot", "grbl"): _grbl_machine,
    }
    if name == "yarp":
        # Opening it needs a YARP name server: tests/yarp/test_backend_conformance.py opens it for real.
        check_backend(name, registry, open_it=False)
        return
    # What a module hands its backend before opening it: motor_command gives the sim robot its world client.
    prepare = (lambda robot: robot.connect_world(object())) if (kind, name) == ("robot", "sim") else None
    rig = rigs.get((kind, name), lambda: contextlib.nullcontext(None))
    with rig() as params:
        check_backend(name, registry, params=params, prepare=prepare)
