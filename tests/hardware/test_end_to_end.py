"""The contour-following application on the emulated rig, and the hardware's bad inputs from the command line.

The application file is ``configs/contour_following.yaml`` unchanged: only the backends are set (and the
controller told that no simulated world reports the truth), and, to keep the run short, a smaller circle.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import select
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO, LaunchedApp, Processes, all_gone, free_port
from tests.hardware.grbl_emulator import GrblEmulator
from tests.modules.apps import launch_app

APP = REPO / "configs" / "contour_following.yaml"
RADIUS_MM = 11.45  # one 2 mm step turns the edge by two angle classes: a closed contour in about 40 steps
RIG_TIME_SCALE = 20.0


@contextlib.contextmanager
def emulated_rig(folder: Path, *args: str) -> Iterator[dict[str, str]]:
    """The rig helper process (both emulators, one world); its device names; ended by PID."""
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / "rig.log").open("w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tests.hardware.rig", "--dir", str(folder), *args],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=log,
            text=True,
        )
        try:
            assert proc.stdout is not None
            ready, _, _ = select.select([proc.stdout], [], [], 60)
            assert ready, "the rig did not report its devices"
            yield json.loads(proc.stdout.readline())
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
            if proc.stdout is not None:
                proc.stdout.close()


def hardware_sets(gantry: str, skin: str, **grbl: object) -> list[str]:
    """The ``--set`` lines that put an application on the rig: backends only, plus no simulated truth."""
    sensor = {"id": "serial", "params": {"port": skin}}
    return [*gantry_sets(gantry, **grbl), f"modules.tactile_sensor.config.backend={json.dumps(sensor)}"]


def gantry_sets(gantry: str, **grbl: object) -> list[str]:
    """The ``--set`` lines for motor command on the rig's gantry, and no simulated truth for the controller."""
    params = {
        "port": gantry,
        "homing": "home",
        "origin_x_mm": 100.0,
        "origin_y_mm": 100.0,
        "x_min_mm": 0.0,
        "y_min_mm": 0.0,
        "x_max_mm": 200.0,
        "y_max_mm": 200.0,
        "lift_mm": 1.0,
        "boot_wait_s": 1.0,
        "poll_interval_s": 0.01,
        **grbl,
    }
    return [
        f"modules.motor_command.config.backend={json.dumps({'id': 'grbl', 'params': params})}",
        "modules.controller.config.ground_truth=false",
    ]


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_contour_following_closes_the_contour_on_the_emulated_rig(tmp_path: Path) -> None:
    rig_dir = tmp_path / "rig"
    with emulated_rig(rig_dir, "--time-scale", str(RIG_TIME_SCALE), "--radius-mm", str(RADIUS_MM)) as devices:
        results = launch_app(
            APP,
            tmp_path / "run",
            *hardware_sets(devices["gantry"], devices["skin"]),
            f"params.radius_mm={RADIUS_MM}",
            "params.max_steps=80",
            timeout=300,
        )
    assert results["completed"], results["reason"]
    assert results["reason"].startswith("contour closed"), results["reason"]
    # The gantry went around the object, following its edge (a real robot is not held in the sensing band).
    distances = sorted(abs(math.hypot(x, y) - RADIUS_MM) for x, y in results["path"])
    assert distances[len(distances) // 2] < 3.0 and distances[-1] < 20.0, distances
    rig = json.loads((rig_dir / "rig.json").read_text())
    assert rig["overflows"] == 0
    assert rig["presses"] <= results["total_taps"]  # taps over the air press nothing
    assert (tmp_path / "run" / "contour.png").is_file()


# -- bad input, from the command line --------------------------------------------------------------
def run_module(processes: Processes, *args: str, timeout: float = 60, **popen: object) -> tuple[int, str]:
    proc = processes.tmw("run", *args, **popen)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the module did not exit") from None
    return proc.returncode, err


def failure_line(err: str) -> str:
    lines = [line for line in err.splitlines() if "failed to start" in line]
    assert len(lines) == 1, err
    return lines[0]


def test_a_missing_gantry_device_fails_in_one_line_saying_what_to_do(processes: Processes, tmp_path) -> None:  # type: ignore[no-untyped-def]
    code, err = run_module(
        processes, "motor_command", "--set", f"backend={{id: grbl, params: {{port: {tmp_path}/ttyUSB0}}}}"
    )
    assert code == 1
    assert failure_line(err).endswith(
        f"{tmp_path}/ttyUSB0: no such device; is the device plugged in and powered? list serial devices "
        "with `ls /dev/serial/by-id/` and set the backend's params.port"
    )


def test_a_missing_board_fails_in_one_line_saying_what_to_do(processes: Processes, tmp_path) -> None:  # type: ignore[no-untyped-def]
    code, err = run_module(
        processes, "tactile_sensor", "--set", f"backend={{id: serial, params: {{port: {tmp_path}/ttyACM0}}}}"
    )
    assert code == 1
    assert "ttyACM0: no such device; is the device plugged in" in failure_line(err)


def test_a_wrong_baud_rate_fails_in_one_line_saying_what_to_check(processes: Processes) -> None:
    with GrblEmulator(baud=115200, time_scale=10.0) as emulator:
        code, err = run_module(
            processes,
            "motor_command",
            "--set",
            f"backend={{id: grbl, params: {{port: {emulator.port}, baud: 9600, boot_wait_s: 0.5}}}}",
        )
    assert code == 1
    line = failure_line(err)
    assert f"{emulator.port}: no GRBL banner at 9600 baud within 3.5 s" in line
    assert "check params.baud (GRBL 1.1 runs at 115200)" in line


def test_a_device_without_permission_says_to_join_dialout(processes: Processes) -> None:
    with GrblEmulator(time_scale=10.0) as emulator:
        os.chmod(emulator.slave_name, 0)  # /dev/ttyUSB0 is root:dialout 660: others may not open it
        command = [sys.executable, "-m", "tactile_mw.cli.main", "run", "motor_command"]
        command += ["--set", f"backend={{id: grbl, params: {{port: {emulator.slave_name}}}}}"]
        if os.geteuid() == 0:
            # Root opens anything; without the capability to override file modes it is like any user.
            caps = "-dac_override,-dac_read_search"
            command = ["setpriv", f"--inh-caps={caps}", f"--bounding-set={caps}", *command]
        proc = subprocess.Popen(
            command, cwd=REPO, env=processes.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        processes.started.append(proc)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert failure_line(err).endswith(
        f"{emulator.slave_name}: permission denied; add yourself to the dialout group: "
        "sudo usermod -aG dialout $USER, then log in again"
    )


@pytest.mark.slow
def test_a_launch_with_a_missing_device_exits_non_zero_and_leaves_nothing_running(tmp_path) -> None:  # type: ignore[no-untyped-def]
    sets = hardware_sets(str(tmp_path / "ttyUSB0"), str(tmp_path / "ttyACM0"))
    args = [str(APP), "--out", str(tmp_path), "--set", f"router.listen=[tcp/127.0.0.1:{free_port()}]"]
    args += ["--set", f"network.namespace=hw{os.getpid()}"]
    for item in sets:
        args += ["--set", item]
    app = LaunchedApp(*args)
    try:
        app.wait_line(r"motor_command failed to start: .*ttyUSB0: no such device", timeout=90)
        assert app.proc.wait(timeout=60) != 0
        assert all_gone(app.pids().values(), timeout=20), "\n".join(app.lines[-30:])
    finally:
        app.end()
