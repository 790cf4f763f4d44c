"""One `tmw launch` across hosts through their daemons (`tmw daemon`), on loopback: two daemons stand in
for two machines; logs come back with their prefixes, restarts happen on the module's own host, and a
launcher that dies takes its remote processes with it. Several launches of one file at once."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml

from tactile_mw.launcher import running_launches
from tests.conftest import REPO, LaunchedApp, alive, all_gone, free_port, wait_until

DaemonStarter = Callable[[str], subprocess.Popen[str]]


@pytest.fixture
def daemons(router: str, tmp_path: Path) -> Iterator[DaemonStarter]:
    """``start(HOST)``: a `tmw daemon --host HOST` on the test's router, returned once it serves."""
    started: list[subprocess.Popen[str]] = []

    def start(host: str) -> subprocess.Popen[str]:
        log = tmp_path / f"daemon-{host}.log"
        env = {k: v for k, v in os.environ.items() if not k.startswith("TMW_")}
        with log.open("w") as sink:
            proc = subprocess.Popen(
                [sys.executable, "-m", "tactile_mw.cli.main", "daemon", "--host", host, "--connect", router],
                cwd=REPO,
                env=dict(env, PYTHONUNBUFFERED="1"),
                stdout=sink,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                text=True,
            )
        started.append(proc)
        assert wait_until(lambda: "serving launches" in log.read_text() or proc.poll() is not None, 30)
        assert proc.poll() is None, log.read_text()
        return proc

    try:
        yield start
    finally:
        for proc in started:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=5)


def two_host_app(tmp_path: Path, router: str, ticks: int) -> Path:
    """A ticker on host A that ends the application, and a relay on host B restarted on failure."""
    app = {
        "name": "spread",
        "params": {"ticks": ticks},
        "network": {"namespace": f"t{uuid.uuid4().hex[:8]}"},
        "router": {"host": "A", "listen": [router]},
        "hosts": {"A": {}, "B": {}},
        "modules": {
            "relay": {"module": "relay", "host": "B", "restart": "on-failure", "max_restarts": 2},
            "ticker": {
                "module": "ticker",
                "host": "A",
                "config": {"limit": "${ticks}", "period_s": 0.05},
                "ends_application": True,
            },
        },
    }
    path = tmp_path / "spread.yaml"
    path.write_text(yaml.safe_dump(app))
    return path


def remote_pids(app: LaunchedApp) -> dict[str, int]:
    found = {}
    for line in app.lines:
        if m := re.search(r"(\w+) alive on \w+ \(pid (\d+)\)", line):
            found[m.group(1)] = int(m.group(2))
    return found


def parent_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[1])


def test_one_launch_starts_each_module_through_its_hosts_daemon(  # type: ignore[no-untyped-def]
    tmp_path: Path, router: str, daemons: DaemonStarter, launched
) -> None:
    daemon_a, daemon_b = daemons("A"), daemons("B")
    app = launched(str(two_host_app(tmp_path, router, ticks=0)))
    app.wait_line(r"daemons of A, B found", timeout=30)
    app.wait_line(r"all modules alive", timeout=60)
    pids = remote_pids(app)
    assert parent_of(pids["relay"]) == daemon_b.pid
    assert parent_of(pids["ticker"]) == daemon_a.pid
    # The remote module's own lines come back under its name.
    app.wait_line(r"^\s*relay \| .*relay running", timeout=10)
    namespace = app.wait_line(r"launch \w+: namespace ([^\s,]+)").group(1)
    assert re.fullmatch(r"t[0-9a-f]{8}-[0-9a-f]{6}", namespace)  # its own on the shared router
    app.proc.send_signal(signal.SIGINT)
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(r"relay\s+stopped\s+pid \d+ exit code 0")
    assert all_gone(pids.values())
    daemon_a.send_signal(signal.SIGINT)  # a daemon stops on Ctrl-C like any tmw command
    assert daemon_a.wait(timeout=30) == 0
    assert "daemon A | stopping" in (tmp_path / "daemon-A.log").read_text()


def test_a_module_that_dies_on_its_host_is_restarted_there(  # type: ignore[no-untyped-def]
    tmp_path: Path, router: str, daemons: DaemonStarter, launched
) -> None:
    daemons("A")
    daemon_b = daemons("B")
    app = launched(str(two_host_app(tmp_path, router, ticks=0)))
    app.wait_line(r"all modules alive", timeout=60)
    first = remote_pids(app)["relay"]
    os.kill(first, signal.SIGKILL)
    app.wait_line(r"relay failed \(killed by SIGKILL\)", timeout=30)
    app.wait_line(r"restarting relay \(1/2\)")
    second = int(app.wait_line(rf"relay alive on B \(pid (?!{first}\))(\d+)\)", timeout=60).group(1))
    assert parent_of(second) == daemon_b.pid
    app.proc.send_signal(signal.SIGINT)
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(r"relay\s+stopped\s+pid \d+ exit code 0, 1 restart\(s\)")
    assert all_gone([second, *remote_pids(app).values()])


