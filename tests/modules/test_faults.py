"""Faults during a live experiment: a module killed (restarted or not), and the router killed and restarted."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import uuid
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from modules.messages import StepControl
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo
from tactile_mw.recording import read_messages
from tests.conftest import REPO, LaunchedApp, all_gone, free_port, wait_until
from tests.modules.test_fuzz import MODULES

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


def app_network(app: LaunchedApp) -> NetworkConfig:
    endpoint = re.search(r"router\.listen=\[(.*)\]", " ".join(app.proc.args)).group(1)  # type: ignore[union-attr, arg-type]
    namespace = re.search(r"network\.namespace=(\w+)", " ".join(app.proc.args)).group(1)  # type: ignore[union-attr, arg-type]
    return NetworkConfig(connect=[endpoint], namespace=namespace, connect_timeout_s=20)


def executed_commands(recording: Path) -> tuple[list[int], Counter[int]]:
    """The ids motor command reported tapped, in order, and how often the world tapped for each id."""
    records = list(read_messages(recording))
    tapped = [
        r.frame.fields["command_id"]
        for r in records
        if r.port == "/motor_command/state" and r.frame.fields["status"] == "tapped"
    ]
    skins = Counter(r.frame.fields["command_id"] for r in records if r.port == "/sim_world/skin")
    return tapped, skins


def assert_one_clean_trace(results: dict[str, Any], recording: Path, steps: int) -> None:
    numbers = [step["step"] for step in results["steps"]]
    assert numbers == list(range(steps)), f"the trace repeats or skips steps: {numbers}"
    assert results["gaps"] == []
    assert all(step["angle_error_deg"] is not None for step in results["steps"])
    tapped, skins = executed_commands(recording)
    assert tapped and all(a < b for a, b in itertools.pairwise(tapped)), f"ids not increasing: {tapped}"
    assert max(skins.values()) == 1, f"the world tapped twice for one command: {skins.most_common(3)}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_each_module_killed_mid_run_under_on_failure_resumes_and_the_experiment_completes(
    tmp_path: Path, launched, module: str
) -> None:  # type: ignore[no-untyped-def]
    recording = tmp_path / "run.mcap"
    app = start(
        launched,
        tmp_path,
        f"tcp/127.0.0.1:{free_port()}",
        f"modules.{module}.restart=on-failure",
        record=recording,
    )
    with Node("fault_watch", app_network(app), announce=False) as node:
        controls = node.subscriber("/controller/control", StepControl, Fifo(64))
        decided: list[int] = []

        def second_step_decided() -> bool:
            while (control := controls.try_read()) is not None:
                decided.append(control.step)
            return bool(decided) and max(decided) >= 1

        assert wait_until(second_step_decided, timeout=60), "\n".join(app.lines[-40:])
    first = app.pids()[module]
    os.kill(first, signal.SIGKILL)
    app.wait_line(rf"restarting {module} \(1/3\)", timeout=20)
    app.wait_line(rf"{module} alive \(pid (?!{first}\))\d+\)", timeout=30)
    assert app.proc.wait(timeout=90) == 0, "\n".join(app.lines[-60:])
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["reason"] == "step budget of 6 spent", results["reason"]
    assert_one_clean_trace(results, recording, steps=6)
    assert results["restarts"][module] == 1, results["restarts"]
    assert any(outage["module"] == module for outage in results["outages"]), results["outages"]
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
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["completed"] is False and results["reason"] == "stopped before the end (signal SIGINT)"


def test_ctrl_c_of_a_stalled_run_writes_the_results_so_far_marked_incomplete(
    tmp_path: Path, launched
) -> None:  # type: ignore[no-untyped-def]
    app = start(launched, tmp_path, f"tcp/127.0.0.1:{free_port()}")
    with Node("fault_watch", app_network(app), announce=False) as node:
        controls = node.subscriber("/controller/control", StepControl, Fifo(64))
        assert wait_until(lambda: controls.try_read() is not None, timeout=60), "\n".join(app.lines[-40:])
    os.kill(app.pids()["tactile_sensor"], signal.SIGSTOP)  # frozen: no more taps, the run stalls
    app.wait_line(r"controller \| .*no progress for 1.5 s", timeout=30)
    app.proc.send_signal(signal.SIGINT)
    app.proc.wait(timeout=30)
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["completed"] is False and results["reason"] == "stopped before the end (signal SIGINT)"
    assert len(results["steps"]) >= 1 and results["stalls_recovered"] >= 1
    assert all_gone(list(app.pids().values()))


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
