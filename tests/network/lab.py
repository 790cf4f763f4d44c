"""A lab of two "machines" on this one: network namespaces joined by a veth pair, made and removed by tests.

Host ``A`` (the hub and controller machine) is ``10.77.0.1``, host ``B`` (the robot machine) is
``10.77.0.2``: the addresses the profiles in ``configs/network/`` name, so tests use them as shipped. A lab
of three (``Lab(..., hosts=("A", "B", "C"))``, C at ``10.77.0.3``) joins them on a bridge in a fourth
namespace, the switch. Each
namespace has its own network stack, so fixed ports cannot collide with this machine's or another test's.
Every process is started with ``ip netns exec`` and ended by its PID; the namespaces are deleted in
``close()``, which the fixture calls in ``finally``.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from tests.conftest import REPO

ADDRESSES = {"A": "10.77.0.1", "B": "10.77.0.2"}
THIRD = {"C": "10.77.0.3"}
PREFIX = 24
STOP_S = 10.0
REFUSED = "is up but did not accept this session"
UNREACHABLE = "could not reach a router at"
CONNECT_TIMEOUT_S = 5.0  # the secured and lab profiles' connect_timeout_s
START_UP_S = 4.0  # a tmw process's own start-up, on a loaded 2-core machine


class NetnsUnavailable(RuntimeError):
    """Network namespaces cannot be made here; the message says why (the fixture skips with it)."""


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=False)


def _check(result: subprocess.CompletedProcess[str], what: str) -> None:
    if result.returncode != 0:
        raise NetnsUnavailable(f"`ip {what}` failed: {result.stderr.strip() or result.stdout.strip()}")


def _veth(ns: str, name: str, peer_ns: str, peer_name: str) -> None:
    """A veth pair: ``name`` in namespace ``ns``, ``peer_name`` in ``peer_ns``."""
    args = ("link", "add", "name", name, "netns", ns, "type", "veth", "peer", "name", peer_name)
    _check(_ip(*args, "netns", peer_ns), f"link add veth {ns}/{name} {peer_ns}/{peer_name}")


def netns_unavailable_reason() -> str | None:
    """Why namespaces cannot work here, or None if they may."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (`ip netns add`); run the tests as root"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is missing; install it (apt-get install -y iproute2)"
    return None


