"""Shared fixtures: a loopback router per test, unique namespaces, and processes ended by PID."""

from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import pytest
import zenoh

from tactile_mw.network import NetworkConfig, open_session

REPO = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_until(predicate: Callable[[], object], timeout: float, interval: float = 0.02) -> bool:
    """Poll ``predicate`` until true or ``timeout``; bounded in time, returns whether it held."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


@pytest.fixture
def router() -> Iterator[str]:
    """An in-process Zenoh router on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session: zenoh.Session = open_session(NetworkConfig(mode="router", listen=[endpoint], connect=[]))
    try:
        yield endpoint
    finally:
        session.close()


@pytest.fixture
def network(router: str) -> NetworkConfig:
    return NetworkConfig(connect=[router], namespace=f"t{uuid.uuid4().hex[:8]}")


class Processes:
    """Starts ``tmw`` sub-commands as real processes and ends every one of them by PID."""

    def __init__(self, network: NetworkConfig) -> None:
        self.network = network
        self.started: list[subprocess.Popen[str]] = []

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["TMW_CONNECT"] = ",".join(self.network.connect)
        env["TMW_NAMESPACE"] = self.network.namespace
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def tmw(self, *args: str, **kwargs: object) -> subprocess.Popen[str]:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tactile_mw.cli.main", *args],
            cwd=REPO,
            env=self.env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            **kwargs,  # type: ignore[call-overload]
        )
        self.started.append(proc)
        return proc

    def run_tool(self, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "tactile_mw.cli.main", *args],
            cwd=REPO,
            env=self.env(),
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )

    def end_all(self) -> None:
        for proc in self.started:
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
            try:
                proc.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)


@pytest.fixture
def processes(network: NetworkConfig) -> Iterator[Processes]:
    procs = Processes(network)
    try:
        yield procs
    finally:
        procs.end_all()


class LaunchedApp:
    """A `tmw launch` process whose output is read line by line on a thread, ended by PID."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tactile_mw.cli.main", "launch", *args],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        self.lines: list[str] = []
        self._new: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            self._new.put(line.rstrip())

    def wait_line(self, pattern: str, timeout: float = 30.0) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        for line in list(self.lines):
            if m := re.search(pattern, line):
                return m
        while time.monotonic() < deadline:
            try:
                line = self._new.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            if m := re.search(pattern, line):
                return m
        raise AssertionError(f"no line matching {pattern!r} in:\n" + "\n".join(self.lines))

    def pids(self) -> dict[str, int]:
        found = {}
        for line in self.lines:
            if m := re.search(r"(\w+) alive \(pid (\d+)\)", line):
                found[m.group(1)] = int(m.group(2))
            if m := re.search(r"router started on .* \(pid (\d+)\)", line):
                found["router"] = int(m.group(1))
        return found

    def end(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        self._reader.join(timeout=10)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        for pid in self.pids().values():
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def alive(pid: int) -> bool:
    """Whether a process runs (a zombie, reaped later by init, does not count)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie child of an exited launcher is reaped by init; treat it as gone.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def all_gone(pids: Iterable[int], timeout: float = 10.0) -> bool:
    """Wait (bounded) until none of ``pids`` runs any more."""
    pids = list(pids)
    return wait_until(lambda: not any(alive(pid) for pid in pids), timeout, interval=0.05)
