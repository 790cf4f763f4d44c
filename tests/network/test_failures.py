"""Failures across machines: nothing listening, a host that vanishes (lease), with bounded waits."""

from __future__ import annotations

import json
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


def test_a_host_that_vanishes_is_seen_gone_after_its_lease(lab: Lab, tmp_path: Path) -> None:
    """A pulled cable closes no connection: the hub drops the host when its lease (here 2 s) runs out."""
    lease_ms = 2000
    namespace = f"t{uuid.uuid4().hex[:8]}"
    router = lab.router(
        "A", "--network", str(write_profile(tmp_path, "lab-router.yaml")), "--listen", f"tcp/{HUB}"
    )
    hub = str(write_profile(tmp_path, "lab.yaml"))
    folder = tmp_path / "short-lease"
    folder.mkdir()
    short = write_profile(folder, "lab.yaml", zenoh={"transport/link/tx/lease": lease_ms})
    ticker = lab.tmw(
        "B", "run", "ticker", "--network", str(short), "--namespace", namespace, log="ticker.log"
    )
    assert lab.wait_log(ticker, r"ticker running", timeout=20), lab.log(ticker)
    deadline = time.monotonic() + 10
    while "ticker" not in alive_on_a(lab, hub, namespace) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert "ticker" in alive_on_a(lab, hub, namespace)
    lab.unplug("B")
    unplugged = time.monotonic()
    deadline = unplugged + 15
    while "ticker" in alive_on_a(lab, hub, namespace) and time.monotonic() < deadline:
        time.sleep(0.2)
    gone_after = time.monotonic() - unplugged
    assert "ticker" not in alive_on_a(lab, hub, namespace), "the hub still lists a host that vanished"
    # Not at once (no connection was closed), but within the lease plus a listing or two (about a second
    # each): far under Zenoh's default 10 s lease, which takes about 9 s here.
    assert lease_ms / 2000 < gone_after < lease_ms / 1000 + 4.0, f"seen gone after {gone_after:.1f} s"
    lab.stop(ticker, timeout=3.0)  # its link is gone; it is ended either way, by PID
    assert lab.stop(router) == 0
