"""One `tmw launch` on one machine runs an application over three (network namespaces) through the
daemons of its hosts: the same result as on one host; a launcher whose machine drops off the network has
its processes stopped by the daemons."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.conftest import all_gone
from tests.modules.apps import launch_app
from tests.network.apps import (
    APP,
    PLACEMENT,
    PLACEMENT3,
    SETS,
    lab_profiles,
    split_app,
    start_daemons,
    three_host_app,
)
from tests.network.lab import Lab
from tests.network.profiles import make_certs, profile, write_profile

pytestmark = [pytest.mark.netns, pytest.mark.slow]

TLS_HUB = "tls/10.77.0.1:7447"
# A first step starved of CPU for the controller's stall_s (5 s) on a loaded machine is retried, which
# changes the taps after it; the comparison is of the middleware, so both sides get a minute.
SETS = (*SETS, "modules.controller.config.stall_s=60")


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The same application and parameters on one host (loopback)."""
    return launch_app(APP, tmp_path_factory.mktemp("single"), *SETS)


def test_one_launch_over_three_hosts_matches_one_host(
    lab3: Lab, tmp_path: Path, reference: dict[str, Any]
) -> None:
    network = lab_profiles(tmp_path)
    daemons = start_daemons(lab3, network)
    out = tmp_path / "out"
    args = ["launch", str(three_host_app(tmp_path)), "--out", str(out), "--network", str(network)]
    launch = lab3.tmw("C", *args, *(a for s in SETS for a in ("--set", s)), log="launch.log")
    assert launch.wait(timeout=180) == 0, lab3.log(launch)[-4000:]
    log = lab3.log(launch)
    assert "daemons of A, B, C found" in log
    for name, host in PLACEMENT3.items():
        assert re.search(rf"{name} alive on {host} \(pid \d+\)", log), name
        assert re.search(rf"^\s*{name} \| ", log, re.MULTILINE), name  # its lines, from its host
        assert re.search(
            rf"^\s*tmw \|\s+{name}\s+(stopped|finished)\s+pid \d+ exit code 0", log, re.MULTILINE
        )
    assert "killing it" not in log
    results = json.loads((out / "results.json").read_text())
    assert results["reason"] == "step budget of 6 spent"
    for live, ref in zip(results["steps"], reference["steps"], strict=True):
        assert live == ref, f"step {ref['step']}"  # decisions, taps and poses, every field
    assert results["total_taps"] == reference["total_taps"]
    for daemon in daemons.values():
        assert daemon.poll() is None, lab3.log(daemon)  # the daemons serve on after the launch


def test_the_daemons_stop_a_launch_whose_machine_left_the_network(lab3: Lab, tmp_path: Path) -> None:
    network = lab_profiles(tmp_path, lease_ms=2000)  # the launcher's machine is seen gone after 2 s
    daemons = start_daemons(lab3, network)
    app = three_host_app(tmp_path)
    data = yaml.safe_load(app.read_text())
    for entry in data["modules"].values():
        entry["host"] = "A" if entry["host"] == "C" else entry["host"]  # nothing on the launcher's own host
    app.write_text(yaml.safe_dump(data, sort_keys=False))
    args = ["launch", str(app), "--out", str(tmp_path / "out"), "--network", str(network)]
    launch = lab3.tmw("C", *args, "--set", "params.max_steps=1000", log="launch.log")
    assert lab3.wait_log(launch, r"all modules alive", timeout=120), lab3.log(launch)[-4000:]
    pids = [int(p) for p in re.findall(r"alive on \w+ \(pid (\d+)\)", lab3.log(launch))]
    assert len(pids) == 6
    lab3.unplug("C")
    assert all_gone(pids, timeout=30), lab3.log(daemons["A"]) + lab3.log(daemons["B"])
    for host in ("A", "B"):
        assert "its launcher is gone" in lab3.log(daemons[host])


def test_under_the_secured_profile_only_a_login_that_may_launch_starts_processes(
    lab: Lab, tmp_path: Path, reference: dict[str, Any]
) -> None:
    certs = make_certs(tmp_path / "certs")
    router = lab.router(
        "A", "--network", str(write_profile(tmp_path, "secure-router.yaml", certs)), "--listen", TLS_HUB
    )
    controller = write_profile(tmp_path, "secure-controller.yaml", certs)
    robot = write_profile(tmp_path, "secure-robot.yaml", certs)
    # Daemons named after their machines' logins, as the list's daemon rules expect.
    daemons = {
        "controller": lab.tmw(
            "A", "daemon", "--host", "controller", "--network", str(controller), log="d-c.log"
        ),
        "robot": lab.tmw("B", "daemon", "--host", "robot", "--network", str(robot), log="d-r.log"),
    }
    for proc in daemons.values():
        assert lab.wait_log(proc, r"serving launches", timeout=60), lab.log(proc)
    app = split_app(
        tmp_path,
        {
            "controller": profile("secure-controller.yaml", certs),
            "robot": profile("secure-robot.yaml", certs),
        },
        router=None,
        placement={name: "controller" if host == "A" else "robot" for name, host in PLACEMENT.items()},
    )
    out = tmp_path / "out"
    sets = [a for s in SETS for a in ("--set", s)]
    # The robot's login may not launch: its request is refused by the router, nothing starts.
    refused = lab.run("B", "launch", str(app), "--out", str(out), "--network", str(robot), *sets, timeout=90)
    assert refused.returncode == 1, refused.stdout[-3000:]
    assert "access control does not let this login launch" in refused.stdout
    assert "started pid" not in lab.log(daemons["robot"]) + lab.log(daemons["controller"])
    # The controller's may, from its own machine: the whole application, the same run as on one host.
    launch = lab.tmw(
        "A", "launch", str(app), "--out", str(out), "--network", str(controller), *sets, log="l.log"
    )
    assert launch.wait(timeout=180) == 0, lab.log(launch)[-4000:]
    results = json.loads((out / "results.json").read_text())
    for live, ref in zip(results["steps"], reference["steps"], strict=True):
        assert live == ref, f"step {ref['step']}"
    assert lab.stop(router) == 0
