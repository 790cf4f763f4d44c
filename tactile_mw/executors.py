"""Where the launcher's processes start: a local subprocess, or a process a host's daemon starts.

The launcher starts every process (module, router, recorder) through :class:`LocalExecutor` or
:class:`RemoteExecutor` and gets back a :class:`ProcessHandle`: a ``subprocess.Popen`` for a local one, a
:class:`RemoteProcess` for one on another host. Both read alike (``pid``, ``stdout`` lines, ``poll``,
``wait``, ``send_signal``, ``kill``), so supervision, restarts and the stop do not care where a process runs.

A remote process runs under ``tmw daemon --host NAME`` on its host (``tactile_mw.daemon``). The protocol,
over the launch's own Zenoh network, in the daemons' namespace ``_tmw``:

- every daemon announces itself as node ``daemon_<host>`` and serves RPC ``/daemon_<host>/rpc/<command>``
  (``start``, ``signal``, ``stop``, ``status``), so a router's access-control list can allow ``start`` to
  the logins that may launch and ``status`` to the others;
- a launcher announces itself as node ``launch_<id>`` for as long as it runs; a daemon stops every process
  of a launch whose token is gone (the launcher died, or its host did);
- a daemon publishes each process's output lines and then its exit code on
  ``_tmw/daemon_<host>/events/<launch>/<process>`` (one key per process, so they arrive in order).

Files the launcher hands a process (its config, network profile, the launch description) live in the
launcher's temporary folder; a remote process gets their text in the ``start`` request, and the daemon
writes them into a folder of its own. Checkpoint folders are the daemon's too.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar, Protocol

import zenoh
from pydantic import Field

from tactile_mw.discovery import NodeWatcher, node_token_key
from tactile_mw.errors import LaunchError, RpcError, RpcNoServer, RpcTimeout
from tactile_mw.messages import Message
from tactile_mw.rpc import RpcClient

#: The namespace daemons and launches announce themselves in (``tmw list`` shows it like any other).
DAEMON_NAMESPACE = "_tmw"
#: In a remote process's arguments, where its host's daemon puts the files and checkpoint folders.
FILES_MARK = "@FILES@"
STATE_MARK = "@STATE@"
#: How long a launcher waits for the daemons its application needs to be announced.
DAEMON_WAIT_S = 20.0
RPC_TIMEOUT_S = 10.0


def daemon_node(host: str) -> str:
    return f"daemon_{host}"


def launch_node(launch_id: str) -> str:
    return f"launch_{launch_id}"


def daemon_rpc_port(host: str) -> str:
    return f"/{daemon_node(host)}/rpc"


def events_key(host: str, launch_id: str, process: str) -> str:
    return f"{DAEMON_NAMESPACE}/{daemon_node(host)}/events/{launch_id}/{process}"


class DaemonRequest(Message):
    """A request to a daemon: start a process of a launch, signal one, stop a launch, report."""

    schema_name = "tmw.DaemonRequest"
    rpc_route_field: ClassVar[str] = "command"
    command: str
    launch: str = ""
    process: str = ""
    args: list[str] = Field(default_factory=list)
    files: dict[str, str] = Field(default_factory=dict)
    signal: int = 0


class DaemonReply(Message):
    schema_name = "tmw.DaemonReply"
    pid: int = 0
    text: str = ""
    data: Any = None


class ProcessHandle(Protocol):
    """What the launcher needs of a process it started: ``subprocess.Popen`` has it all."""

    pid: int
    returncode: int | Any

    @property
    def stdout(self) -> Any: ...

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...

    def send_signal(self, sig: int) -> None: ...

    def kill(self) -> None: ...


class LocalExecutor:
    """Processes on this machine: ``python -m tactile_mw.cli.main ARGS --parent-pid <launcher>``."""

    def __init__(self, python: str = sys.executable) -> None:
        self.python = python

    def spawn(self, args: list[str]) -> subprocess.Popen[str]:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        return subprocess.Popen(
            [self.python, "-m", "tactile_mw.cli.main", *args, "--parent-pid", str(os.getpid())],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            env=env,
            start_new_session=True,  # Ctrl-C in the terminal reaches the launcher only; it stops children
        )


class _Lines:
    """A remote process's output, line by line, ending when its exit has arrived."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[str | None] = queue.SimpleQueue()

    def put(self, line: str | None) -> None:
        self._queue.put(line)

    def __iter__(self) -> Iterator[str]:
        while True:
            line = self._queue.get()
            if line is None:
                return
            yield line + "\n"


class RemoteProcess:
    """A process a host's daemon started for this launch; reads like ``subprocess.Popen``."""

    def __init__(self, executor: RemoteExecutor, host: str, name: str, pid: int) -> None:
        self.executor = executor
        self.host = host
        self.name = name
        self.pid = pid
        self.returncode: int | None = None
        self.stdout = _Lines()
        self._exited = threading.Event()

    def _exit(self, code: int) -> None:
        if self._exited.is_set():
            return
        self.returncode = code
        self.stdout.put(None)
        self._exited.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._exited.wait(timeout):
            raise subprocess.TimeoutExpired(f"{self.name} on {self.host}", timeout or 0.0)
        return self.returncode if self.returncode is not None else -9

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            self.executor.signal(self, int(sig))

    def kill(self) -> None:
        self.send_signal(9)


