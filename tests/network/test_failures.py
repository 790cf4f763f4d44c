"""Failures across machines: nothing listening, a host that vanishes (lease), with bounded waits."""

from __future__ import annotations

import json
import signal
import time
import uuid
from pathlib import Path

import pytest

from tests.network.apps import HUB, split_app
from tests.network.lab import CONNECT_TIMEOUT_S, START_UP_S, UNREACHABLE, Lab, last_error, timed_runs
from tests.network.profiles import make_certs, profile, write_profile

LAUNCH_WAIT_S = 20.0  # how long `tmw launch` waits for its router before giving up

pytestmark = [pytest.mark.netns, pytest.mark.slow]


def test_no_listener_fails_with_a_clear_message_not_a_hang(lab: Lab, tmp_path: Path) -> None:
    lab_profile = str(write_profile(tmp_path, "lab.yaml"))
    certs = make_certs(tmp_path / "certs")
    robot = str(write_profile(tmp_path, "secure-robot.yaml", certs))
    app = split_app(tmp_path, {"A": profile("lab.yaml"), "B": profile("lab.yaml")}, router=None)
    nobody = "tcp/10.77.0.99:7447"  # an address no host has: the connection attempt gets no answer at all
    runs = {
        "list, lab hub down": ("B", "list", "--network", lab_profile),
        "list, secured hub down": ("B", "list", "--network", robot),
        "list, no such host": ("B", "list", "--network", lab_profile, "--connect", nobody),
        "run a module, hub down": ("B", "run", "ticker", "--network", lab_profile),
        "launch host B, hub down": ("B", "launch", str(app), "--host", "B"),
    }
    results = timed_runs(lab, runs, timeout=LAUNCH_WAIT_S + 3 * CONNECT_TIMEOUT_S + START_UP_S)
    for name, (result, seconds) in results.items():
        error = last_error(result)
        where = nobody if "no such host" in name else HUB
        assert result.returncode == 1, f"{name}: {result.stdout[-2000:]} {result.stderr[-2000:]}"
        assert error.startswith("error: ") and UNREACHABLE in error and where in error, f"{name}: {error}"
        limit = CONNECT_TIMEOUT_S + START_UP_S
        if name.startswith("launch"):
            limit += LAUNCH_WAIT_S + CONNECT_TIMEOUT_S  # it retries until its wait is over
        assert seconds < limit, f"{name}: failed after {seconds:.1f} s"


def alive_on_a(lab: Lab, network: str, namespace: str) -> set[str]:
    listing = lab.run(
        "A", "list", "--json", "--timeout", "0.5", "--network", network, "--namespace", namespace
    )
    assert listing.returncode == 0, listing.stderr
    return set(json.loads(listing.stdout))


def wait_listed(lab: Lab, network: str, namespace: str, name: str, listed: bool, timeout: float) -> float:
    """Poll `tmw list` on A until ``name`` is (or is no longer) listed; the seconds it took (bounded)."""
    start = time.monotonic()
    while (name in alive_on_a(lab, network, namespace)) != listed and time.monotonic() < start + timeout:
        time.sleep(0.2)
    assert (name in alive_on_a(lab, network, namespace)) == listed, f"{name} listed: {not listed}"
    return time.monotonic() - start


def test_a_crash_is_seen_at_once_and_a_vanished_host_after_its_lease(lab: Lab, tmp_path: Path) -> None:
    """A crash closes its connection: the hub sees it at once. A pulled cable closes nothing: the hub
    drops the host when its lease (here 2 s) runs out."""
    lease_ms = 2000
    namespace = f"t{uuid.uuid4().hex[:8]}"
    router = lab.router(
        "A", "--network", str(write_profile(tmp_path, "lab-router.yaml")), "--listen", f"tcp/{HUB}"
    )
    hub = str(write_profile(tmp_path, "lab.yaml"))
    folder = tmp_path / "short-lease"
    folder.mkdir()
    short = str(write_profile(folder, "lab.yaml", zenoh={"transport/link/tx/lease": lease_ms}))
    tickers = {
        name: lab.tmw(
            "B",
            "run",
            "ticker",
            "--name",
            name,
            "--network",
            network,
            "--namespace",
            namespace,
            log=f"{name}.log",
        )
        for name, network in (("crashes", hub), ("vanishes", short))
    }
    for name, proc in tickers.items():
        assert lab.wait_log(proc, rf"{name} running", timeout=20), lab.log(proc)
        wait_listed(lab, hub, namespace, name, listed=True, timeout=10)
    tickers["crashes"].send_signal(signal.SIGKILL)
    crash_seen_after = wait_listed(lab, hub, namespace, "crashes", listed=False, timeout=15)
    assert crash_seen_after < 3.0, f"a crash was seen after {crash_seen_after:.1f} s (the lease is 10 s)"
    lab.unplug("B")
    gone_after = wait_listed(lab, hub, namespace, "vanishes", listed=False, timeout=15)
    # Not at once (no connection was closed), but within the lease plus a listing or two (about a second
    # each): far under Zenoh's default 10 s lease, which takes about 9 s here.
    assert lease_ms / 2000 < gone_after < lease_ms / 1000 + 4.0, f"seen gone after {gone_after:.1f} s"
    lab.stop(tickers["vanishes"], timeout=3.0)  # its link is gone; it is ended either way, by PID
    assert lab.stop(router) == 0
