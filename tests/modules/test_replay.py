"""A recorded run, replayed through the live pipeline by the replay sensor backend, decides the same."""

from __future__ import annotations

import hashlib
import os
import re
import stat
from pathlib import Path

from mcap.reader import make_reader

from tactile_mw.recording import read_messages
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
        "/action_generation/moves",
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


def test_replay_ends_when_the_recording_runs_out_with_results_of_the_launch(tmp_path: Path) -> None:
    recording = tmp_path / "run.mcap"
    launch_app(
        REPO / "configs" / "contour_following.yaml", tmp_path / "orig", "params.max_steps=2", record=recording
    )
    recorded = sum(1 for r in read_messages(recording) if r.port == "/sim_world/skin")
    replayed = launch_app(
        REPO / "configs" / "replay.yaml",
        tmp_path / "replay",
        f"params.recording={recording}",
        "params.max_steps=50",
        "modules.controller.config.stall_s=1.0",
        timeout=120,
    )
    assert replayed["completed"] is False
    assert replayed["reason"] == f"recording exhausted after {recorded} taps"
    assert replayed["total_taps"] <= recorded
    # What made these results: the application file and the parameters after --set.
    application = replayed["application"]
    assert application["file"] == str((REPO / "configs" / "replay.yaml").resolve())
    assert application["text"] == (REPO / "configs" / "replay.yaml").read_text()
    assert application["sha256"] == hashlib.sha256(application["text"].encode()).hexdigest()
    assert "params.max_steps=50" in application["overrides"]
    assert replayed["parameters"]["max_steps"] == 50
    assert replayed["parameters"]["recording"] == str(recording)
    # The end of the launch shows the headline figures; each module's lines are in its own file.
    log = (tmp_path / "replay" / "launch.log").read_text()
    assert re.search(rf"^  reason +recording exhausted after {recorded} taps$", log, re.MULTILINE)
    assert "controller running" in (tmp_path / "replay" / "logs" / "controller.log").read_text()
    # Files for the user keep the usual permissions (the umask of the test run: 022 → 0644).
    umask = os.umask(0o022)
    os.umask(umask)
    for name in ("results.json", "contour.png"):
        mode = stat.S_IMODE((tmp_path / "replay" / name).stat().st_mode)
        assert mode == 0o666 & ~umask, f"{name}: {oct(mode)}"
