"""`tmw sweep`: one application over a grid of parameters, results gathered in a table."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import uuid
from pathlib import Path

from tests.conftest import REPO, free_port


def test_sweep_runs_every_combination_and_tabulates_results(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    args = [
        sys.executable,
        "-m",
        "tactile_mw.cli.main",
        "sweep",
        str(REPO / "configs" / "contour_following.yaml"),
    ]
    args += ["--vary", "params.alpha=0,1.0", "--set", "params.strategy=smc1", "--set", "params.max_steps=3"]
    args += ["--plot", "angle_error_deg,reaction_time_taps"]
    args += ["--set", f"router.listen=[tcp/127.0.0.1:{free_port()}]"]
    args += ["--set", f"network.namespace=s{uuid.uuid4().hex[:8]}", "--out", str(out)]
    done = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = json.loads((out / "sweep.json").read_text())
    assert [(r["run"], r["params.alpha"], r["exit_code"]) for r in rows] == [
        ("alpha-0", 0, 0),
        ("alpha-1.0", 1.0, 0),
    ]
    assert all(r["reason"] == "step budget of 3 spent" and r["angle_error_deg"] is not None for r in rows)
    table = (out / "sweep.md").read_text()
    assert table.count("\n") == 4 and "angle_error_deg" in table
    assert (out / "alpha-1.0" / "contour.png").is_file()
    assert (out / "sweep.png").stat().st_size > 5_000


def test_a_parallel_sweep_runs_at_once_each_on_a_router_of_its_own(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    args = [
        sys.executable,
        "-m",
        "tactile_mw.cli.main",
        "sweep",
        str(REPO / "configs" / "contour_following.yaml"),
    ]
    args += [
        "--vary",
        "params.seed=1,2,3",
        "--set",
        "params.max_steps=2",
        "--parallel",
        "3",
        "--out",
        str(out),
    ]
    started = time.monotonic()
    done = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=300, check=False)
    wall = time.monotonic() - started
    assert done.returncode == 0, done.stdout + done.stderr
    rows = json.loads((out / "sweep.json").read_text())
    assert [(r["run"], r["exit_code"], r["reason"]) for r in rows] == [
        (f"seed-{seed}", 0, "step budget of 2 spent") for seed in (1, 2, 3)
    ]
    routers = {
        re.search(r"router started on (\S+)", (out / r["run"] / "launch.log").read_text()).group(1)  # type: ignore[union-attr]
        for r in rows
    }
    assert len(routers) == 3  # no port configured by hand, none shared
    assert wall < sum(r["seconds"] for r in rows)  # they overlapped
