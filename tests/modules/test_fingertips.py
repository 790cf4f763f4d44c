"""Several fingertips and the iCub hand: the world's skin streams, the hand layout, joining taps, end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from modules.active_perception.module import ActivePerception
from modules.fingertip_taps import FingertipTaps
from modules.hand import HAND_TAXELS, PALM_ROWS, assemble_hand, fingertip_rows, stack_fingertips
from modules.messages import MotorState, RobotRequest, SkinTap, Tap
from modules.sim_world import SimWorld
from modules.tactile_sensor import TactileSensor
from perception.dataset import load_dataset
from perception.defaults import default_dataset_paths
from perception.world import Circle, DatasetTapSource, World
from tactile_mw.errors import ConfigError, DataError, ModuleError
from tactile_mw.messages import decode, encode
from tactile_mw.module import build_module
from tactile_mw.testing import MockRuntime
from tests.conftest import REPO, wait_until
from tests.modules.apps import launch_app

RADIUS = 22.9
ASSEMBLY = [{"along_mm": 0.0}, {"along_mm": -2.0}, {"along_mm": 2.0}]


def _world(**config: object) -> MockRuntime:
    base: dict[str, object] = {"object": {"kind": "circle", "radius_mm": RADIUS}, "seed": 4}
    return MockRuntime(build_module(SimWorld, {**base, **config}))


def _tap_at(runtime: MockRuntime, x: float, y: float, command_id: int) -> None:
    runtime.bus.rpc["/sim_world/robot"](RobotRequest(to_x_mm=x, to_y_mm=y, tap=True, command_id=command_id))


def _skins(runtime: MockRuntime, port: str) -> list[SkinTap]:
    return [decode(frame, SkinTap) for frame in runtime.bus.frames[port]]


def _expected_taps(x: float, y: float, seed: int) -> list[np.ndarray]:
    """The in-process draws: the reference fingertip's tap, then each other's at its own true edge."""
    test = load_dataset(default_dataset_paths()[1])
    world = World.for_dataset(Circle(RADIUS), test)
    source = DatasetTapSource(test)
    rng = np.random.default_rng(seed)
    angle, offset = world.true_edge(np.array([x, y]))
    normal = np.array([np.cos(np.deg2rad(angle)), np.sin(np.deg2rad(angle))])
    taps = [source.tap(angle, offset, rng)]
    for placement in ASSEMBLY[1:]:
        taps.append(source.tap(*world.true_edge(np.array([x, y]) + placement["along_mm"] * normal), rng))
    return taps


def test_each_fingertip_of_the_assembly_has_its_own_skin_stream() -> None:
    runtime = _world(fingertips=ASSEMBLY)
    _tap_at(runtime, RADIUS, 0.0, 1)
    taps = [_skins(runtime, port) for port in ("/sim_world/skin", "/sim_world/skin_1", "/sim_world/skin_2")]
    assert [len(stream) for stream in taps] == [1, 1, 1]
    expected = _expected_taps(RADIUS, 0.0, seed=4)
    for stream, tap in zip(taps, expected, strict=True):
        assert stream[0].command_id == 1 and np.array_equal(stream[0].taxels, tap)
    # Fingertips 2 mm toward the flat and the air read different classes of the same edge.
    assert not np.array_equal(expected[1], expected[2])


def test_the_hand_layout_puts_each_fingertip_in_its_fingers_rows() -> None:
    runtime = _world(fingertips=ASSEMBLY, skin_layout="hand")
    _tap_at(runtime, RADIUS, 0.0, 1)
    assert runtime.bus.frames["/sim_world/skin"] == []
    (hand,) = _skins(runtime, "/sim_world/hand_skin")
    assert hand.taxels.shape == (HAND_TAXELS, 100)
    expected = _expected_taps(RADIUS, 0.0, seed=4)
    for finger, tap in zip(("index", "middle", "ring"), expected, strict=True):
        assert np.array_equal(hand.taxels[fingertip_rows(finger)], tap)
    assert not hand.taxels[36:].any(), "little, thumb and palm do not touch the edge"


def test_a_bad_assembly_fails_at_load_naming_the_field() -> None:
    with pytest.raises(ConfigError, match="fingertips"):
        build_module(SimWorld, {"fingertips": [{"along_mm": 1.0}]})
    with pytest.raises(ConfigError, match="fingertips"):
        build_module(
            SimWorld, {"skin_layout": "hand", "fingertips": [{}, {"finger": "ring"}, {"finger": "ring"}]}
        )
    with pytest.raises(ConfigError, match="five fingertips"):
        build_module(SimWorld, {"skin_layout": "hand", "fingertips": [{}] + [{"along_mm": 1.0}] * 5})
    with pytest.raises(ConfigError, match="along_mm"):
        build_module(SimWorld, {"fingertips": [{"along_mm": "near"}]})
    with pytest.raises(ConfigError, match="curvature_per_mm"):
        build_module(ActivePerception, {"fingertips": [0.0, 2.0], "curvature_per_mm": "guess"})
    assert (
        build_module(ActivePerception, {"curvature_per_mm": "estimated"}).config.curvature_per_mm
        == "estimated"
    )


def test_hand_rows_round_trip() -> None:
    rng = np.random.default_rng(0)
    tips = {finger: rng.integers(0, 256, (12, 100), dtype=np.uint8) for finger in ("thumb", "middle")}
    hand = assemble_hand(tips, 100)
    assert np.array_equal(
        stack_fingertips(hand, ["middle", "thumb"]), np.vstack([tips["middle"], tips["thumb"]])
    )
    assert not hand[list(PALM_ROWS)].any()
    with pytest.raises(DataError, match="192 rows"):
        stack_fingertips(hand[:60], ["index"])


def _hand_sensor() -> MockRuntime:
    config = {
        "layout": "hand",
        "fingers": ["index", "middle", "ring"],
        "safety_limit": 200,
        "inputs": {"world_skin": "sim_world/hand_skin"},
    }
    return MockRuntime(build_module(TactileSensor, config))


def test_the_hand_sensor_slices_the_fingertips_and_guards_the_whole_hand() -> None:
    runtime = _hand_sensor()
    runtime.feed("motor_state", MotorState(command_id=3, status="tapped", x_mm=1.0, y_mm=2.0))
    hand = np.zeros((HAND_TAXELS, 100), np.uint8)
    hand[fingertip_rows("middle")] = 40
    hand[120, 10] = 230  # the palm pressed dangerously hard
    runtime.bus.deliver("/sim_world/hand_skin", encode(SkinTap(taxels=hand, command_id=3), seq=1, stamp=1.0))
    assert wait_until(lambda: runtime.pump() >= 0 and len(runtime.outputs("taps")) == 1, 5.0)
    (tap,) = runtime.outputs("taps")
    assert tap.taxels.shape == (36, 100) and np.array_equal(
        tap.taxels, stack_fingertips(hand, ["index", "middle", "ring"])
    )
    (reflex,) = runtime.outputs("reflex")
    assert reflex.taxel == 120 and reflex.pressure == 230
    # A fingertip-sized tap on the hand port is counted and dropped; the sensor keeps running.
    runtime.bus.deliver(
        "/sim_world/hand_skin", encode(SkinTap(taxels=hand[:12], command_id=4), seq=2, stamp=1.0)
    )
    assert wait_until(lambda: runtime.pump() >= 0 and runtime.command("status").data["malformed"] == 1, 5.0)
    assert len(runtime.outputs("taps")) == 1


def _tap(command_id: int, value: int, x: float = 0.0) -> Tap:
    taxels = np.full((12, 100), value, np.uint8)
    return Tap(taxels=taxels, x_mm=x, y_mm=0.0, command_id=command_id, contact=value > 10, max_pressure=value)


FINGERTIPS = {"fingertip_0": "a/taps", "fingertip_1": "b/taps", "fingertip_2": "c/taps"}


def _joiner(wait_s: float = 5.0) -> MockRuntime:
    return MockRuntime(build_module(FingertipTaps, {"inputs": FINGERTIPS, "wait_s": wait_s}))


def test_taps_are_joined_by_command_in_input_order() -> None:
    runtime = _joiner()
    # Out of order across fingertips and commands: each set goes out once complete, reference first.
    for port, command_id, value in (
        ("/c/taps", 1, 30),
        ("/a/taps", 2, 11),
        ("/a/taps", 1, 10),
        ("/b/taps", 1, 20),
    ):
        runtime.bus.deliver(port, encode(_tap(command_id, value, x=float(command_id)), seq=1, stamp=1.0))
    assert wait_until(lambda: runtime.pump() >= 0 and len(runtime.outputs("taps")) == 1, 5.0)
    (joined,) = runtime.outputs("taps")
    assert joined.command_id == 1 and joined.x_mm == 1.0 and joined.taxels.shape == (36, 100)
    assert [int(joined.taxels[row, 0]) for row in (0, 12, 24)] == [10, 20, 30]
    assert joined.contact and joined.max_pressure == 30
    status = runtime.command("status").data
    assert [status[key] for key in ("joined", "incomplete", "malformed", "waiting")] == [1, 0, 0, 1]


def test_an_incomplete_set_is_dropped_after_the_wait() -> None:
    runtime = _joiner(wait_s=0.05)
    runtime.bus.deliver("/a/taps", encode(_tap(5, 10), seq=1, stamp=1.0))
    assert wait_until(lambda: (runtime.tick(), runtime.command("status").data["incomplete"] == 1)[1], 5.0)
    assert runtime.outputs("taps") == [] and runtime.command("status").data["waiting"] == 0


def test_the_joiner_rejects_a_repeated_port_and_a_gap() -> None:
    with pytest.raises(ModuleError, match="own tap port"):
        MockRuntime(
            build_module(FingertipTaps, {"inputs": {"fingertip_0": "a/taps", "fingertip_1": "a/taps"}})
        )
    with pytest.raises(ModuleError, match="without gaps"):
        MockRuntime(
            build_module(FingertipTaps, {"inputs": {"fingertip_0": "a/taps", "fingertip_2": "c/taps"}})
        )


@pytest.mark.parametrize("app", ["multi_fingertip.yaml", "hand.yaml"])
def test_several_fingertips_follow_the_circle_end_to_end(tmp_path: Path, app: str) -> None:
    """Three tactile sensors joined (multi_fingertip), or one hand skin sliced (hand), fused in perception."""
    results = launch_app(REPO / "configs" / app, tmp_path, "params.max_steps=6", timeout=120)
    assert results["reason"] == "step budget of 6 spent", results["reason"]
    assert len(results["steps"]) == 6 and all(step["taps"] >= 1 for step in results["steps"])
    assert results["angle_error_deg"] < 5.0
    log = (tmp_path / "launch.log").read_text()
    assert "dropped" not in log and "failed" not in log


def test_fingertips_side_by_side_along_a_curved_edge_follow_the_circle(tmp_path: Path) -> None:
    """The assembly turned a quarter: three fingertips 2 mm apart along the 22.9 mm circle's edge, the
    fusion told its curvature (each neighbour sees the edge turned by about 5 degrees)."""
    along_edge = "[{across_mm: 0.0}, {across_mm: -2.0}, {across_mm: 2.0}]"
    results = launch_app(
        REPO / "configs" / "multi_fingertip.yaml",
        tmp_path,
        "params.max_steps=6",
        f"modules.sim_world.config.fingertips={along_edge}",
        f"modules.active_perception.config.fingertips={along_edge}",
        f"modules.active_perception.config.curvature_per_mm={1 / 22.9}",
        timeout=120,
    )
    assert results["reason"] == "step budget of 6 spent", results["reason"]
    assert len(results["steps"]) == 6 and all(step["taps"] >= 1 for step in results["steps"])
    assert results["angle_error_deg"] < 5.0


def test_fingertips_along_an_edge_of_unknown_curvature_estimate_it_from_their_decisions(
    tmp_path: Path,
) -> None:
    """The same assembly told nothing of the circle (``curvature_per_mm: estimated``): once the estimate
    is in, the decisions are as good as with the curvature given. Fused as a straight edge instead, the
    late steps err by ~3.8 degrees (one neighbour reads the edge a class off at every other step)."""
    along_edge = "[{across_mm: 0.0}, {across_mm: -2.0}, {across_mm: 2.0}]"
    results = launch_app(
        REPO / "configs" / "multi_fingertip.yaml",
        tmp_path,
        "params.max_steps=40",
        f"modules.sim_world.config.fingertips={along_edge}",
        f"modules.active_perception.config.fingertips={along_edge}",
        "modules.active_perception.config.curvature_per_mm=estimated",
        timeout=180,
    )
    assert results["reason"] == "step budget of 40 spent", results["reason"]
    late = results["steps"][10:]
    late_error = sum(abs(step["angle_error_deg"]) for step in late) / len(late)
    assert late_error < 1.5, [round(step["angle_error_deg"], 1) for step in results["steps"]]
