"""The main job end to end with a YARP skin: configs/contour_following.yaml, the tactile sensor on its yarp
backend, reading a real YARP skin port that the synthetic fingertip feeds (tests/yarp/sim_skin.py)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from tests.yarp.lab import YarpLab

pytestmark = [pytest.mark.yarp, pytest.mark.slow]

SKIN = "/icub/skin/right_hand_comp"


def launch_contour_following(lab: YarpLab, out: Path, *sets: str) -> subprocess.Popen[str]:
    """``tmw launch configs/contour_following.yaml`` in the lab, with these ``--set`` lines."""
    args = [arg for item in sets for arg in ("--set", item)]
    return lab.tmw("launch.log", "launch", "configs/contour_following.yaml", "--out", str(out), *args)


@pytest.mark.timeout(600)
def test_contour_following_closes_the_contour_through_a_yarp_skin(yarp_lab: YarpLab) -> None:
    out = yarp_lab.workdir / "run"
    backend = "modules.tactile_sensor.config.backend"
    launch = launch_contour_following(
        yarp_lab,
        out,
        f"{backend}.id=yarp",
        f"{backend}.params.port={SKIN}",
        f"{backend}.params.match_slack_s=2.0",
        f"{backend}.params.contactless_wait_s=1.0",
        "modules.tactile_sensor.config.pose_wait_s=3.0",
    )
    skin = yarp_lab.helper(
        "sim-skin.log",
        "tests.yarp.sim_skin",
        "--port",
        SKIN,
        "--connect",
        "tcp/127.0.0.1:7447",
        "--namespace",
        "contour",
    )
    skin.wait("ready", timeout=60)
    assert launch.wait(timeout=500) == 0, yarp_lab.log(launch)[-4000:]
    results = json.loads((out / "results.json").read_text())
    assert results["completed"] and results["reason"].startswith("contour closed"), results["reason"]
    assert results["angle_error_deg"] < 10 and results["position_error_mm"] < 2, results
    log = yarp_lab.log(launch)
    assert f"yarp skin: connected to {SKIN}" in log and "unmatched" not in log
