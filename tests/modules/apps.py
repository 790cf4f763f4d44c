"""Running application files from tests: a private router port and namespace each, ended by PID."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

from tests.conftest import REPO, free_port


def launch_app(app: Path, out: Path, *sets: str, timeout: float = 60, record: Path | None = None) -> dict:  # type: ignore[type-arg]
    """Run an application file to its end on a private router and namespace; its results.json."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = [
        "--set", f"router.listen=[{endpoint}]",
        "--set", f"network.namespace=t{uuid.uuid4().hex[:8]}",
        "--out", str(out),
    ]  # fmt: skip
    for item in sets:
        args += ["--set", item]
    if record is not None:
        args += ["--record", str(record)]
    out.mkdir(parents=True, exist_ok=True)
    log = out / "launch.log"
    with log.open("w") as sink:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(app), *args],
            cwd=REPO,
            stdout=sink,
            stderr=subprocess.STDOUT,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)  # the launcher stops its modules on SIGINT
            proc.wait(timeout=15)
            raise AssertionError("the application did not finish:\n" + log.read_text()[-4000:]) from None
    assert code == 0, log.read_text()[-4000:]
    return json.loads((out / "results.json").read_text())
