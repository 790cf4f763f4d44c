"""The launcher as a real process: start order, logs, ends, restarts, failures, Ctrl-C, hosts."""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path

import pytest
import yaml

from tactile_mw.errors import ConfigError
from tactile_mw.launcher import load_application
from tests.conftest import LaunchedApp, alive, all_gone, free_port


def write_app(tmp_path: Path, **changes: object) -> tuple[Path, str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    app = {
        "name": "t",
        "params": {"ticks": 10, "period_s": 0.05},
        "network": {"namespace": f"t{uuid.uuid4().hex[:8]}"},
        "router": {"listen": [endpoint]},
        "modules": {
            "relay": {"module": "relay", "config": {"gain": 2.0}, "restart": "on-failure", "max_restarts": 2},
            "ticker": {
                "module": "ticker",
                "config": {"limit": "${ticks}", "period_s": "${period_s}"},
                "ends_application": True,
            },
        },
    }
    app.update(changes)
    path = tmp_path / "app.yaml"
    path.write_text(yaml.safe_dump(app))
    return path, endpoint


@pytest.fixture
def launched():  # type: ignore[no-untyped-def]
    apps: list[LaunchedApp] = []

    def start(*args: str) -> LaunchedApp:
        app = LaunchedApp(*args)
        apps.append(app)
        return app

    yield start
    for app in apps:
        app.end()


def test_application_runs_to_its_end_with_prefixed_logs(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=5")
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(r"ticker \| .*stopped: published 5 ticks")
    app.wait_line(r"relay \| .*relay running")
    app.wait_line(r"ticker ends the application")
    order = [line for line in app.lines if " alive (pid" in line]
    assert "relay" in order[0] and "ticker" in order[1], "modules start in the order listed"
    assert not any(alive(pid) for pid in app.pids().values())


def test_ctrl_c_stops_everything_within_five_seconds(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0")
    app.wait_line("all modules alive")
    pids = app.pids()
    assert set(pids) == {"relay", "ticker", "router"}
    sent = time.monotonic()
    app.proc.send_signal(signal.SIGINT)
    assert app.proc.wait(timeout=10) == 0
    assert time.monotonic() - sent < 5.0
    assert not any(alive(pid) for pid in pids.values())
    app.wait_line(r"relay +stopped")


def test_killing_the_launcher_with_kill_9_leaves_no_orphans(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0")
    app.wait_line("all modules alive")
    pids = app.pids()
    app.proc.send_signal(signal.SIGKILL)
    app.proc.wait(timeout=10)
    assert all_gone(pids.values()), "modules outlived their launcher"


def test_on_failure_restarts_a_killed_module(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0")
    app.wait_line("all modules alive")
    first = app.pids()["relay"]
    os.kill(first, signal.SIGKILL)
    app.wait_line(r"relay failed \(killed by SIGKILL\)")
    app.wait_line(r"restarting relay \(1/2\)")
    app.wait_line(rf"relay alive \(pid (?!{first}\))\d+\)")
    second = app.pids()["relay"]
    assert second != first and alive(second)
    app.proc.send_signal(signal.SIGINT)
    assert app.proc.wait(timeout=10) == 0
    app.wait_line(r"relay +stopped .*1 restart")


def test_never_policy_stops_the_application_with_a_report(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0", "--set", "modules.relay.restart=never")
    app.wait_line("all modules alive")
    pids = app.pids()
    os.kill(pids["relay"], signal.SIGKILL)
    assert app.proc.wait(timeout=45) == 1  # generous: a loaded machine stops processes slowly
    app.wait_line(r"application failed: module relay \(relay\) failed: killed by SIGKILL")
    assert not any(alive(pid) for pid in pids.values())


def test_a_module_that_cannot_start_is_reported(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "modules.relay.config.gain=loud")
    assert app.proc.wait(timeout=30) == 1
    app.wait_line(r"relay \| error: invalid config: relay.gain")
    app.wait_line(r"module relay \(relay\) exited while starting \(exit code 1\)")


def test_hosts_split_one_application_over_two_launchers(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(
        tmp_path,
        hosts={"hub": {}, "edge": {}},
        router={"host": "hub", "listen": [f"tcp/127.0.0.1:{free_port()}"]},
    )
    data = yaml.safe_load(path.read_text())
    data["modules"]["relay"]["host"] = "hub"
    data["modules"]["ticker"]["host"] = "edge"
    data["modules"]["ticker"]["ends_application"] = True
    path.write_text(yaml.safe_dump(data))
    hub = launched(str(path), "--host", "hub")
    hub.wait_line("all modules alive")
    edge = launched(str(path), "--host", "edge", "--set", "params.ticks=5")
    assert edge.proc.wait(timeout=60) == 0
    edge.wait_line(r"ticker \| .*published 5 ticks")
    assert "relay" not in edge.pids() and "ticker" not in hub.pids()
    hub.proc.send_signal(signal.SIGINT)
    assert hub.proc.wait(timeout=10) == 0


def test_application_files_are_validated_with_field_names(tmp_path: Path) -> None:
    path, _ = write_app(tmp_path)
    with pytest.raises(ConfigError, match=r"app.modules.relay.restart"):
        load_application(path, ["modules.relay.restart=sometimes"])
    with pytest.raises(ConfigError, match=r"\$\{nope\} is used"):
        load_application(path, ["modules.relay.config.gain=${nope}"])
    with pytest.raises(ConfigError, match=r"modules.relay.host: 'mars'"):
        load_application(path, ["modules.relay.host=mars"])
    app = load_application(path, ["params.ticks=7"])
    assert app.modules["ticker"].config["limit"] == 7
