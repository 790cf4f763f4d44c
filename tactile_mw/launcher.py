"""Applications: a YAML file of modules, their configs, hosts and restart policies, run as processes.

Like yarpmanager: ``tmw launch app.yaml`` starts a router (unless one is already listening), then each
module as its own OS process in the order listed, waiting until each is alive before the next; it
prefixes and collects their logs, restarts failed modules under ``restart: on-failure``, and stops them
all on Ctrl-C, when a module marked ``ends_application`` finishes, or when one fails for good.
``--host NAME`` starts only the share of the application placed on host NAME.

An application file::

    name: demo
    params: {gain: 2.0}                 # referenced as ${gain}; overridable with --set params.gain=3
    network: {namespace: demo}          # shared by every process (see NetworkConfig)
    router: {host: local, listen: [tcp/127.0.0.1:7447]}
    hosts:
      local: {}                          # per-host network overrides, e.g. {connect: [tcp/10.0.0.1:7447]}
    modules:
      ticker: {module: ticker, config: {limit: 20}, ends_application: true}
      relay: {module: relay, config: {gain: "${gain}"}, restart: on-failure}
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator

from tactile_mw.config import apply_overrides, read_yaml, validate_model
from tactile_mw.discovery import NodeWatcher
from tactile_mw.errors import ConfigError, LaunchError, NetworkError
from tactile_mw.names import check_module_name
from tactile_mw.network import DEFAULT_ROUTER, NetworkConfig, load_network, with_files_from
from tactile_mw.node import Node

log = logging.getLogger("tactile_mw.launcher")

LOCAL = "local"
STOP_GRACE_S = 3.0


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ModuleEntry(_Strict):
    module: str = Field(description="module type (tmw run's names) or package.module:Class")
    host: str = LOCAL
    config: dict[str, Any] = Field(default_factory=dict)
    config_file: Path | None = None
    restart: Literal["never", "on-failure"] = "never"
    max_restarts: int = Field(default=3, ge=0)
    ends_application: bool = Field(default=False, description="its clean exit stops the application")
    start_timeout_s: float = Field(default=30.0, gt=0)


class RouterEntry(_Strict):
    host: str = LOCAL
    listen: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    network: dict[str, Any] = Field(
        default_factory=dict, description="the router's own profile: TLS, passwords, access control"
    )


class HostEntry(_Strict):
    network: dict[str, Any] = Field(default_factory=dict, description="overrides of the application network")


class Application(_Strict):
    name: str
    description: str = ""
    params: dict[str, Any] = Field(default_factory=dict)
    network: dict[str, Any] = Field(default_factory=dict)
    router: RouterEntry | None = Field(default_factory=RouterEntry)
    hosts: dict[str, HostEntry] = Field(default_factory=lambda: {LOCAL: HostEntry()})
    modules: dict[str, ModuleEntry]

    @field_validator("modules")
    @classmethod
    def _names(cls, value: dict[str, ModuleEntry]) -> dict[str, ModuleEntry]:
        if not value:
            raise ValueError("an application needs at least one module")
        for name in value:
            check_module_name(name)
        return value

    def host_network(self, host: str) -> NetworkConfig:
        """The network a process on ``host`` uses: the application's, with the host's overrides."""
        if host not in self.hosts:
            raise ConfigError(f"host {host!r} is not in the application's hosts ({', '.join(self.hosts)})")
        data = dict(self.network)
        data.update(self.hosts[host].network)
        if "connect" not in data and self.router is not None:
            data["connect"] = self.router.listen
        return load_network(data)

    def check_hosts(self) -> None:
        for name, entry in self.modules.items():
            if entry.host not in self.hosts:
                raise ConfigError(
                    f"modules.{name}.host: {entry.host!r} is not one of hosts ({', '.join(self.hosts)})"
                )
        if self.router is not None and self.router.host not in self.hosts:
            raise ConfigError(
                f"router.host: {self.router.host!r} is not one of hosts ({', '.join(self.hosts)})"
            )


_PARAM = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


def substitute(value: Any, params: dict[str, Any]) -> Any:
    """Replace ``${name}`` by the parameter; a string that is only a reference keeps the value's type."""
    if isinstance(value, dict):
        return {k: substitute(v, params) for k, v in value.items()}
    if isinstance(value, list):
        return [substitute(v, params) for v in value]
    if isinstance(value, str):
        whole = _PARAM.fullmatch(value)
        if whole:
            return _param(whole.group(1), params)
        return _PARAM.sub(lambda m: str(_param(m.group(1), params)), value)
    return value


