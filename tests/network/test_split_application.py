"""One application split over two machines (network namespaces) through a router: same result as on one."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from tests.modules.apps import launch_app
from tests.network.apps import APP, HUB, PLACEMENT, SETS, split_app
from tests.network.lab import Lab
from tests.network.profiles import make_certs, profile, write_profile

pytestmark = [pytest.mark.netns, pytest.mark.slow]


def run_split(lab: Lab, app: Path, out: Path) -> tuple[str, str]:
    """Launch host A and host B's shares at once; A's controller ends the run, then B is stopped (SIGINT)."""
    args = ["launch", str(app), "--out", str(out), *(a for s in SETS for a in ("--set", s))]
    launch_a = lab.tmw("A", *args, "--host", "A", log="launch-A.log")
    launch_b = lab.tmw("B", *args, "--host", "B", log="launch-B.log")
    code_a = launch_a.wait(timeout=90)
    assert code_a == 0, lab.log(launch_a)[-4000:]
    assert lab.wait_log(launch_b, r"all modules alive", timeout=5), lab.log(launch_b)[-4000:]
    code_b = lab.stop(launch_b)
    log_a, log_b = lab.log(launch_a), lab.log(launch_b)
    assert code_b == 0, log_b[-4000:]
    return log_a, log_b


def check_same_run(results: dict[str, Any], reference: dict[str, Any], log_b: str) -> None:
    assert results["reason"] == "step budget of 6 spent"
    assert len(results["steps"]) == 6
    for live, ref in zip(results["steps"], reference["steps"], strict=True):
        assert live == ref, f"step {ref['step']}"  # decisions, taps and poses, every field
    assert results["total_taps"] == reference["total_taps"]
    # Host B's modules stopped on its launcher's SIGINT, none killed.
    assert "SIGINT: stopping the application" in log_b
    assert "killing it" not in log_b
    for name in (n for n, host in PLACEMENT.items() if host == "B"):
        assert re.search(rf"^\s*tmw \|\s+{name}\s+stopped\s+pid \d+ exit code 0", log_b, re.MULTILINE), log_b


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The same application and parameters on one host (loopback)."""
    return launch_app(APP, tmp_path_factory.mktemp("single"), *SETS)


def test_split_over_a_lab_router_matches_one_host(
    lab: Lab, tmp_path: Path, reference: dict[str, Any]
) -> None:
    lab_profile = profile("lab.yaml")
    assert lab_profile["connect"] == [f"tcp/{HUB}"]
    app = split_app(
        tmp_path,
        {"A": lab_profile, "B": lab_profile},
        router={"host": "A", "listen": [f"tcp/{HUB}"]},
    )
    out = tmp_path / "out"
    log_a, log_b = run_split(lab, app, out)
    assert f"router started on tcp/{HUB}" in log_a
    check_same_run(json.loads((out / "results.json").read_text()), reference, log_b)


def test_split_over_the_secured_router_matches_one_host(
    lab: Lab, tmp_path: Path, reference: dict[str, Any]
) -> None:
    certs = make_certs(tmp_path / "certs")
    router_profile = write_profile(tmp_path, "secure-router.yaml", certs)
    # The launcher would start a plain router; the secured one is started by hand (see operations.md).
    router = lab.router("A", "--network", str(router_profile), "--listen", f"tls/{HUB}")
    app = split_app(
        tmp_path,
        {"A": profile("secure-controller.yaml", certs), "B": profile("secure-robot.yaml", certs)},
        router=None,
    )
    out = tmp_path / "out"
    _, log_b = run_split(lab, app, out)
    check_same_run(json.loads((out / "results.json").read_text()), reference, log_b)
    assert lab.stop(router) == 0
