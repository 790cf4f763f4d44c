"""The main job on the emulated gantry with a YARP skin: configs/contour_following.yaml, motor command on the
grbl backend driving the GRBL emulator, the tactile sensor on its yarp backend reading a real YARP skin port
that the fingertip under the emulated gantry feeds (tests/yarp/gantry_skin.py). Only the backends are set,
plus, to keep the run short, a smaller circle."""

from __future__ import annotations

import json
import math

import pytest

from tests.hardware.test_end_to_end import RADIUS_MM, RIG_TIME_SCALE, gantry_sets
from tests.yarp.lab import YarpLab
from tests.yarp.test_contour_following import SKIN, launch_contour_following

pytestmark = [pytest.mark.yarp, pytest.mark.slow]


@pytest.mark.timeout(500)
def test_contour_following_closes_the_contour_on_the_gantry_with_a_yarp_skin(yarp_lab: YarpLab) -> None:
    rig_dir = yarp_lab.workdir / "rig"
    rig_dir.mkdir()
    rig = yarp_lab.helper(
        "rig.log",
        "tests.yarp.gantry_skin",
        "--dir",
        str(rig_dir),
        "--port",
        SKIN,
        "--time-scale",
        str(RIG_TIME_SCALE),
        "--radius-mm",
        str(RADIUS_MM),
    )
    devices = rig.wait("ready", timeout=60)
    assert devices["skin"] == SKIN
    out = yarp_lab.workdir / "run"
    skin_backend = {"id": "yarp", "params": {"port": SKIN, "contactless_wait_s": 1.0}}
    sets = [
        *gantry_sets(devices["gantry"]),
        f"modules.tactile_sensor.config.backend={json.dumps(skin_backend)}",
        "modules.tactile_sensor.config.pose_wait_s=3.0",
        f"params.radius_mm={RADIUS_MM}",
        "params.max_steps=80",
    ]
    launch = launch_contour_following(yarp_lab, out, *sets)
    assert launch.wait(timeout=400) == 0, yarp_lab.log(launch)[-4000:]
    results = json.loads((out / "results.json").read_text())
    assert results["completed"] and results["reason"].startswith("contour closed"), results["reason"]
    # The gantry went around the object, following its edge.
    distances = sorted(abs(math.hypot(x, y) - RADIUS_MM) for x, y in results["path"])
    assert distances[len(distances) // 2] < 3.0 and distances[-1] < 20.0, distances
    log = yarp_lab.log(launch)
    assert f"yarp skin: connected to {SKIN}" in log and "unmatched" not in log
    # By PID; it writes rig.json as it ends (after its YARP port's close, which a loaded machine slows).
    assert yarp_lab.stop(rig.proc, timeout=20.0) == 0, yarp_lab.log_of(rig)
    pressed = json.loads((rig_dir / "rig.json").read_text())
    assert pressed["overflows"] == 0
    assert 0 < pressed["presses"] <= results["total_taps"]  # every press the skin port carried was a tap
