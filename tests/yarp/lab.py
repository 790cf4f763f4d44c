"""A private network namespace for tests against real YARP: a name server, ports and tools, on loopback.

YARP ports and ``yarpserver`` bind 0.0.0.0 whatever they are told, and the name server joins a multicast
group: in a namespace of their own (``ip netns add``, ``lo`` up and nothing else) all of it stays on that
namespace's loopback, and fixed ports (the name server's 10000) collide with nothing. Every process runs
under ``ip netns exec`` (which execs, so the PID is the process's own), logs to a file in the test's
folder, and is ended by its PID in :meth:`YarpLab.close`; the namespace is deleted there too. YARP finds
the name server through the config folder the lab gives every process (``YARP_CONFIG_HOME``).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from tests.conftest import REPO
from tests.network.lab import Lab, spawn_logged

STOP_S = 5.0
START_S = 30.0  # a process's start-up on a loaded 2-core machine
BIN = Path(sys.executable).parent
YARP_TOOLS = ("yarp", "yarpserver")


def yarp_tool(name: str) -> str | None:
    """The path of a YARP executable (``yarp``, ``yarpserver``): the binary inside the installed package
    first (the console script beside this Python runs it as a child, which a signal to the script's PID
    would not reach), then PATH."""
    try:
        import yarp
    except ImportError:
        return None
    packaged = Path(yarp.__file__).parent / "bin" / name
    if packaged.exists():
        return str(packaged)
    return shutil.which(name)


def yarp_unavailable_reason() -> str | None:
    """Why the YARP tests cannot run here, or None."""
    try:
        import yarp  # noqa: F401
    except ImportError as exc:
        return f"YARP's Python bindings are not installed ({exc}); run `make install-yarp`"
    for tool in YARP_TOOLS:
        if yarp_tool(tool) is None:
            return f"the `{tool}` executable is missing; run `make install-yarp`"
    if sys.platform != "linux":
        return "the YARP tests need Linux network namespaces"
    if os.geteuid() != 0:
        return "the YARP tests need root for a private network namespace (`ip netns add`)"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is missing; install it (apt-get install -y iproute2)"
    return None


class LabError(RuntimeError):
    """The namespace could not be made; the message says why."""


class Helper:
    """A process speaking JSON lines on stdin/stdout; its lines are read on a thread into a queue."""

    def __init__(self, proc: subprocess.Popen[str], name: str) -> None:
        self.proc = proc
        self.name = name
        self.events: list[dict[str, Any]] = []
        self._new: queue.Queue[dict[str, Any]] = queue.Queue()
        self._reader = threading.Thread(target=self._read, name=f"helper-{name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                event = {"event": "text", "text": line.rstrip()}
            self.events.append(event)
            self._new.put(event)

    def send(self, **message: Any) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(message) + "\n")
        self.proc.stdin.flush()

    def wait(self, event: str, timeout: float = 20.0, **match: Any) -> dict[str, Any]:
        """The next line (or an earlier unclaimed one) of kind ``event`` whose fields match ``match``."""
        deadline = time.monotonic() + timeout
        while True:
            for item in self.events:
                wanted = item.get("event") == event and not item.get("_claimed")
                if wanted and all(item.get(k) == v for k, v in match.items()):
                    item["_claimed"] = True
                    return item
            remaining = deadline - time.monotonic()
            if remaining <= 0 or (self.proc.poll() is not None and self._new.empty()):
                raise AssertionError(f"{self.name}: no {event} {match or ''} in {timeout:g} s: {self.events}")
            with contextlib.suppress(queue.Empty):
                self._new.get(timeout=min(remaining, 0.2))

    def of(self, event: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e.get("event") == event]

    def request(self, event: str, timeout: float = 20.0, **message: Any) -> dict[str, Any]:
        self.send(**message)
        return self.wait(event, timeout)


class YarpLab:
    """One namespace ``tmwy<id>`` with loopback up; YARP and tactile-mw processes inside it."""

    def __init__(self, workdir: Path) -> None:
        self.netns = f"tmwy{uuid.uuid4().hex[:8]}"
        self.workdir = workdir
        self.config_home = workdir / "yarp-config"
        self.config_home.mkdir(parents=True, exist_ok=True)
        self.started: list[tuple[subprocess.Popen[str], Path]] = []
        self._made = False

    def make(self) -> None:
        for args in (("netns", "add", self.netns), ("-n", self.netns, "link", "set", "lo", "up")):
            result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=False)
            if result.returncode != 0:
                raise LabError(f"`ip {' '.join(args)}` failed: {result.stderr.strip()}")
            self._made = True

    def close(self) -> None:
        for proc, _ in reversed(self.started):
            self.stop(proc)
        if self._made:
            subprocess.run(
                ["ip", "netns", "delete", self.netns], capture_output=True, timeout=10, check=False
            )
            self._made = False

    # -- processes ----------------------------------------------------------------------------------
    def env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith(("TMW_", "YARP_"))}
        env.update(
            PYTHONUNBUFFERED="1",
            YARP_CONFIG_HOME=str(self.config_home),
            YARP_DATA_HOME=str(self.workdir / "yarp-data"),
            YARP_CONFIG_DIRS=str(self.config_home),
            YARP_DATA_DIRS=str(self.workdir / "yarp-data"),
            PATH=f"{BIN}:{env.get('PATH', '')}",
        )
        return env

    def _argv(self, argv: tuple[str, ...]) -> list[str]:
        first = (yarp_tool(argv[0]) or argv[0]) if argv[0] in YARP_TOOLS else argv[0]
        return ["ip", "netns", "exec", self.netns, first, *argv[1:]]

    def start(self, log: str, *argv: str) -> subprocess.Popen[str]:
        """A process in the namespace, its output in ``workdir/LOG``."""
        path = self.workdir / log
        proc = spawn_logged(self._argv(argv), path, self.env())
        self.started.append((proc, path))
        return proc

    def helper(self, log: str, module: str, *args: str) -> Helper:
        """``python -m MODULE ARGS`` in the namespace, on JSON lines (stderr to ``workdir/LOG``)."""
        path = self.workdir / log
        proc = spawn_logged(self._argv((sys.executable, "-m", module, *args)), path, self.env(), talk=True)
        self.started.append((proc, path))
        return Helper(proc, log)

    def run(
        self, *argv: str, timeout: float = 30.0, stdin: str | None = None
    ) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            self._argv(argv),
            cwd=REPO,
            env=self.env(),
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            input=stdin,
        )

    def tmw(self, log: str, *args: str) -> subprocess.Popen[str]:
        return self.start(log, sys.executable, "-m", "tactile_mw.cli.main", *args)

    def run_tmw(self, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
        return self.run(sys.executable, "-m", "tactile_mw.cli.main", *args, timeout=timeout)

    def log(self, proc: subprocess.Popen[str]) -> str:
        for started, path in self.started:
            if started is proc:
                return path.read_text()
        raise KeyError(proc.pid)

    def log_of(self, helper: Helper) -> str:
        return self.log(helper.proc)

    def wait_log(self, proc: subprocess.Popen[str], pattern: str, timeout: float = START_S) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        while True:
            if m := re.search(pattern, self.log(proc), re.MULTILINE):
                return m
            if proc.poll() is not None or time.monotonic() > deadline:
                if m := re.search(pattern, self.log(proc), re.MULTILINE):
                    return m
                raise AssertionError(f"no line matching {pattern!r}:\n{self.log(proc)}")
            time.sleep(0.05)

    @staticmethod
    def stop(proc: subprocess.Popen[str], timeout: float = STOP_S) -> int:
        """SIGINT, wait up to ``timeout``, then SIGKILL, all by PID; the exit code."""
        Lab.stop(proc, timeout)
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        return proc.returncode

    # -- YARP ---------------------------------------------------------------------------------------
    def yarpserver(self, log: str = "yarpserver.log") -> subprocess.Popen[str]:
        """A name server, returned once it answers (``yarp detect``)."""
        proc = self.start(log, "yarpserver", "--write")
        self.wait_name_server(proc)
        return proc

    def wait_name_server(self, server: subprocess.Popen[str], timeout: float = START_S) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if server.poll() is not None:
                raise AssertionError(f"yarpserver exited:\n{self.log(server)}")
            if self.run("yarp", "detect", timeout=10).returncode == 0:
                return
            time.sleep(0.2)
        raise AssertionError(f"yarpserver did not answer in {timeout:g} s:\n{self.log(server)}")

    def port_exists(self, name: str) -> bool:
        return self.run("yarp", "exists", name, timeout=10).returncode == 0

    def wait_port(self, name: str, timeout: float = START_S) -> None:
        deadline = time.monotonic() + timeout
        while not self.port_exists(name):
            if time.monotonic() > deadline:
                raise AssertionError(f"YARP port {name} did not appear in {timeout:g} s")
            time.sleep(0.2)