class Lab:
    """Two namespaces ``tmw<id>a``/``tmw<id>b`` with ``eth0`` each on a veth pair; processes in them."""

    def __init__(self, workdir: Path, hosts: tuple[str, ...] = tuple(ADDRESSES)) -> None:
        self.id = uuid.uuid4().hex[:8]
        self.addresses = {host: {**ADDRESSES, **THIRD}[host] for host in hosts}
        self.netns = {host: f"tmw{self.id}{host.lower()}" for host in hosts}
        self.workdir = workdir
        self.started: list[tuple[subprocess.Popen[str], Path]] = []
        self._made: list[str] = []

    # -- namespaces ---------------------------------------------------------------------------------
    def make(self) -> None:
        for ns in self.netns.values():
            _check(_ip("netns", "add", ns), f"netns add {ns}")
            self._made.append(ns)
            _check(_ip("-n", ns, "link", "set", "lo", "up"), f"-n {ns} link set lo up")
        if len(self.netns) == 2:
            _veth(self.netns["A"], "eth0", self.netns["B"], "eth0")
        else:
            self._switch()
        for host, address in self.addresses.items():
            ns = self.netns[host]
            _check(_ip("-n", ns, "addr", "add", f"{address}/{PREFIX}", "dev", "eth0"), f"-n {ns} addr add")
            _check(_ip("-n", ns, "link", "set", "eth0", "up"), f"-n {ns} link set eth0 up")

    def _switch(self) -> None:
        """A bridge in namespace ``tmw<id>s`` with a veth pair to each host's ``eth0``."""
        switch = f"tmw{self.id}s"
        _check(_ip("netns", "add", switch), f"netns add {switch}")
        self._made.append(switch)
        _check(_ip("-n", switch, "link", "add", "br0", "type", "bridge"), "link add br0")
        _check(_ip("-n", switch, "link", "set", "br0", "up"), "link set br0 up")
        for host, ns in self.netns.items():
            port = f"p{host.lower()}"
            _veth(ns, "eth0", switch, port)
            _check(_ip("-n", switch, "link", "set", port, "master", "br0"), f"link set {port} master br0")
            _check(_ip("-n", switch, "link", "set", port, "up"), f"link set {port} up")

    def close(self) -> None:
        """End every process (SIGINT, then SIGKILL), then delete the namespaces."""
        for proc, _ in self.started:
            self.stop(proc, timeout=3.0)
        for ns in self._made:
            _ip("netns", "delete", ns)
        self._made.clear()

    def unplug(self, host: str) -> None:
        """Take host's link down: its packets vanish, as when a cable is pulled (no FIN, no RST)."""
        _check(_ip("-n", self.netns[host], "link", "set", "eth0", "down"), "link set eth0 down")

    # -- processes ----------------------------------------------------------------------------------
    def _command(self, host: str, args: tuple[str, ...]) -> list[str]:
        return ["ip", "netns", "exec", self.netns[host], sys.executable, "-m", "tactile_mw.cli.main", *args]

    @staticmethod
    def env() -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("TMW_")}
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def tmw(self, host: str, *args: str, log: str) -> subprocess.Popen[str]:
        """``tmw ARGS`` in host's namespace, its output in ``workdir/LOG``; `ip netns exec` execs, so
        the PID is the tmw process's own and signals reach it."""
        return self.spawn(self._command(host, args), log)

    def python(self, host: str, module: str, *args: str, log: str) -> subprocess.Popen[str]:
        """``python -m MODULE ARGS`` in host's namespace, talking over stdin and stdout (stderr to LOG)."""
        argv = ["ip", "netns", "exec", self.netns[host], sys.executable, "-m", module, *args]
        return self.spawn(argv, log, talk=True)

    def spawn(self, argv: list[str], log: str, *, talk: bool = False) -> subprocess.Popen[str]:
        proc = spawn_logged(argv, self.workdir / log, self.env(), talk=talk)
        self.started.append((proc, self.workdir / log))
        return proc

    def run(self, host: str, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
        """``tmw ARGS`` in host's namespace to its end (killed past ``timeout``)."""
        return subprocess.run(
            self._command(host, args),
            cwd=REPO,
            env=self.env(),
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            stdin=subprocess.DEVNULL,
        )

    def log(self, proc: subprocess.Popen[str]) -> str:
        for started, path in self.started:
            if started is proc:
                return path.read_text()
        raise KeyError(proc.pid)

    def wait_log(
        self, proc: subprocess.Popen[str], pattern: str, timeout: float = 20.0
    ) -> re.Match[str] | None:
        """Wait (bounded) for a line matching ``pattern`` in proc's log; None if it exited or timed out."""
        deadline = time.monotonic() + timeout
        while True:
            if m := re.search(pattern, self.log(proc), re.MULTILINE):
                return m
            if proc.poll() is not None or time.monotonic() > deadline:
                return re.search(pattern, self.log(proc), re.MULTILINE)
            time.sleep(0.05)

    def router(self, host: str, *args: str, log: str = "router.log") -> subprocess.Popen[str]:
        """``tmw router ARGS`` in host's namespace, returned once it listens."""
        proc = self.tmw(host, "router", *args, log=log)
        if self.wait_log(proc, r"router listening on", timeout=20.0) is None:
            raise AssertionError(f"the router did not start:\n{self.log(proc)}")
        return proc

    @staticmethod
    def stop(proc: subprocess.Popen[str], timeout: float = STOP_S) -> int:
        """SIGINT (what Ctrl-C sends), wait up to ``timeout``, then SIGKILL; the exit code."""
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        return proc.returncode


def spawn_logged(
    argv: list[str], path: Path, env: dict[str, str], *, talk: bool = False
) -> subprocess.Popen[str]:
    """``argv`` from the repository, its output in ``path``; with ``talk`` its stdin and stdout are piped to
    the test (JSON lines) and only stderr goes to ``path``. The caller ends it by its PID."""
    with path.open("w") as sink:
        return subprocess.Popen(
            argv,
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE if talk else sink,
            stderr=sink if talk else subprocess.STDOUT,
            stdin=subprocess.PIPE if talk else subprocess.DEVNULL,
            text=True,
        )


Timed = tuple[subprocess.CompletedProcess[str], float]


def timed_runs(lab: Lab, runs: dict[str, tuple[str, ...]], timeout: float = 40.0) -> dict[str, Timed]:
    """Run `tmw` commands (host first) at once, each bounded by ``timeout``; name -> (result, seconds)."""

    def one(host_args: tuple[str, ...]) -> Timed:
        start = time.monotonic()
        result = lab.run(host_args[0], *host_args[1:], timeout=timeout)
        return result, time.monotonic() - start

    with ThreadPoolExecutor(max_workers=len(runs)) as pool:
        futures = {name: pool.submit(one, args) for name, args in runs.items()}
        return {name: future.result() for name, future in futures.items()}


def last_error(result: subprocess.CompletedProcess[str]) -> str:
    lines = result.stderr.strip().splitlines()
    return lines[-1] if lines else ""
