"""Faults during a live experiment: a module killed (restarted or not), and the router killed and restarted."""

from __future__ import annotations

import json
import os
import re
import signal
import uuid
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

from tactile_mw.recording import read_messages
from tests.conftest import REPO, LaunchedApp, all_gone, free_port

APP = str(REPO / "configs" / "contour_following.yaml")


@pytest.fixture
def launched() -> Iterator[list[LaunchedApp]]:
    apps: list[LaunchedApp] = []
    yield apps
    for app in apps:
        app.end()


def start(
    apps: list[LaunchedApp], out: Path, endpoint: str, *sets: str, record: Path | None = None
) -> LaunchedApp:
    args = [APP, "--out", str(out), "--set", f"router.listen=[{endpoint}]"]
    args += ["--set", f"network.namespace=f{uuid.uuid4().hex[:8]}"]
    # Slow taps (0.1 s each), so the run is still going when the fault strikes; quick stall recovery.
    args += ["--set", "modules.motor_command.config.backend={id: sim, params: {tap_duration_s: 0.1}}"]
    args += ["--set", "modules.controller.config.stall_s=1.5", "--set", "params.max_steps=6"]
    for item in sets:
        args += ["--set", item]
    if record is not None:
        args += ["--record", str(record)]
    app = LaunchedApp(*args)
    apps.append(app)
    app.wait_line("all modules alive", timeout=60)
    app.wait_line(r"tactile_sensor \| .*running", timeout=10)
    return app


def test_a_module_killed_under_on_failure_comes_back_and_the_experiment_completes(
    tmp_path: Path, launched
) -> None:  # type: ignore[no-untyped-def]
    app = start(
        launched, tmp_path, f"tcp/127.0.0.1:{free_port()}", "modules.tactile_sensor.restart=on-failure"
    )
    first = app.pids()["tactile_sensor"]
    os.kill(first, signal.SIGKILL)
    app.wait_line(r"restarting tactile_sensor \(1/3\)", timeout=20)
    app.wait_line(rf"tactile_sensor alive \(pid (?!{first}\))\d+\)", timeout=30)
    assert app.proc.wait(timeout=90) == 0, "\n".join(app.lines[-40:])
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["reason"] == "step budget of 6 spent" and len(results["steps"]) == 6
    assert all(step["angle_error_deg"] is not None for step in results["steps"])
    assert all_gone(list(app.pids().values()))


def test_a_module_killed_under_never_stops_the_application_with_a_report(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    app = start(launched, tmp_path, f"tcp/127.0.0.1:{free_port()}")
    pids = app.pids()
    os.kill(pids["active_perception"], signal.SIGKILL)
    assert app.proc.wait(timeout=30) == 1
    app.wait_line(
        r"application failed: module active_perception \(active_perception\) failed: killed by SIGKILL"
    )
    assert all_gone(list(pids.values()))


def test_modules_reconnect_to_a_restarted_router_and_no_command_runs_twice(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    recording = tmp_path / "run.mcap"
    app = start(launched, tmp_path, endpoint, record=recording)
    router = app.pids()["router"]
    os.kill(router, signal.SIGKILL)
    assert all_gone([router])
    # The launcher restarts its router on the same endpoint; the modules reconnect by themselves.
    app.wait_line(r"router failed \(killed by SIGKILL\)", timeout=20)
    app.wait_line(rf"router started on {re.escape(endpoint)} \(pid (?!{router}\))\d+\)", timeout=30)
    assert app.proc.wait(timeout=90) == 0, "\n".join(app.lines[-40:])
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["reason"] == "step budget of 6 spent"
    tapped = Counter(
        r.frame.fields["command_id"]
        for r in read_messages(recording)
        if r.port == "/motor_command/state" and r.frame.fields["status"] == "tapped"
    )
    skins = Counter(
        r.frame.fields["command_id"] for r in read_messages(recording) if r.port == "/sim_world/skin"
    )
    assert tapped and max(tapped.values()) == 1 and max(skins.values()) == 1, "a command was executed twice"
    assert all_gone(list(app.pids().values()))