def _param(name: str, params: dict[str, Any]) -> Any:
    if name not in params:
        raise ConfigError(
            f"${{{name}}} is used but params has no {name!r} (known: {', '.join(params) or 'none'})"
        )
    return params[name]


def load_application(
    path: str | Path, overrides: Iterable[str] = (), params: dict[str, Any] | None = None
) -> Application:
    """Read, override (``--set``), substitute parameters and validate an application file."""
    path = Path(path)
    data = apply_overrides(read_yaml(path), overrides)
    merged_params = dict(data.get("params") or {})
    merged_params.update(params or {})
    data["params"] = merged_params
    body = {k: v for k, v in data.items() if k != "params"}
    app = validate_model(
        Application, {**substitute(body, merged_params), "params": merged_params}, where="app"
    )
    base_dir = path.resolve().parent
    for entry in app.modules.values():
        if entry.config_file is not None and not entry.config_file.is_absolute():
            entry.config_file = (base_dir / entry.config_file).resolve()
    # Certificates and passwords named relative to the application file: every process gets the
    # network as a copy in a temporary folder, so the paths are made absolute here, once.
    app.network = with_files_from(app.network, base_dir)
    for host_entry in app.hosts.values():
        host_entry.network = with_files_from(host_entry.network, base_dir)
    if app.router is not None:
        app.router.network = with_files_from(app.router.network, base_dir)
    app.check_hosts()
    return app


@dataclass
class ModuleProcess:
    name: str
    entry: ModuleEntry
    proc: subprocess.Popen[str] | None = None
    restarts: int = 0
    exit_code: int | None = None
    state: str = "pending"


class ModuleStates:
    """Each module's checkpoint folder (``tmw run --state-dir``) and restart count, for one launch.

    The folders live for the launch only: a restarted module finds what its previous process saved, and a
    new launch starts every module fresh. They are made in memory (``/dev/shm``) where the machine has it,
    since a checkpoint must outlive the module's process, not the machine, and a save there costs no disk
    write (on a busy disk a rename can take tens of milliseconds); else in the launcher's folder.
    """

    SHARED_MEMORY = Path("/dev/shm")

    def __init__(self, fallback: Path) -> None:
        self._own = self.SHARED_MEMORY.is_dir() and os.access(self.SHARED_MEMORY, os.W_OK)
        self.root = (
            Path(tempfile.mkdtemp(prefix="tmw-state-", dir=self.SHARED_MEMORY)) if self._own else fallback
        )

    def run_args(self, mp: ModuleProcess) -> list[str]:
        return ["--state-dir", str(self.root / mp.name), "--restarts", str(mp.restarts)]

    def remove(self) -> None:
        if self._own:
            shutil.rmtree(self.root, ignore_errors=True)


def _port_open(endpoint: str, timeout: float = 0.3) -> bool:
    proto, _, address = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return False
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def _exit_text(code: int | None) -> str:
    if code is None:
        return "running"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
        return f"killed by signal {-code}"
    return f"exit code {code}"


