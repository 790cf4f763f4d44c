"""A module crashed (``MockRuntime.crash``, as ``kill -9``) and started again on its state folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from modules.action_generation.module import ID_BLOCK, ActionGeneration
from modules.controller.module import Controller
from modules.messages import Decision, MotorState, MoveCommand, RobotReply, RobotRequest, SkinTap, StepControl
from modules.motor_command.module import MotorCommand
from modules.sim_world.module import SimWorld
from tactile_mw.messages import encode
from tactile_mw.module import build_module
from tactile_mw.state import StateStore
from tactile_mw.testing import MockBus, MockRuntime


def decision(step: int, command_id: int, kind: str = "decided", move_mm: float = 0.0) -> Decision:
    return Decision(
        step=step,
        taps=2,
        kind=kind,  # type: ignore[arg-type]
        angle_deg=10.0,
        position_mm=1.0,
        angle_belief=0.95,
        position_belief=0.5,
        move_mm=move_mm,
        command_id=command_id,
    )


def action_generation(folder: Path, restarts: int, bus: MockBus | None = None) -> MockRuntime:
    return MockRuntime(build_module(ActionGeneration, {}), bus, state=StateStore(folder, restarts))


def test_action_generation_restarted_goes_on_at_its_step_and_never_reuses_a_command_id(
    tmp_path: Path,
) -> None:
    first = action_generation(tmp_path, 0)
    first.command("start", "1.0", "2.0")
    first.feed("decisions", decision(0, 1, kind="reposition", move_mm=0.5))
    first.feed("decisions", decision(0, 2))
    first.feed("control", StepControl(step=0, proceed=True))
    sent = [m.command_id for m in first.outputs("moves")]
    assert sent == [1, 2, 3] and first.module.step == 1
    saves = first.command("status").data["state_saves"]
    for command_id in range(3, 8):  # the taps of a step write nothing to the disk
        first.feed("decisions", decision(1, command_id, kind="reposition", move_mm=0.1))
    assert first.command("status").data["state_saves"] == saves
    first.crash()

    second = action_generation(tmp_path, 1)
    assert second.module.restarts == 1
    status = second.command("status").data
    assert status["active"] is True and status["step"] == 1 and status["restarts"] == 1
    assert second.command("resume").data == "tapped again"
    again = second.outputs("moves")
    # Above every id the first process may have used (it had reserved 1 .. ID_BLOCK).
    assert [(m.command_id, m.step, m.purpose) for m in again] == [(1 + ID_BLOCK, 1, "tap")]

    # A decided step waiting for the controller's word survives a crash too.
    second.feed("decisions", decision(1, 1 + ID_BLOCK))
    second.crash()
    third = action_generation(tmp_path, 2)
    waiting = third.command("pending").data
    assert waiting is not None and waiting["step"] == 1 and waiting["command_id"] == 1 + ID_BLOCK
    third.feed("control", StepControl(step=1, proceed=True))
    third.feed("control", StepControl(step=0, proceed=True))  # a stale word re-sent after a stall: ignored
    assert [(m.command_id, m.step, m.purpose) for m in third.outputs("moves")] == [
        (1 + 2 * ID_BLOCK, 2, "explore")
    ]


def test_action_generation_without_a_state_folder_starts_fresh() -> None:
    runtime = MockRuntime(build_module(ActionGeneration, {}))
    assert runtime.module.restarts == 0 and runtime.module.restored_state() is None
    assert runtime.command("resume").data == "inactive"


def world(folder: Path, restarts: int) -> tuple[MockRuntime, MockBus]:
    bus = MockBus()
    config = {"object": {"kind": "circle", "radius_mm": 22.9}, "seed": 3, "start_x_mm": 22.9}
    return MockRuntime(build_module(SimWorld, config), bus, state=StateStore(folder, restarts)), bus


def robot(bus: MockBus, request: RobotRequest) -> RobotReply:
    reply: RobotReply = bus.rpc["/sim_world/robot"](request)
    bus.pump()
    return reply


MOVES = [
    RobotRequest(command_id=i + 1, tap=True, distance_mm=0.4 * (i % 3), direction_deg=30.0 * i)
    for i in range(8)
]


def skins(bus: MockBus) -> list[SkinTap]:
    from tactile_mw.messages import decode

    return [decode(frame, SkinTap) for frame in bus.frames["/sim_world/skin"]]


def test_sim_world_restarted_keeps_its_pose_and_draws_the_taps_the_uninterrupted_world_would(
    tmp_path: Path,
) -> None:
    _, whole_bus = world(tmp_path / "whole", 0)
    expected = [robot(whole_bus, move) for move in MOVES]

    before, before_bus = world(tmp_path / "crashed", 0)
    replies = [robot(before_bus, move) for move in MOVES[:5]]
    before.crash()
    after, after_bus = world(tmp_path / "crashed", 1)
    assert after.command("status").data["taps"] == 5
    replies += [robot(after_bus, move) for move in MOVES[5:]]

    assert replies == expected
    taxels = [s.taxels for s in skins(before_bus) + skins(after_bus)]
    assert len(taxels) == len(MOVES)
    assert all(np.array_equal(a, b.taxels) for a, b in zip(taxels, skins(whole_bus), strict=True))


def test_sim_world_asked_again_for_the_last_command_answers_without_tapping_twice(tmp_path: Path) -> None:
    runtime, bus = world(tmp_path, 0)
    first = robot(bus, MOVES[0])
    runtime.crash()
    restarted, bus = world(tmp_path, 1)
    assert robot(bus, MOVES[0]) == first  # the reply was lost with the old process: asked again
    assert skins(bus) == [] and restarted.command("status").data["taps"] == 1
    truth = restarted.command("truth", "1")
    assert truth.ok and truth.data["command_id"] == 1
    assert not restarted.command("truth", "99").ok


def motor(folder: Path, restarts: int) -> MockRuntime:
    config: dict[str, Any] = {"backend": {"id": "kinematic"}}
    return MockRuntime(build_module(MotorCommand, config), state=StateStore(folder, restarts))


def tapped(runtime: MockRuntime) -> list[int]:
    return [s.command_id for s in runtime.outputs("state") if s.status == "tapped"]


def test_motor_command_restarted_keeps_the_last_id_and_the_pose(tmp_path: Path) -> None:
    first = motor(tmp_path, 0)
    first.feed("commands", MoveCommand(command_id=1, to_x_mm=3.0, to_y_mm=4.0))
    first.feed("commands", MoveCommand(command_id=2, distance_mm=1.0, direction_deg=0.0))
    assert tapped(first) == [1, 2]
    first.crash()
    second = motor(tmp_path, 1)
    second.feed("commands", MoveCommand(command_id=2, distance_mm=1.0, direction_deg=0.0))  # re-sent
    second.feed("commands", MoveCommand(command_id=3, distance_mm=1.0, direction_deg=90.0))
    status = second.command("status").data
    assert tapped(second) == [3] and status["duplicates"] == 1
    assert (status["x_mm"], status["y_mm"]) == pytest.approx((4.0, 5.0))


def test_controller_restarted_resumes_at_its_last_step_and_takes_the_decision_it_missed(
    tmp_path: Path,
) -> None:
    bus = MockBus()
    agent = MockRuntime(build_module(ActionGeneration, {}), bus)
    robot_arm = MockRuntime(build_module(MotorCommand, {"backend": {"id": "kinematic"}}), bus)
    config = {
        "ground_truth": False,
        "plot": False,
        "stall_s": 0,
        "max_steps": 5,
        "out": str(tmp_path / "out"),
    }

    def decide(step: int, command_id: int) -> None:
        bus.deliver("/active_perception/decision", encode(decision(step, command_id), seq=step + 1))
        bus.pump()

    first = MockRuntime(build_module(Controller, config), bus, state=StateStore(tmp_path / "state", 0))
    first.tick()  # starts the exploration: command 1
    decide(0, 1)  # step 0 recorded, proceed: command 2
    assert [r.step for r in first.module.records] == [0]
    first.crash()
    decide(1, 2)  # only action generation hears it: it waits for the controller's word

    second = MockRuntime(build_module(Controller, config), bus, state=StateStore(tmp_path / "state", 1))
    bus.pump()
    assert [r.step for r in second.module.records] == [0, 1]
    assert agent.module.step == 2
    states: list[MotorState] = robot_arm.outputs("state")
    executed = [s.command_id for s in states if s.status == "tapped"]
    assert executed == [1, 2, 3]
    record = second.module.records[1]
    assert (record.x_mm, record.y_mm) == (states[-3].x_mm, states[-3].y_mm)

    second.stop()  # stopped from outside before the end: the results so far, marked incomplete
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    assert results["completed"] is False and results["reason"].startswith("stopped before the end")
    assert [s["step"] for s in results["steps"]] == [0, 1] and results["gaps"] == []
    assert results["restarts"]["controller"] == 1
    assert results["outages"] == [{"module": "controller", "restart": 1, "resumed_after_steps": 1}]


def test_controller_restarted_after_it_ended_ends_again_the_same_way(tmp_path: Path) -> None:
    bus = MockBus()
    MockRuntime(build_module(ActionGeneration, {}), bus)
    MockRuntime(build_module(MotorCommand, {"backend": {"id": "kinematic"}}), bus)
    out = tmp_path / "out"
    config = {
        "ground_truth": False,
        "plot": False,
        "stall_s": 0,
        "max_steps": 1,
        "out": str(out),
    }
    first = MockRuntime(build_module(Controller, config), bus, state=StateStore(tmp_path / "state", 0))
    first.tick()
    bus.deliver("/active_perception/decision", encode(decision(0, 1), seq=1))
    bus.pump()
    assert first.stop_requested and json.loads((out / "results.json").read_text())["reason"] == (
        "step budget of 1 spent"
    )
    first.crash()  # on its way out, before the process ended
    (out / "results.json").unlink()

    second = MockRuntime(build_module(Controller, config), bus, state=StateStore(tmp_path / "state", 1))
    bus.pump()
    results = json.loads((out / "results.json").read_text())
    assert second.stop_requested and results["reason"] == "step budget of 1 spent"
    assert [s["step"] for s in results["steps"]] == [0] and results["restarts"]["controller"] == 1
