"""Action generation, active perception and the simulated world in memory."""

from __future__ import annotations

import numpy as np
import pytest

from modules.action_generation import ActionGeneration
from modules.active_perception import ActivePerception
from modules.messages import Decision, RobotReply, RobotRequest, StepControl, Tap
from modules.sim_world import SimWorld
from perception.defaults import load_default_datasets
from tactile_mw.errors import ConfigError
from tactile_mw.module import Command, build_module
from tactile_mw.testing import MockRuntime


def decision(kind: str, step: int = 0, **extra: float) -> Decision:
    fields = {"taps": 1, "angle_deg": 30.0, "position_mm": 7.0, "angle_belief": 0.5, "position_belief": 0.5}
    fields.update(extra)
    return Decision(step=step, kind=kind, **fields)  # type: ignore[arg-type]


def started(**config: object) -> MockRuntime:
    runtime = MockRuntime(build_module(ActionGeneration, config))
    assert runtime.command("start", "1.5", "-2").ok
    return runtime


def test_moves_follow_the_decisions() -> None:
    runtime = started(step_mm=3.0)
    runtime.feed("decisions", decision("reposition", move_mm=2.4))
    runtime.feed("decisions", decision("tap_again"))
    runtime.feed("decisions", decision("decided"))
    assert len(runtime.outputs("moves")) == 3, "a decided step waits for the controller"
    runtime.feed("control", StepControl(step=0, proceed=True))
    start, reposition, again, explore = runtime.outputs("moves")
    assert (start.to_x_mm, start.to_y_mm, start.purpose) == (1.5, -2.0, "start")
    assert (reposition.distance_mm, reposition.direction_deg, reposition.purpose) == (2.4, 30.0, "reposition")
    assert (again.distance_mm, again.purpose) == (0.0, "tap")
    assert (explore.distance_mm, explore.direction_deg, explore.step) == (3.0, 120.0, 1)
    assert [m.command_id for m in runtime.outputs("moves")] == [1, 2, 3, 4]


def test_the_controllers_word_may_arrive_before_the_decision() -> None:
    runtime = started()
    runtime.feed("control", StepControl(step=0, proceed=True))
    runtime.feed("decisions", decision("decided"))
    assert runtime.outputs("moves")[-1].purpose == "explore"


def test_stop_means_no_more_moves() -> None:
    runtime = started()
    runtime.feed("decisions", decision("decided"))
    runtime.feed("control", StepControl(step=0, proceed=False, reason="done"))
    runtime.feed("decisions", decision("reposition", move_mm=1.0))
    assert [m.purpose for m in runtime.outputs("moves")] == ["start"]


def test_start_needs_numbers() -> None:
    runtime = MockRuntime(build_module(ActionGeneration, {}))
    reply = runtime.command("start", "here", "0")
    assert not reply.ok and "two numbers" in reply.text


@pytest.fixture(scope="module")
def datasets():  # type: ignore[no-untyped-def]
    return load_default_datasets()


def test_active_perception_decides_on_real_taps_and_asks_to_reposition(datasets) -> None:  # type: ignore[no-untyped-def]
    train, test = datasets
    runtime = MockRuntime(build_module(ActivePerception, {"threshold": 0.999, "max_taps": 3}))
    centre = train.n_taps // 2
    for i in range(3):
        runtime.feed(
            "taps",
            Tap(
                taxels=test.taps[0, centre + i],
                x_mm=0,
                y_mm=0,
                command_id=i + 1,
                contact=True,
                max_pressure=1,
            ),
        )
    kinds = [d.kind for d in runtime.outputs("decision")]
    assert kinds[-1] == "decided" and set(kinds[:-1]) <= {"reposition"}
    beliefs = runtime.outputs("belief")
    assert len(beliefs) == 3 and beliefs[0].angle_marginal.shape == (train.n_angles,)
    assert beliefs[-1].angle_marginal.sum() == pytest.approx(1.0)
    assert runtime.outputs("decision")[-1].command_id == 3 and runtime.module.perceiver.taps == 0


def test_passive_perception_taps_again_in_place(datasets) -> None:  # type: ignore[no-untyped-def]
    _, test = datasets
    runtime = MockRuntime(build_module(ActivePerception, {"mode": "passive", "threshold": 0.999999}))
    runtime.feed("taps", Tap(taxels=test.taps[5, 40], x_mm=0, y_mm=0, contact=True, max_pressure=1))
    (only,) = runtime.outputs("decision")
    assert only.kind == "tap_again" and only.move_mm == 0.0


def test_runtime_set_reaches_the_perception_between_taps(datasets) -> None:  # type: ignore[no-untyped-def]
    _, test = datasets
    runtime = MockRuntime(build_module(ActivePerception, {"threshold": 0.999999}))
    module = runtime.module

    def tap(i: int) -> Tap:
        return Tap(taxels=test.taps[5, 40 + i], x_mm=0, y_mm=0, command_id=i, contact=True, max_pressure=1)

    runtime.feed("taps", tap(1))
    reply = module.handle_command(Command(command="set", args=["threshold", "0"]))
    assert reply.ok, reply.text
    runtime.feed("taps", tap(2))
    first, second = runtime.outputs("decision")
    assert first.kind == "reposition" and second.kind == "decided" and second.taps == 2
    assert module.status()["decisions"] == 1 and module.perceiver.taps == 0


def test_world_moves_like_the_library_and_taps_from_its_seed(datasets) -> None:  # type: ignore[no-untyped-def]
    from perception.world import Circle, DatasetTapSource, World

    _, test = datasets
    runtime = MockRuntime(build_module(SimWorld, {"object": {"kind": "circle", "radius_mm": 20}, "seed": 4}))
    handler = runtime.bus.rpc["/sim_world/robot"]
    first = handler(RobotRequest(to_x_mm=20.0, to_y_mm=0.0, tap=True, command_id=1))
    second = handler(RobotRequest(distance_mm=3.0, direction_deg=100.0, tap=True, command_id=2))
    assert isinstance(first, RobotReply) and (first.x_mm, first.y_mm) == (20.0, 0.0)
    world = World.for_dataset(Circle(20.0), test)
    expected = world.move(np.array([20.0, 0.0]), 3.0, 100.0)[0]
    assert (second.x_mm, second.y_mm) == (float(expected[0]), float(expected[1]))
    rng = np.random.default_rng(4)
    source = DatasetTapSource(test)
    taps = [s.taxels for s in runtime.outputs("skin")]
    assert np.array_equal(taps[0], source.tap(*world.true_edge(np.array([20.0, 0.0])), rng))
    assert np.array_equal(taps[1], source.tap(*world.true_edge(expected), rng))
    states = runtime.outputs("state")
    assert [s.command_id for s in states] == [1, 2] and states[1].sim_time_s == 4.0
    assert len(runtime.command("outline").data) > 100


def test_world_objects_are_validated_at_load() -> None:
    with pytest.raises(ConfigError, match="radius_mm"):
        build_module(SimWorld, {"object": {"kind": "circle", "radius_mm": -1}})
    with pytest.raises(ConfigError, match="object"):
        build_module(SimWorld, {"object": {"kind": "blob"}})