class Launcher:
    """Runs one host's share of an application. ``run()`` returns the application's exit code."""

    def __init__(
        self,
        app: Application,
        host: str = LOCAL,
        *,
        output: IO[str] | None = None,
        python: str = sys.executable,
        record: Path | None = None,
    ) -> None:
        if host not in app.hosts:
            raise ConfigError(f"--host {host!r} is not in the application's hosts ({', '.join(app.hosts)})")
        self.app = app
        self.host = host
        self.network = app.host_network(host)
        self.python = python
        self.output = output or sys.stdout
        self.processes = {n: ModuleProcess(n, e) for n, e in app.modules.items() if e.host == host}
        self._events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._workdir = Path(tempfile.mkdtemp(prefix="tmw-launch-"))
        self.module_states = ModuleStates(fallback=self._workdir / "state")
        self._router: subprocess.Popen[str] | None = None
        self.record = record
        self._recorder: subprocess.Popen[str] | None = None
        self._out_lock = threading.Lock()
        self._width = max((len(n) for n in self.processes), default=6)
        self.failure: str | None = None

    # -- output -------------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        with self._out_lock:
            self.output.write(f"{'tmw':>{self._width}} | {text}\n")
            self.output.flush()

    def _pump(self, name: str, stream: IO[str]) -> None:
        for raw in stream:
            line = raw.rstrip("\n")
            with self._out_lock:
                self.output.write(f"{name:>{self._width}} | {line}\n")
                self.output.flush()

    # -- processes ----------------------------------------------------------------------------------
    def _spawn(self, args: list[str]) -> subprocess.Popen[str]:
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

    def _start_router(self) -> None:
        router = self.app.router
        if router is None or router.host != self.host:
            return
        if any(_port_open(e) for e in router.listen):
            self.say(f"using the router already listening on {', '.join(router.listen)}")
            return
        args = ["router", *[a for e in router.listen for a in ("--listen", e)], "--log-level", "warning"]
        if router.network:
            profile = self._workdir / "router.network.yaml"
            profile.write_text(yaml.safe_dump(router.network))
            args += ["--network", str(profile)]
        self._router = self._spawn(args)
        self.say(f"router started on {', '.join(router.listen)} (pid {self._router.pid})")

    def _start_recorder(self, watcher: NodeWatcher) -> None:
        """Record every port of the namespace from before the first module starts."""
        record_path = self.record
        if record_path is None:
            return
        name = f"recorder_{self.host}"
        network_path = self._workdir / "recorder.network.yaml"
        network_path.write_text(yaml.safe_dump(self.network.model_dump(mode="json")))
        self._recorder = self._spawn(
            ["record", str(record_path), "--quiet", "--name", name, "--network", str(network_path)]
        )
        recorder = self._recorder
        threading.Thread(target=self._pump, args=(name, recorder.stdout), daemon=True).start()
        if not watcher.wait_for(lambda names: name in names or recorder.poll() is not None, timeout=30.0):
            raise LaunchError("the recorder did not start within 30 s")
        if recorder.poll() is not None:
            raise LaunchError(f"the recorder exited ({_exit_text(recorder.returncode)}); its lines are above")
        self.say(f"recording every port into {record_path} (pid {recorder.pid})")

    def _open_node(self, timeout: float = 20.0) -> Node:
        deadline = time.monotonic() + timeout
        while True:
            try:
                return Node(f"_launcher_{os.getpid()}", self.network, announce=False)
            except NetworkError:
                if self._router is not None and self._router.poll() is not None:
                    out = self._router.stdout.read() if self._router.stdout else ""
                    raise LaunchError(
                        f"the router exited ({_exit_text(self._router.returncode)}): {out.strip()}"
                    ) from None
                if time.monotonic() > deadline:
                    raise

    def _start_module(self, mp: ModuleProcess, watcher: NodeWatcher) -> None:
        config: dict[str, Any] = read_yaml(mp.entry.config_file) if mp.entry.config_file else {}
        config.update(mp.entry.config)
        config["name"] = mp.name
        config_path = self._workdir / f"{mp.name}.yaml"
        network_path = self._workdir / f"{mp.name}.network.yaml"
        config_path.write_text(yaml.safe_dump(config))
        network_path.write_text(yaml.safe_dump(self.network.model_dump(mode="json")))
        mp.proc = self._spawn(
            [
                "run",
                mp.entry.module,
                "--config",
                str(config_path),
                "--network",
                str(network_path),
                *self.module_states.run_args(mp),
            ]
        )
        mp.state = "starting"
        mp.exit_code = None
        threading.Thread(target=self._pump, args=(mp.name, mp.proc.stdout), daemon=True).start()
        proc = mp.proc

        def watch_exit() -> None:
            self._events.put(("exit", (mp, proc, proc.wait())))
            watcher.poke()  # a module that dies while starting must not be waited for until the timeout

        threading.Thread(target=watch_exit, daemon=True).start()
        alive = watcher.wait_for(
            lambda names: mp.name in names or proc.poll() is not None, timeout=mp.entry.start_timeout_s
        )
        if proc.poll() is not None:
            proc.wait()
            raise LaunchError(
                f"module {mp.name} ({mp.entry.module}) exited while starting "
                f"({_exit_text(proc.returncode)}); its last lines are above"
            )
        if not alive:
            raise LaunchError(f"module {mp.name} did not come alive within {mp.entry.start_timeout_s:g} s")
        mp.state = "running"
        self.say(f"{mp.name} alive (pid {proc.pid})")

    def stop_all(self) -> None:
        """SIGINT every module in reverse start order, wait, then SIGKILL what is left; then the router."""
        running = [
            (mp, mp.proc)
            for mp in reversed(self.processes.values())
            if mp.proc is not None and mp.proc.poll() is None
        ]
        for _, proc in running:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_GRACE_S
        for mp, proc in running:
            try:
                proc.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f"{mp.name} did not stop in {STOP_GRACE_S:g} s: killing it")
                proc.kill()
                proc.wait(timeout=5)
        for mp in self.processes.values():
            if mp.proc is not None and mp.proc.returncode is not None and mp.state in ("running", "starting"):
                mp.state = "stopped"
                mp.exit_code = mp.proc.returncode
        # The recorder after the modules, so it keeps their last words; the router last of all.
        for helper in (self._recorder, self._router):
            if helper is not None and helper.poll() is None:
                helper.send_signal(signal.SIGINT)
                try:
                    helper.wait(timeout=STOP_GRACE_S * 3)
                except subprocess.TimeoutExpired:
                    helper.kill()
                    helper.wait(timeout=5)

    # -- the run ------------------------------------------------------------------------------------
    def run(self, install_signals: bool = True) -> int:
        previous: dict[int, Any] = {}
        if install_signals and threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                previous[signum] = signal.signal(signum, lambda s, f: self._events.put(("signal", s)))
        try:
            return self._run()
        finally:
            self.stop_all()
            for number, handler in previous.items():
                signal.signal(number, handler)
            shutil.rmtree(self._workdir, ignore_errors=True)
            self.module_states.remove()
            self.report()

    def _run(self) -> int:
        if not self.processes and (self.app.router is None or self.app.router.host != self.host):
            raise LaunchError(f"nothing of {self.app.name} is placed on host {self.host!r}")
        self.say(
            f"launching {self.app.name} on host {self.host}: {', '.join(self.processes) or 'router only'}"
        )
        self._start_router()
        with self._open_node() as node:
            watcher = NodeWatcher(node.session, self.network.namespace)
            try:
                if self.record is not None:
                    self._start_recorder(watcher)
                for mp in self.processes.values():
                    if self._stop_requested_now():
                        return 0
                    self._start_module(mp, watcher)
                self.say("all modules alive")
                return self._supervise(watcher)
            except LaunchError as exc:
                self.failure = str(exc)
                self.say(f"error: {exc}")
                return 1
            finally:
                watcher.close()

    def _stop_requested_now(self) -> bool:
        try:
            kind, value = self._events.get_nowait()
        except queue.Empty:
            return False
        if kind == "signal":
            self.say(f"{signal.Signals(value).name}: stopping")
            return True
        self._events.put((kind, value))
        return False

    def _supervise(self, watcher: NodeWatcher) -> int:
        while True:
            running = any(mp.proc is not None and mp.proc.poll() is None for mp in self.processes.values())
            if self.processes and not running:
                self.say("every module has exited")
                return 0 if self.failure is None else 1
            try:
                kind, value = self._events.get(timeout=1.0)
            except queue.Empty:
                continue
            if kind == "signal":
                self.say(f"{signal.Signals(value).name}: stopping the application")
                return 0
            mp, proc, code = value
            if proc is not mp.proc:
                continue  # an exit of a process already replaced
            mp.exit_code = code
            if code == 0:
                mp.state = "finished"
                self.say(f"{mp.name} finished")
                if mp.entry.ends_application:
                    self.say(f"{mp.name} ends the application")
                    return 0
                continue
            mp.state = "failed"
            self.say(f"{mp.name} failed ({_exit_text(code)})")
            if mp.entry.restart == "on-failure" and mp.restarts < mp.entry.max_restarts:
                mp.restarts += 1
                self.say(f"restarting {mp.name} ({mp.restarts}/{mp.entry.max_restarts})")
                self._start_module(mp, watcher)
                continue
            self.failure = f"module {mp.name} ({mp.entry.module}) failed: {_exit_text(code)}"
            return 1

    def report(self) -> None:
        self.say("summary:")
        for mp in self.processes.values():
            pid = mp.proc.pid if mp.proc is not None else "-"
            restarts = f", {mp.restarts} restart(s)" if mp.restarts else ""
            self.say(
                f"  {mp.name:<{self._width}} {mp.state:<9} pid {pid} {_exit_text(mp.exit_code)}{restarts}"
            )
        if self.failure:
            self.say(f"application failed: {self.failure}")


def launch(
    path: str | Path,
    overrides: Iterable[str] = (),
    host: str = LOCAL,
    params: dict[str, Any] | None = None,
    output: IO[str] | None = None,
    record: Path | None = None,
) -> int:
    app = load_application(path, overrides, params)
    return Launcher(app, host, output=output, record=record).run()
