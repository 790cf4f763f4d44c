"""Running application files from tests: a private router port and namespace each, ended by PID."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tactile_mw.network import NetworkConfig
from tests.conftest import REPO, free_port


@dataclass
class RunningApp:
    """A `tmw launch` process on its own router and namespace; its output goes to ``out/launch.log``."""

    proc: subprocess.Popen[bytes]
    out: Path
    endpoint: str
    namespace: str

    @property
    def log(self) -> str:
        return (self.out / "launch.log").read_text()

    def network(self) -> NetworkConfig:
        return NetworkConfig(connect=[self.endpoint], namespace=self.namespace, connect_timeout_s=20)

    def wait(self, timeout: float) -> int:
        """The launcher's exit code; on timeout it is stopped (SIGINT) and the test fails with its log."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGINT)  # the launcher stops its modules on SIGINT
            self.proc.wait(timeout=15)
            raise AssertionError("the application did not finish:\n" + self.log[-4000:]) from None

    def results(self) -> dict[str, Any]:
        return json.loads((self.out / "results.json").read_text())  # type: ignore[no-any-return]


@contextlib.contextmanager
def running_app(app: Path, out: Path, *sets: str, record: Path | None = None) -> Iterator[RunningApp]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"t{uuid.uuid4().hex[:8]}"
    args = [
        "--set",
        f"router.listen=[{endpoint}]",
        "--set",
        f"network.namespace={namespace}",
        "--out",
        str(out),
    ]
    for item in sets:
        args += ["--set", item]
    if record is not None:
        args += ["--record", str(record)]
    out.mkdir(parents=True, exist_ok=True)
    with (out / "launch.log").open("w") as sink:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(app), *args],
            cwd=REPO,
            stdout=sink,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        try:
            yield RunningApp(proc, out, endpoint, namespace)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=5)


def launch_app(
    app: Path, out: Path, *sets: str, timeout: float = 60, record: Path | None = None
) -> dict[str, Any]:
    """Run an application file to its end; its results.json."""
    with running_app(app, out, *sets, record=record) as run:
        code = run.wait(timeout)
        assert code == 0, run.log[-4000:]
        return run.results()