def test_the_application_ends_everywhere_when_its_module_ends_it(  # type: ignore[no-untyped-def]
    tmp_path: Path, router: str, daemons: DaemonStarter, launched
) -> None:
    daemons("A")
    daemons("B")
    app = launched(str(two_host_app(tmp_path, router, ticks=20)))
    assert app.proc.wait(timeout=90) == 0
    app.wait_line(r"ticker \| .*stopped: published 20 ticks")
    app.wait_line(r"ticker ends the application")
    assert all_gone(remote_pids(app).values())


def test_a_daemon_stops_the_processes_of_a_launcher_that_died(  # type: ignore[no-untyped-def]
    tmp_path: Path, router: str, daemons: DaemonStarter, launched
) -> None:
    daemons("A")
    daemons("B")
    app = launched(str(two_host_app(tmp_path, router, ticks=0)))
    app.wait_line(r"all modules alive", timeout=60)
    pids = remote_pids(app)
    assert all(alive(pid) for pid in pids.values())
    app.proc.kill()  # no stop request: the daemons see its announcement go
    app.proc.wait(timeout=10)
    assert all_gone(pids.values(), timeout=30), pids
    assert wait_until(lambda: "its launcher is gone" in (tmp_path / "daemon-B.log").read_text(), 10)


def test_no_daemon_for_a_host_is_one_clear_line(  # type: ignore[no-untyped-def]
    tmp_path: Path, router: str, daemons: DaemonStarter, launched
) -> None:
    daemons("A")
    app = launched(str(two_host_app(tmp_path, router, ticks=0)))
    assert app.proc.wait(timeout=90) == 1
    app.wait_line(r"no daemon announced for host\(s\) B within 20 s: run `tmw daemon --host NAME")


def one_host_app(tmp_path: Path, endpoint: str, ticks: int) -> Path:
    app = {
        "name": "solo",
        "params": {"ticks": ticks},
        "network": {"namespace": f"t{uuid.uuid4().hex[:8]}"},
        "router": {"listen": [endpoint]},
        "modules": {
            "ticker": {
                "module": "ticker",
                "config": {"limit": "${ticks}", "period_s": 0.05},
                "ends_application": True,
            },
            "relay": {"module": "relay"},
        },
    }
    path = tmp_path / "solo.yaml"
    path.write_text(yaml.safe_dump(app))
    return path


def test_two_launches_of_one_file_get_their_own_routers_and_are_listed(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    path = one_host_app(tmp_path, endpoint, ticks=0)
    first = launched(str(path))
    first.wait_line(r"all modules alive", timeout=60)
    second = launched(str(path))
    moved = second.wait_line(r"is taken \(another launch\?\): this launch's router listens on (\S+)", 60)
    assert moved.group(1) != endpoint
    second.wait_line(r"all modules alive", timeout=60)
    mine = {d["pid"]: d for d in running_launches()}
    assert mine[first.proc.pid]["router"] == [endpoint]
    assert mine[second.proc.pid]["router"] == [moved.group(1)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("TMW_")}
    listing = subprocess.run(
        [sys.executable, "-m", "tactile_mw.cli.main", "list", "--launches", "--connect", endpoint, "--json"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert listing.returncode == 0, listing.stderr
    listed = {item["id"]: item for item in json.loads(listing.stdout)}
    for app in (first, second):
        launch_id = app.wait_line(r"launch (\w+): namespace").group(1)
        assert set(listed[launch_id]["modules"]) == {"ticker", "relay"}
    for app in (first, second):
        app.proc.send_signal(signal.SIGINT)
        assert app.proc.wait(timeout=60) == 0


def test_two_launches_started_at_the_same_instant_still_get_their_own_routers(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched
) -> None:
    # Neither router listens yet when both launchers look: their claims, not the ports, keep them apart.
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    path = one_host_app(tmp_path, endpoint, ticks=0)
    both = [launched(str(path)), launched(str(path))]
    routers = [app.wait_line(r"launch \w+: namespace \S+, router (\S+)", 60).group(1) for app in both]
    assert endpoint in routers and len(set(routers)) == 2
    for app in both:
        app.wait_line(r"all modules alive", timeout=60)
        assert not any("using the router already listening" in line for line in app.lines)
    mine = {d["pid"]: d for d in running_launches()}
    assert [mine[app.proc.pid]["router"] for app in both] == [[r] for r in routers]
    for app in both:
        app.proc.send_signal(signal.SIGINT)
        assert app.proc.wait(timeout=60) == 0


def test_shared_uses_the_router_already_listening(tmp_path: Path, router: str, launched) -> None:  # type: ignore[no-untyped-def]
    app = launched(str(one_host_app(tmp_path, router, ticks=5)), "--shared")
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(r"using the router already listening on")
