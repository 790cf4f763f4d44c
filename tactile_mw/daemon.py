"""``tmw daemon --host NAME``: the agent on each machine that starts a launch's processes there.

Like yarprun's servers and dora's daemons: one per host, on the same Zenoh network as the modules,
announced as ``daemon_<host>`` in namespace ``_tmw`` (``tmw list`` shows it). A ``tmw launch`` on any
machine asks it, over RPC, to start the modules placed on its host (``start``), to signal them
(``signal``) and to end the launch (``stop``); ``status`` tells what it runs. It starts each process with
``subprocess`` (never a fork: it holds a Zenoh session), as ``python -m tactile_mw.cli.main ARGS
--parent-pid <daemon>`` so none outlives it, and publishes each one's output lines and exit code back to
the launcher (``tactile_mw.executors`` has the protocol). The launcher supervises: restart policies are its.

When a launcher's announcement (``launch_<id>``) goes away, because it was killed or its machine died
or was cut off (after the network's lease), the daemon stops that launch's processes itself: SIGINT, then
SIGKILL after the grace. Under the secured profile the router's access-control list lets only the logins
that may launch send ``start``, ``signal`` and ``stop`` (``configs/network/secure-router.yaml``).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import zenoh

from tactile_mw.discovery import NodeWatcher
from tactile_mw.errors import LaunchError
from tactile_mw.executors import (
    DAEMON_NAMESPACE,
    FILES_MARK,
    STATE_MARK,
    DaemonReply,
    DaemonRequest,
    daemon_node,
    daemon_rpc_port,
    events_key,
    launch_node,
)
from tactile_mw.launcher import ModuleStates, make_workdir, remove_stale_workdirs, stop_processes
from tactile_mw.names import check_module_name
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node

#: The ``tmw`` commands a daemon starts; anything else in a request is refused.
ALLOWED_COMMANDS = ("run", "router", "record")
#: How long a ``start`` waits to see the launch's announcement it belongs to.
LAUNCH_SEEN_S = 5.0
_PLAIN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


@dataclass
class _Launch:
    workdir: Path
    state: Path
    processes: dict[str, subprocess.Popen[str]] = field(default_factory=dict)
    stopping: bool = False


class Daemon:
    """Starts and ends the processes of launches on this host; ``run(stop)`` serves until ``stop`` is set."""

    def __init__(
        self,
        host: str,
        network: NetworkConfig,
        *,
        python: str = sys.executable,
        output: IO[str] | None = None,
    ) -> None:
        self.host = check_module_name(host)
        self.network = network.model_copy(update={"namespace": DAEMON_NAMESPACE})
        self.python = python
        self.output = output or sys.stdout
        self._launches: dict[str, _Launch] = {}
        self._ended: set[str] = set()
        self._lock = threading.Lock()
        self._out_lock = threading.Lock()
        self._node: Node | None = None
        self._watcher: NodeWatcher | None = None

    def say(self, text: str) -> None:
        with self._out_lock:
            self.output.write(f"daemon {self.host} | {text}\n")
            self.output.flush()

    # -- serving ------------------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        for root in (None, ModuleStates.SHARED_MEMORY):
            remove_stale_workdirs(root)
        with Node(daemon_node(self.host), self.network) as node:
            self._node = node
            self._watcher = NodeWatcher(node.session, DAEMON_NAMESPACE, self._on_node)
            try:
                node.rpc_server(daemon_rpc_port(self.host), DaemonRequest, DaemonReply, self._handle)
                name = daemon_node(self.host)
                self.say(f"serving launches on host {self.host} as {name} (pid {os.getpid()})")
                while not stop.wait(1.0):  # a bounded wait: the signal handler sets it
                    pass
                self.say("stopping")
            finally:
                for launch_id in list(self._launches):
                    self._stop_launch(launch_id, "the daemon stops")
                self._watcher.close()
                self._node = None
        return 0

    def _on_node(self, node: str, alive: bool) -> None:
        # Zenoh's thread: the stop waits for processes, so it runs on a thread of its own.
        if alive or not node.startswith("launch_"):
            return
        launch_id = node[len("launch_") :]
        with self._lock:
            if launch_id not in self._launches:
                return
        threading.Thread(
            target=self._stop_launch, args=(launch_id, "its launcher is gone"), daemon=True
        ).start()

    def _handle(self, request: DaemonRequest) -> DaemonReply:
        if request.command == "status":
            with self._lock:
                data = {
                    launch_id: {n: p.pid for n, p in launch.processes.items() if p.poll() is None}
                    for launch_id, launch in self._launches.items()
                }
            return DaemonReply(pid=os.getpid(), text=f"{len(data)} launch(es)", data=data)
        if not _PLAIN.fullmatch(request.launch):
            raise LaunchError(f"launch {request.launch!r} is not a plain name")
        if request.command in ("start", "signal") and not _PLAIN.fullmatch(request.process):
            raise LaunchError(f"process {request.process!r} is not a plain name")
        if request.command == "start":
            return self._start(request)
        if request.command == "signal":
            return self._signal(request)
        if request.command == "stop":
            threading.Thread(
                target=self._stop_launch, args=(request.launch, "its launcher asked"), daemon=True
            ).start()
            return DaemonReply(text="stopping")
        raise LaunchError(f"unknown command {request.command!r}: use start, signal, stop or status")

    # -- processes ----------------------------------------------------------------------------------
    def _launch(self, launch_id: str) -> _Launch:
        """The launch's folders, made on its first process once its launcher is seen alive."""
        with self._lock:
            if launch_id in self._ended:
                raise LaunchError(f"launch {launch_id} has ended on host {self.host}")
            launch = self._launches.get(launch_id)
        if launch is not None:
            return launch
        watcher = self._watcher
        if watcher is None or not watcher.wait_for(lambda a: launch_node(launch_id) in a, LAUNCH_SEEN_S):
            raise LaunchError(f"launch {launch_id} is not announced: only a running `tmw launch` may start")
        own = ModuleStates.SHARED_MEMORY.is_dir() and os.access(ModuleStates.SHARED_MEMORY, os.W_OK)
        workdir = make_workdir()
        launch = _Launch(workdir, make_workdir(ModuleStates.SHARED_MEMORY) if own else workdir / "state")
        with self._lock:
            return self._launches.setdefault(launch_id, launch)

    def _place(self, launch: _Launch, request: DaemonRequest) -> list[str]:
        """Write the request's files into the launch's folder; its arguments with the marks replaced."""
        for relative, text in request.files.items():
            path = Path(relative)
            if path.is_absolute() or ".." in path.parts:
                raise LaunchError(f"file {relative!r} is outside the launch's folder")
            target = launch.workdir / path
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
        marks = {FILES_MARK: launch.workdir, STATE_MARK: launch.state}
        args = []
        for given in request.args:
            placed = given
            for mark, root in marks.items():
                if given.startswith(f"{mark}/"):
                    placed = str(root / given[len(mark) + 1 :])
            args.append(placed)
        return args

    def _start(self, request: DaemonRequest) -> DaemonReply:
        if not request.args or request.args[0] not in ALLOWED_COMMANDS:
            allowed = "|".join(ALLOWED_COMMANDS)
            raise LaunchError(f"a daemon starts only `tmw {allowed}`, not {request.args[:1]}")
        launch = self._launch(request.launch)
        args = self._place(launch, request)
        proc = subprocess.Popen(
            [self.python, "-m", "tactile_mw.cli.main", *args, "--parent-pid", str(os.getpid())],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            start_new_session=True,
        )
        with self._lock:
            launch.processes[request.process] = proc
        key = events_key(self.host, request.launch, request.process)
        threading.Thread(target=self._forward, args=(key, proc), daemon=True).start()
        self.say(f"{request.launch} {request.process}: started pid {proc.pid}")
        return DaemonReply(pid=proc.pid)

    def _forward(self, key: str, proc: subprocess.Popen[str]) -> None:
        """Every output line, then the exit code, to the launcher (in that order: one key)."""
        node = self._node
        if node is None or proc.stdout is None:
            return
        # Once the daemon's session is closed (it stops) there is nobody to tell: the lines are dropped.
        with contextlib.suppress(zenoh.ZError):
            for raw in proc.stdout:
                node.session.put(key, json.dumps({"line": raw.rstrip("\n")}))
        code = proc.wait()
        with contextlib.suppress(zenoh.ZError):
            node.session.put(key, json.dumps({"exit": code}))
        self.say(f"{key.rsplit('/', 2)[-2]} {key.rsplit('/', 1)[-1]}: pid {proc.pid} exited ({code})")

    def _signal(self, request: DaemonRequest) -> DaemonReply:
        with self._lock:
            launch = self._launches.get(request.launch)
            proc = launch.processes.get(request.process) if launch is not None else None
        if proc is None:
            raise LaunchError(f"no process {request.process} of launch {request.launch} on host {self.host}")
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.Signals(request.signal))
        return DaemonReply(pid=proc.pid)

    def _stop_launch(self, launch_id: str, why: str) -> None:
        """SIGINT every process of the launch, SIGKILL what is left after the grace; remove its folders."""
        with self._lock:
            launch = self._launches.get(launch_id)
            if launch is None or launch.stopping:
                return
            launch.stopping = True
            self._ended.add(launch_id)
            running = [(n, p) for n, p in launch.processes.items() if p.poll() is None]
        if running:
            self.say(f"{launch_id}: stopping {len(running)} process(es): {why}")
        stop_processes(list(running), lambda text: self.say(f"{launch_id} {text}"))
        shutil.rmtree(launch.workdir, ignore_errors=True)
        shutil.rmtree(launch.state, ignore_errors=True)
        with self._lock:
            self._launches.pop(launch_id, None)
