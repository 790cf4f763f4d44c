"""A recorded run, replayed through the live pipeline by the replay sensor backend, decides the same."""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader

from tests.conftest import REPO
from tests.modules.apps import launch_app


def test_launch_records_a_run_and_replay_reproduces_its_decisions(tmp_path: Path) -> None:
    recording = tmp_path / "run.mcap"
    original = launch_app(
        REPO / "configs" / "contour_following.yaml", tmp_path / "orig", "params.max_steps=5", record=recording
    )
    with recording.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    topics = {c.topic for c in summary.channels.values()}
    assert {
        "/sim_world/skin",
        "/tactile_sensor/taps",
        "/motor_command/commands",
        "/active_perception/decision",
    } <= topics
    replayed = launch_app(
        REPO / "configs" / "replay.yaml",
        tmp_path / "replay",
        f"params.recording={recording}",
        "params.max_steps=5",
    )

    def decisions(results: dict) -> list[tuple[int, float, float]]:  # type: ignore[type-arg]
        return [(s["taps"], s["perceived_angle_deg"], s["perceived_position_mm"]) for s in results["steps"]]

    assert len(original["steps"]) == 5
    assert decisions(replayed) == decisions(original)