class RemoteExecutor:
    """Processes started on other hosts by their daemons, for one launch.

    Made on the launcher's session once it is open: it announces the launch (``launch_<id>``), follows
    the daemons' announcements and the events of this launch's processes. A daemon that disappears ends
    its processes here with ``killed by SIGKILL``, so restart policies and the stop apply as to a crash.
    """

    def __init__(
        self, session: zenoh.Session, launch_id: str, hosts: list[str], roots: dict[str, Path]
    ) -> None:
        self.session = session
        self.launch_id = launch_id
        self.hosts = hosts
        self.roots = roots  # FILES_MARK / STATE_MARK -> the launcher's own folder for them
        self._lock = threading.Lock()
        self._processes: dict[tuple[str, str], RemoteProcess] = {}
        self._early: dict[tuple[str, str], list[dict[str, Any]]] = {}
        self._count = 0
        token_key = node_token_key(DAEMON_NAMESPACE, launch_node(launch_id))
        self._token = session.liveliness().declare_token(token_key)
        self._events = session.declare_subscriber(
            f"{DAEMON_NAMESPACE}/*/events/{launch_id}/*", self._on_event
        )
        self._watcher = NodeWatcher(session, DAEMON_NAMESPACE, self._on_node)
        self._clients = {
            host: RpcClient(
                session,
                f"{DAEMON_NAMESPACE}{daemon_rpc_port(host)}",
                daemon_rpc_port(host),
                DaemonRequest,
                DaemonReply,
                RPC_TIMEOUT_S,
            )
            for host in hosts
        }

    # -- announcements and events (Zenoh's threads: short) -------------------------------------------
    def _on_node(self, node: str, alive: bool) -> None:
        if alive or not node.startswith("daemon_"):
            return
        host = node[len("daemon_") :]
        with self._lock:
            gone = [p for (h, _), p in self._processes.items() if h == host]
        for proc in gone:
            proc.stdout.put(f"[the daemon of host {host} is gone]")
            proc._exit(-9)

    def _on_event(self, sample: zenoh.Sample) -> None:
        chunks = str(sample.key_expr).split("/")
        host, name = chunks[1][len("daemon_") :], chunks[-1]
        try:
            event = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            proc = self._processes.get((host, name))
            if proc is None:  # before start's reply arrived
                self._early.setdefault((host, name), []).append(event)
                return
        self._deliver(proc, event)

    @staticmethod
    def _deliver(proc: RemoteProcess, event: dict[str, Any]) -> None:
        if "line" in event:
            proc.stdout.put(str(event["line"]))
        elif "exit" in event:
            proc._exit(int(event["exit"]))

    # -- requests ------------------------------------------------------------------------------------
    def wait_for_daemons(self, timeout: float = DAEMON_WAIT_S) -> None:
        wanted = {daemon_node(h) for h in self.hosts}
        if not self._watcher.wait_for(lambda alive: wanted <= alive, timeout):
            missing = sorted(h for h in self.hosts if daemon_node(h) not in self._watcher.alive)
            raise LaunchError(
                f"no daemon announced for host(s) {', '.join(missing)} within {timeout:g} s: run "
                f"`tmw daemon --host NAME --network PROFILE` on each (on this launch's network)"
            )

    def _call(self, host: str, request: DaemonRequest) -> DaemonReply:
        try:
            return self._clients[host].call(request)
        except (RpcNoServer, RpcTimeout):
            if daemon_node(host) not in self._watcher.alive:
                raise LaunchError(f"the daemon of host {host} is gone") from None
            raise LaunchError(
                f"the daemon of host {host} is alive but nothing answered `{request.command}`: the router's "
                "access control does not let this login launch (see docs/operations.md, the security model)"
            ) from None
        except RpcError as exc:
            raise LaunchError(f"the daemon of host {host} refused `{request.command}`: {exc}") from None

    def _ship(self, args: list[str]) -> tuple[list[str], dict[str, str]]:
        """The arguments with the launcher's folders replaced by marks, and the text of the files named."""
        files: dict[str, str] = {}
        out = []
        for arg in args:
            shipped = arg
            for mark, root in self.roots.items():
                prefix = f"{root}/"
                if arg.startswith(prefix):
                    relative = arg[len(prefix) :]
                    if mark == FILES_MARK:
                        files[relative] = Path(arg).read_text()
                    shipped = f"{mark}/{relative}"
                    break
            out.append(shipped)
        return out, files

    def spawn(self, host: str, args: list[str]) -> RemoteProcess:
        with self._lock:
            self._count += 1
            name = f"{args[0]}-{self._count}"
        shipped, files = self._ship(args)
        reply = self._call(
            host,
            DaemonRequest(command="start", launch=self.launch_id, process=name, args=shipped, files=files),
        )
        proc = RemoteProcess(self, host, name, reply.pid)
        with self._lock:
            self._processes[(host, name)] = proc
            early = self._early.pop((host, name), [])
        for event in early:
            self._deliver(proc, event)
        return proc

    def signal(self, proc: RemoteProcess, sig: int) -> None:
        try:
            self._call(
                proc.host,
                DaemonRequest(command="signal", launch=self.launch_id, process=proc.name, signal=sig),
            )
        except LaunchError:
            if self._watcher.alive.isdisjoint({daemon_node(proc.host)}):
                proc._exit(-9)  # its daemon is gone, and the process with it
            else:
                raise

    def close(self) -> None:
        """Ask every daemon to end what is left of the launch, then withdraw the launch's announcement."""
        try:
            for host in self.hosts:
                if daemon_node(host) in self._watcher.alive:
                    with contextlib.suppress(LaunchError):  # the token's end below stops it too
                        self._call(host, DaemonRequest(command="stop", launch=self.launch_id))
        finally:
            self._watcher.close()
            self._events.undeclare()
            for client in self._clients.values():
                client.close()
            self._token.undeclare()
