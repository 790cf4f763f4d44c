"""Applications: a YAML file of modules, their configs, hosts and restart policies, run as processes.

Like yarpmanager: ``tmw launch app.yaml`` starts a router (unless one is already listening), then each
module as its own OS process in the order listed, waiting until each is alive before the next; it
prefixes and collects their logs, restarts failed modules under ``restart: on-failure``, and stops them
all on Ctrl-C, when a module marked ``ends_application`` finishes, or when one fails for good.
``--host NAME`` starts only the share of the application placed on host NAME. With ``log_dir`` (``tmw
launch --out DIR`` gives ``DIR/logs``) each process's lines also go, without the prefix, to
``log_dir/NAME.log``; a module entry's ``log_level`` is passed to its ``tmw run``.

The router it starts, and the recorder of ``--record FILE``, are supervised like modules: a death is
reported and the process restarted (the router on the same endpoints, under the ``router:`` entry's
``restart``/``max_restarts``; the recorder into the next file part, ``FILE.part2.mcap`` ...). A router
that was already listening is used as it is and not supervised. The files handed to the processes live
in a temporary folder ``tmw-launch-<pid>-*``, removed on exit; one left by a launcher killed with
``kill -9`` is removed by the next launcher once that PID is gone.

An application file::

    name: demo
    params: {gain: 2.0}                 # referenced as ${gain}; overridable with --set params.gain=3
    network: {namespace: demo}          # shared by every process (see NetworkConfig)
    router: {host: local, listen: [tcp/127.0.0.1:7447], restart: on-failure, max_restarts: 3}
    hosts:
      local: {}                          # per-host network overrides, e.g. {connect: [tcp/10.0.0.1:7447]}
    modules:
      ticker: {module: ticker, config: {limit: 20}, ends_application: true, log_level: warning}
      relay:
        module: relay
        config: {gain: "${gain}"}
        restart: on-failure
        inputs: {ticks_in: ticker/ticks}   # what each input reads: MODULE/PORT, or null (unconnected)
        clients: {}                        # each RPC client's peer service, e.g. {world: sim_world/robot}

Connections (``inputs``, ``clients``) are checked at load against the other modules' outputs and
services (see :mod:`tactile_mw.wiring`); what an entry does not name keeps the module's
``default_connections``. They reach each process in its config, as ``tmw run --set inputs.X=M/P`` would.
A node outside the application (a bench's driver, a bridge) whose ports a module reads is listed under
``external: [NAME]``.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import queue
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

from tactile_mw.application import LOCAL, Application, ModuleEntry, Policy, RouterEntry, module_config
from tactile_mw.config import apply_overrides, did_you_mean, parse_override, read_yaml, validate_model
from tactile_mw.discovery import NodeWatcher
from tactile_mw.errors import ConfigError, LaunchError, NetworkError, RegistryError
from tactile_mw.executors import FILES_MARK, STATE_MARK, LocalExecutor, ProcessHandle, RemoteExecutor
from tactile_mw.module import modules as module_types
from tactile_mw.network import NetworkConfig, load_network, with_files_from
from tactile_mw.node import Node
from tactile_mw.signals import stop_signals
from tactile_mw.wiring import app_graph

log = logging.getLogger("tactile_mw.launcher")

STOP_GRACE_S = 3.0
#: How long a restarted router may take to listen, and a restarted recorder to announce itself.
HELPER_START_TIMEOUT_S = 30.0
#: The recorder of ``--record`` is restarted this many times into new parts before the application fails.
RECORDER_MAX_RESTARTS = 3
WORKDIR_PREFIX = "tmw-launch-"
#: The file in a launcher's temporary folder that describes its launch, for ``tmw list``.
LAUNCH_FILE = "launch.json"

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
    path: str | Path,
    overrides: Iterable[str] = (),
    params: dict[str, Any] | None = None,
    host: str | None = None,
) -> Application:
    """Read, override (``--set``), substitute parameters and validate an application file.

    Everything is checked here, before any process starts: each ``--set`` names a parameter the file
    declares and a module it has, and every module's config (after ``${param}`` substitution) is valid
    for its module type, backends' params included. A mistake is a :class:`ConfigError` naming the full
    path of the field, with the closest known name. With ``host``, a module placed on another host whose
    module type or backend cannot be imported on this machine (its SDK lives on its own host) is left to
    its own host's launcher, and named in ``app.unchecked``.
    """
    path = Path(path)
    overrides = list(overrides)
    raw = read_yaml(path)
    check_overrides(raw, overrides, params)
    data = apply_overrides(raw, overrides)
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
    for name, entry in app.modules.items():
        try:
            check_module_config(name, entry)
        except ConfigError as exc:
            if host is None or entry.host == host or not _missing_software(exc):
                raise
            # Its own host has what it needs (an SDK, a driver); its launcher there checks it.
            app.unchecked[name] = str(exc)
    app_graph(app)  # every connection names an output (or service) of the application, of its type
    return app


def _missing_software(exc: ConfigError) -> bool:
    """Whether a config failed only because this machine lacks a package it imports."""
    text = str(exc)
    return "Install it with:" in text or "cannot import" in text


def check_overrides(raw: dict[str, Any], overrides: Iterable[str], params: dict[str, Any] | None) -> None:
    """Each ``--set`` must change something the application file has: a declared parameter, a module
    it lists, a section an application has. A typo would otherwise add a setting nobody reads."""
    declared = [*(raw.get("params") or {}), *(params or {})]
    listed = list(raw.get("modules") or {})
    for text in overrides:
        keys, _ = parse_override(text)
        section = keys[0]
        if section == "params" and len(keys) > 1 and keys[1] not in declared:
            raise ConfigError(
                f"--set {text}: the application has no parameter {keys[1]!r}{did_you_mean(keys[1], declared)}"
            )
        if section == "modules" and len(keys) > 1 and keys[1] not in listed:
            raise ConfigError(
                f"--set {text}: the application has no module {keys[1]!r}{did_you_mean(keys[1], listed)}"
            )
        if section not in Application.model_fields:
            hint = (
                f"; did you mean 'params.{section}'?"
                if section in declared
                else did_you_mean(section, Application.model_fields)
            )
            raise ConfigError(f"--set {text}: an application has no section {section!r}{hint}")


def check_module_config(name: str, entry: ModuleEntry) -> None:
    """Validate a module's config against its module type's model, as ``tmw run`` will."""
    try:
        cls = module_types.load(entry.module)
    except RegistryError as exc:
        raise ConfigError(f"modules.{name}.module: {exc}") from None
    model = getattr(cls, "config_model", None)
    if model is None:
        raise ConfigError(f"modules.{name}.module: {entry.module!r} is not a module class")
    validate_model(model, module_config(name, entry), where=f"modules.{name}.config")


def check_application(app: Application) -> list[str]:
    """Everything ``tmw launch --check`` verifies beyond :func:`load_application`; a short summary."""
    for host in app.hosts:
        app.host_network(host)
    if app.router is not None and app.router.network:
        load_network(app.router.network)
    graph = app_graph(app)
    defaults = sum(link.default for link in graph.links)
    lines = [f"{app.name}: {len(app.modules)} modules, hosts {', '.join(app.hosts)}"]
    lines.append(
        f"  connections: {len(graph.links)} checked ({defaults} by module defaults), "
        f"{len(graph.open)} left unconnected; `tmw graph` draws them"
    )
    for name, entry in app.modules.items():
        lines.append(f"  {name:<20} {entry.module} on {entry.host}")
        if name in app.unchecked:
            lines.append(f"  {'':<20} not checked here (checked on {entry.host}): {app.unchecked[name]}")
    if app.router is not None:
        lines.append(f"  router on {app.router.host}: {', '.join(app.router.listen)}")
    for key, value in app.params.items():
        lines.append(f"  params.{key} = {json.dumps(value, default=str)}")
    return lines


def read_launch_description(path: Path) -> dict[str, Any] | None:
    """What the launcher that started a module ran: ``{"application": {name, host, overrides, file, sha256,
    text}, "parameters": {...after --set...}}``, from the file it hands each module (``tmw run
    --application FILE``); ``None`` when it cannot be read. The runtime gives it to the module as
    ``Module.application``, so a module that writes results can say which application and parameters made
    them."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        log.warning("cannot read the launch description %s: %s", path, exc)
        return None
    return data if isinstance(data, dict) else None


@dataclass
class SupervisedProcess:
    """One process the launcher starts and watches, as its summary shows it."""

    name: str
    proc: ProcessHandle | None = field(default=None, kw_only=True)
    restarts: int = field(default=0, kw_only=True)
    exit_code: int | None = field(default=None, kw_only=True)
    state: str = field(default="pending", kw_only=True)


@dataclass
class ModuleProcess(SupervisedProcess):
    entry: ModuleEntry


@dataclass
class HelperProcess(SupervisedProcess):
    """A process the launcher starts for the application beside its modules: the router, the recorder.

    The application cannot go on as asked without it, so any exit of one while the application runs is
    a failure, reported and restarted under ``restart``/``max_restarts`` like a module's.
    """

    restart: Policy
    max_restarts: int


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
        # Named like the launcher's own folder, with its PID: kill -9 leaves it, the next start removes it.
        self.root = make_workdir(self.SHARED_MEMORY) if self._own else fallback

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


def record_part(path: Path, part: int) -> Path:
    """The file of the ``part``-th recorder of one ``--record`` run: ``run.mcap``, ``run.part2.mcap``..."""
    return path if part == 1 else path.with_name(f"{path.stem}.part{part}{path.suffix}")


def _earlier_parts(path: Path) -> list[Path]:
    """Parts ``run.partN.mcap`` left beside ``run.mcap`` by an earlier run of the same name."""
    pattern = re.compile(rf"{re.escape(path.stem)}\.part\d+{re.escape(path.suffix)}")
    if not path.parent.is_dir():
        return []
    return sorted(p for p in path.parent.iterdir() if pattern.fullmatch(p.name) and p.is_file())


# -- the temporary folder of a launcher ---------------------------------------------------------------------
_WORKDIR_NAME = re.compile(rf"{re.escape(WORKDIR_PREFIX)}(\d+)-")


def make_workdir(root: Path | None = None) -> Path:
    """A private folder for the files handed to the processes, named with this launcher's PID."""
    return Path(tempfile.mkdtemp(prefix=f"{WORKDIR_PREFIX}{os.getpid()}-", dir=root))


def remove_stale_workdirs(root: Path | None = None) -> list[Path]:
    """Remove the folders of launchers that are gone (``kill -9`` leaves its folder); returns them.

    A folder is stale when the PID in its name runs no process (or only a zombie) and it is this user's.
    Folders of running launchers, of other users and without a PID in their name are left alone.
    """
    root = Path(root) if root is not None else Path(tempfile.gettempdir())
    try:
        entries = list(root.iterdir())
    except OSError:
        return []
    removed = []
    for entry in entries:
        match = _WORKDIR_NAME.match(entry.name)
        if match is None:
            continue
        try:
            info = entry.lstat()
        except OSError:
            continue
        if not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid() or _running(int(match.group(1))):
            continue
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(entry)
    return removed


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process; a zombie (dead, not yet reaped) is not."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except (OSError, IndexError):
        return True  # no /proc to ask (not Linux): it runs
    return state != "Z"


def stop_processes(
    running: list[tuple[str, ProcessHandle]], say: Callable[[str], None], grace_s: float = STOP_GRACE_S
) -> None:
    """SIGINT each process (in the order given), give them all ``grace_s``, then SIGKILL what is left."""
    for _, proc in running:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace_s
    for name, proc in running:
        try:
            proc.wait(timeout=max(0.05, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            say(f"{name} did not stop in {grace_s:g} s: killing it")
            proc.kill()
            proc.wait(timeout=5)


def new_launch_id() -> str:
    return uuid.uuid4().hex[:6]


def running_launches(root: Path | None = None) -> list[dict[str, Any]]:
    """The launches of this user running on this machine, as each describes itself (oldest first)."""
    root = Path(root) if root is not None else Path(tempfile.gettempdir())
    launches = []
    for path in root.glob(f"{WORKDIR_PREFIX}*/{LAUNCH_FILE}"):
        match = _WORKDIR_NAME.match(path.parent.name)
        if match is None or not _running(int(match.group(1))):
            continue
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict):
            launches.append(data)
    return sorted(launches, key=lambda d: float(d.get("started", 0)))


def free_endpoint(endpoint: str) -> str:
    """``endpoint`` with a port no one listens on now, chosen by the system (bind to port 0)."""
    proto, _, address = endpoint.partition("/")
    host, _, _ = address.rpartition(":")
    bare = host.strip("[]")
    family = socket.AF_INET6 if ":" in bare else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.bind((bare, 0))
        port = sock.getsockname()[1]
    return f"{proto}/{host}:{port}"


#: Where a user's launches on one machine claim their routers' endpoints (a file each, named by PID and id);
#: one folder per user, as a folder in the shared temporary directory belongs to whoever made it.
ROUTER_CLAIMS = f"tmw-router-claims-{os.getuid()}"


@contextlib.contextmanager
def _claims_locked(root: Path) -> Iterator[None]:
    """The machine's router claims, held by one launcher at a time (an advisory lock on ``.lock``)."""
    root.mkdir(mode=0o700, exist_ok=True)
    with open(root / ".lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _claimed_endpoints(root: Path) -> set[str]:
    """Endpoints that live launches of this machine claimed or announce; claims of dead launchers go."""
    claimed: set[str] = set()
    for path in root.glob("*.json"):
        pid_text = path.name.partition("-")[0]
        if not pid_text.isdigit() or not _running(int(pid_text)):
            path.unlink(missing_ok=True)
            continue
        try:
            claimed.update(str(e) for e in json.loads(path.read_text()))
        except (OSError, ValueError, TypeError):
            continue
    for launch in running_launches(root.parent):
        claimed.update(str(e) for e in launch.get("router") or [])
    return claimed


def claim_router_endpoints(listen: list[str], launch_id: str, root: Path | None = None) -> list[str]:
    """The endpoints this launch's router will listen on: ``listen``, with each one that is taken (a router
    listens there, or another launch of this machine has claimed it and is starting) moved to a free port.

    Deciding and claiming happen under one lock, so launchers started at the same instant never choose
    the same port. The claim lasts as long as this process (:func:`release_router_claim` ends it sooner).
    """
    root = _claims_root(root)
    with _claims_locked(root):
        claimed = _claimed_endpoints(root)
        chosen = []
        for wanted in listen:
            endpoint = wanted
            if endpoint.partition("/")[0] in ("tcp", "tls"):
                for _ in range(100):  # the system may hand back a port that was just claimed
                    if endpoint not in claimed and endpoint not in chosen and not _port_open(endpoint):
                        break
                    endpoint = free_endpoint(wanted)
            chosen.append(endpoint)
        (root / f"{os.getpid()}-{launch_id}.json").write_text(json.dumps(chosen))
    return chosen


def release_router_claim(launch_id: str, root: Path | None = None) -> None:
    (_claims_root(root) / f"{os.getpid()}-{launch_id}.json").unlink(missing_ok=True)


def _claims_root(root: Path | None) -> Path:
    return Path(root) if root is not None else Path(tempfile.gettempdir()) / ROUTER_CLAIMS


def isolate(app: Application, launch_id: str, overrides: Iterable[str], *, everywhere: bool) -> list[str]:
    """Give a launch its own router port and namespace unless ``--set`` chose them; what was changed.

    A launch of one machine starts its own router: when the application's endpoint is taken (another
    launch runs), it listens on a free port instead. A launch across hosts shares the hub its daemons use,
    so its namespace gets the launch's id (``contour-3fa2c1``).
    """
    told_router = any(parse_override(t)[0][:2] == ["router", "listen"] for t in overrides)
    told_namespace = any(parse_override(t)[0][:2] == ["network", "namespace"] for t in overrides)
    notes = []
    router = app.router
    if not told_router and not everywhere and router is not None and router.host == LOCAL:
        chosen = claim_router_endpoints(router.listen, launch_id)
        taken = [wanted for wanted, got in zip(router.listen, chosen, strict=True) if wanted != got]
        router.listen = chosen
        if taken:
            notes.append(
                f"{', '.join(taken)} is taken (another launch?): this launch's router listens on "
                f"{', '.join(router.listen)}"
            )
    if not told_namespace and everywhere:
        namespace = f"{load_network(app.network).namespace}-{launch_id}"
        app.network = {**app.network, "namespace": namespace}
        notes.append(f"namespace {namespace} (its own on the shared hub)")
    return notes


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
        app_file: Path | None = None,
        overrides: Iterable[str] = (),
        log_dir: Path | None = None,
        everywhere: bool = False,
        network: NetworkConfig | None = None,
        launch_id: str | None = None,
    ) -> None:
        if host not in app.hosts and not everywhere:
            raise ConfigError(f"--host {host!r} is not in the application's hosts ({', '.join(app.hosts)})")
        self.app = app
        self.host = host
        self.launch_id = launch_id or new_launch_id()
        # With ``everywhere`` the launcher runs the whole application: the modules of its own host here, the
        # others through their hosts' daemons (tmw daemon), on its own session's network.
        others = {e.host for e in app.modules.values() if e.host != host}
        self.remote_hosts = sorted(others) if everywhere else []
        if everywhere:
            own = network if network is not None else app.launcher_network()
            self.network = own.model_copy(update={"namespace": app.launcher_network().namespace})
        else:
            self.network = app.host_network(host)
        self.python = python
        self._local = LocalExecutor(python)
        self._remote: RemoteExecutor | None = None
        self.output = output or sys.stdout
        self.processes = {
            n: ModuleProcess(n, e) for n, e in app.modules.items() if e.host == host or everywhere
        }
        self._events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._workdir: Path | None = None
        router = app.router
        self._router = (
            HelperProcess("router", router.restart, router.max_restarts)
            if router is not None and router.host == host
            else None
        )
        self.module_states: ModuleStates | None = None
        self.record = record
        self._recorder = HelperProcess("recorder", "on-failure", RECORDER_MAX_RESTARTS) if record else None
        self._helper_exits: queue.SimpleQueue[tuple[HelperProcess, ProcessHandle, int]] = queue.SimpleQueue()
        self._watcher: NodeWatcher | None = None
        self._tending = False
        self._stopping = False
        self.app_file = app_file
        self.overrides = list(overrides)
        self.log_dir = log_dir
        self._out_lock = threading.Lock()
        helpers = [h.name for h in (self._router, self._recorder) if h is not None]
        self._width = max((len(n) for n in [*self.processes, *helpers]), default=6)
        self.failure: str | None = None

    def description(self) -> dict[str, Any]:
        """What ``tmw list`` shows of this launch (``launch.json`` in its temporary folder)."""
        router = self.app.router
        return {
            "id": self.launch_id,
            "application": self.app.name,
            "pid": os.getpid(),
            "namespace": self.network.namespace,
            "connect": self.network.connect,
            "router": router.listen if router is not None else None,
            "hosts": sorted({mp.entry.host for mp in self.processes.values()}),
            "started": time.time(),
        }

    # -- output -------------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        with self._out_lock:
            self.output.write(f"{'tmw':>{self._width}} | {text}\n")
            self.output.flush()

    def _pump(self, name: str, stream: IO[str]) -> None:
        with self._log_file(name) as log_file:
            for raw in stream:
                line = raw.rstrip("\n")
                with self._out_lock:
                    self.output.write(f"{name:>{self._width}} | {line}\n")
                    self.output.flush()
                if log_file is not None:
                    log_file.write(f"{line}\n")
                    log_file.flush()

    def _log_file(self, name: str) -> contextlib.AbstractContextManager[IO[str] | None]:
        """``log_dir/NAME.log``, appended to (a restarted module's lines follow its previous process's)."""
        if self.log_dir is None:
            return contextlib.nullcontext()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        return (self.log_dir / f"{name}.log").open("a")

    # -- processes ----------------------------------------------------------------------------------
    def _module_states(self) -> ModuleStates:
        if self.module_states is None:
            raise LaunchError("the launcher's state folders exist only while it runs")
        return self.module_states

    @property
    def workdir(self) -> Path:
        if self._workdir is None:
            raise LaunchError("the launcher's temporary folder is made by run()")
        return self._workdir

    def _spawn(self, args: list[str], host: str | None = None) -> ProcessHandle:
        """Start ``tmw ARGS`` on ``host`` (this one by default): here, or through that host's daemon."""
        if host is None or host not in self.remote_hosts:
            return self._local.spawn(args)
        if self._remote is None:
            raise LaunchError(f"host {host}'s daemon is reached once the launcher's session is open")
        return self._remote.spawn(host, args)

    def network_of(self, host: str) -> NetworkConfig:
        """The network a process on ``host`` gets: its host's, or the launcher's own for this host."""
        return self.app.host_network(host) if host in self.app.hosts else self.network

    def _adopt(self, helper: HelperProcess, proc: ProcessHandle) -> None:
        """Show a helper's lines and report its exit to the supervisor (``_tend_helpers``)."""
        helper.proc = proc
        helper.state = "running"
        helper.exit_code = None
        threading.Thread(target=self._pump, args=(helper.name, proc.stdout), daemon=True).start()

        def watch_exit() -> None:
            code = proc.wait()
            self._helper_exits.put((helper, proc, code))
            self._events.put(("helper", None))
            if self._watcher is not None:
                self._watcher.poke()  # wakes a wait for a module that cannot come alive without the router

        threading.Thread(target=watch_exit, daemon=True).start()

    def _start_router(self) -> None:
        router = self.app.router
        if (
            router is not None
            and router.host in self.remote_hosts
            and not any(_port_open(e) for e in router.listen)
        ):
            raise LaunchError(
                f"the router on host {router.host} is not listening at {', '.join(router.listen)}: start the "
                f"hub there first (tmw router --listen ...), the one its daemons connect to"
            )
        if router is None or self._router is None:
            return
        if any(_port_open(e) for e in router.listen):
            self.say(
                f"using the router already listening on {', '.join(router.listen)} "
                "(not started by this launcher, so not supervised)"
            )
            self._router = None
            return
        self._spawn_router(router)

    def _spawn_router(self, router: RouterEntry) -> ProcessHandle:
        if self._router is None:
            raise LaunchError("this launcher does not run the router")
        args = ["router", *[a for e in router.listen for a in ("--listen", e)], "--log-level", "warning"]
        if router.network:
            profile = self.workdir / "router.network.yaml"
            profile.write_text(yaml.safe_dump(router.network))
            args += ["--network", str(profile)]
        proc = self._spawn(args)
        self._adopt(self._router, proc)
        self.say(f"router started on {', '.join(router.listen)} (pid {proc.pid})")
        return proc

    def _restart_router(self) -> None:
        """Start the router again on the same endpoints; the clients reconnect by themselves."""
        router = self.app.router
        if router is None:
            return
        proc = self._spawn_router(router)
        reachable = [e for e in router.listen if e.partition("/")[0] in ("tcp", "tls")]
        deadline = time.monotonic() + HELPER_START_TIMEOUT_S
        while reachable and proc.poll() is None and not any(_port_open(e) for e in reachable):
            if time.monotonic() > deadline:
                self.say(f"the router did not listen within {HELPER_START_TIMEOUT_S:g} s: stopping it")
                proc.kill()  # its exit counts as the next failure
                return
            time.sleep(0.1)

    def _router_replaced(self) -> bool:
        """Whether another router listens on the endpoints now (one started by hand): it is used as it is."""
        router = self.app.router
        if router is None or not any(_port_open(e) for e in router.listen):
            return False
        self.say(
            f"a router is listening on {', '.join(router.listen)} again, not started by this launcher: "
            "using it, no longer supervised"
        )
        return True

    def _spawn_recorder(self, part: int) -> tuple[str, ProcessHandle, Path]:
        if self.record is None or self._recorder is None:
            raise LaunchError("this launcher does not record")
        name = f"recorder_{self.host}"
        path = record_part(self.record, part)
        network_path = self.workdir / "recorder.network.yaml"
        network_path.write_text(yaml.safe_dump(self.network.model_dump(mode="json")))
        metadata_path = self.workdir / "application.json"  # written by run(), handed to every process
        args = ["record", str(path), "--quiet", "--name", name, "--network", str(network_path)]
        proc = self._spawn([*args, "--metadata", str(metadata_path)])
        self._adopt(self._recorder, proc)
        return name, proc, path

    def _start_recorder(self, watcher: NodeWatcher) -> None:
        """Record every port of the namespace from before the first module starts."""
        if self.record is None:
            return
        for old in _earlier_parts(self.record):
            old.unlink()
            self.say(f"removed {old}, a part of an earlier recording into {self.record}")
        name, recorder, path = self._spawn_recorder(part=1)
        if not self._wait_alive(
            watcher, lambda names: name in names or recorder.poll() is not None, HELPER_START_TIMEOUT_S
        ):
            raise LaunchError(f"the recorder did not start within {HELPER_START_TIMEOUT_S:g} s")
        if recorder.poll() is not None:
            raise LaunchError(f"the recorder exited ({_exit_text(recorder.returncode)}); its lines are above")
        self.say(f"recording every port into {path} (pid {recorder.pid})")

    def _restart_recorder(self, watcher: NodeWatcher) -> None:
        """Record on into the next part, so nothing after the restart is lost."""
        if self._recorder is None:
            return
        name = f"recorder_{self.host}"
        # The dead recorder's announcement goes with its connection; waiting for that keeps the wait below
        # from taking the old announcement for the new recorder.
        watcher.wait_for(lambda names: name not in names, timeout=10.0)
        _, recorder, path = self._spawn_recorder(part=self._recorder.restarts + 1)
        if self._wait_alive(
            watcher, lambda names: name in names or recorder.poll() is not None, HELPER_START_TIMEOUT_S
        ):
            if recorder.poll() is None:
                self.say(f"recording every port into {path} (pid {recorder.pid})")
            return  # an exit while starting is the next failure
        self.say(f"the recorder did not start within {HELPER_START_TIMEOUT_S:g} s: stopping it")
        recorder.kill()

    def _tend_helpers(self) -> None:
        """Report the router's and recorder's exits and restart them under their policy.

        Raises :class:`LaunchError` when one has failed for good, which fails the application.
        """
        if self._tending:
            return
        self._tending = True
        try:
            while True:
                try:
                    helper, proc, code = self._helper_exits.get_nowait()
                except queue.Empty:
                    return
                if proc is not helper.proc or self._stopping:
                    continue  # an exit of a process already replaced, or of the stop
                self._helper_failed(helper, code)
        finally:
            self._tending = False

    def _helper_failed(self, helper: HelperProcess, code: int) -> None:
        helper.exit_code = code
        helper.state = "failed"
        what = _exit_text(code)
        self.say(f"{helper.name} failed ({what})" if code else f"{helper.name} stopped ({what})")
        if helper.restart == "never":
            raise LaunchError(f"{helper.name} failed: {what} (its restart policy is never)")
        if helper.restarts >= helper.max_restarts:
            parts = ""
            if helper is self._recorder and self.record is not None:
                last = record_part(self.record, helper.restarts + 1)
                parts = f"; what it recorded is in {self.record} .. {last.name}"
            raise LaunchError(
                f"{helper.name} failed: {what}, after {helper.restarts} restart(s) "
                f"(max_restarts: {helper.max_restarts}){parts}"
            )
        if helper is self._router and self._router_replaced():
            helper.state = "replaced"
            return
        helper.restarts += 1
        self.say(f"restarting the {helper.name} ({helper.restarts}/{helper.max_restarts})")
        if helper is self._router:
            self._restart_router()
        elif self._watcher is not None:
            self._restart_recorder(self._watcher)

    def _wait_alive(
        self, watcher: NodeWatcher, predicate: Callable[[set[str]], bool], timeout: float
    ) -> bool:
        """``watcher.wait_for``, tending the router and recorder meanwhile (time spent on them is extra)."""
        deadline = time.monotonic() + timeout
        while True:
            held = watcher.wait_for(
                lambda names: predicate(names) or (not self._tending and not self._helper_exits.empty()),
                timeout=max(0.0, deadline - time.monotonic()),
            )
            if self._tending or self._helper_exits.empty():
                return held
            started = time.monotonic()
            self._tend_helpers()
            deadline += time.monotonic() - started

    def _recording_metadata(self) -> dict[str, dict[str, Any]]:
        """What the recording and the results keep of the run: the application file and the parameters
        after --set (the file ``application.json`` handed to every module with ``tmw run --application``)."""
        application: dict[str, Any] = {"name": self.app.name, "host": self.host, "overrides": self.overrides}
        if self.app_file is not None:
            text = self.app_file.read_text()
            application["file"] = str(self.app_file.resolve())
            application["sha256"] = hashlib.sha256(text.encode()).hexdigest()
            application["text"] = text
        return {"application": application, "parameters": dict(self.app.params)}

    def _open_node(self, timeout: float = 20.0) -> Node:
        deadline = time.monotonic() + timeout
        router = self._router.proc if self._router is not None else None
        while True:
            try:
                return Node(f"_launcher_{os.getpid()}", self.network, announce=False)
            except NetworkError:
                if router is not None and router.poll() is not None:
                    raise LaunchError(
                        f"the router exited ({_exit_text(router.returncode)}); its lines are above"
                    ) from None
                if time.monotonic() > deadline:
                    raise

    def _start_module(self, mp: ModuleProcess, watcher: NodeWatcher) -> None:
        config = module_config(mp.name, mp.entry)
        config_path = self.workdir / f"{mp.name}.yaml"
        network_path = self.workdir / f"{mp.name}.network.yaml"
        config_path.write_text(yaml.safe_dump(config))
        network_path.write_text(yaml.safe_dump(self.network_of(mp.entry.host).model_dump(mode="json")))
        mp.proc = self._spawn(
            [
                "run",
                mp.entry.module,
                "--config",
                str(config_path),
                "--network",
                str(network_path),
                "--log-level",
                mp.entry.log_level,
                "--application",
                str(self.workdir / "application.json"),
                *self._module_states().run_args(mp),
            ],
            host=mp.entry.host,
        )
        mp.state = "starting"
        mp.exit_code = None
        threading.Thread(target=self._pump, args=(mp.name, mp.proc.stdout), daemon=True).start()
        proc = mp.proc

        def watch_exit() -> None:
            self._events.put(("exit", (mp, proc, proc.wait())))
            watcher.poke()  # a module that dies while starting must not be waited for until the timeout

        threading.Thread(target=watch_exit, daemon=True).start()
        alive = self._wait_alive(
            watcher, lambda names: mp.name in names or proc.poll() is not None, mp.entry.start_timeout_s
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
        where = f" on {mp.entry.host}" if mp.entry.host in self.remote_hosts else ""
        self.say(f"{mp.name} alive{where} (pid {proc.pid})")

    def stop_all(self) -> None:
        """SIGINT every module in reverse start order, wait, then SIGKILL what is left; then the router."""
        self._stopping = True
        running = [
            (mp, mp.proc)
            for mp in reversed(self.processes.values())
            if mp.proc is not None and mp.proc.poll() is None
        ]
        stop_processes([(mp.name, proc) for mp, proc in running], self.say)
        for mp in self.processes.values():
            if mp.proc is not None and mp.proc.returncode is not None and mp.state in ("running", "starting"):
                mp.state = "stopped"
                mp.exit_code = mp.proc.returncode
        # The recorder after the modules, so it keeps their last words (and writes its summary); the
        # router last of all.
        for helper in (self._recorder, self._router):
            if helper is None or helper.proc is None:
                continue
            if helper.proc.poll() is None:
                helper.proc.send_signal(signal.SIGINT)
                try:
                    helper.proc.wait(timeout=STOP_GRACE_S * 3)
                except subprocess.TimeoutExpired:
                    self.say(f"the {helper.name} did not stop in {STOP_GRACE_S * 3:g} s: killing it")
                    helper.proc.kill()
                    helper.proc.wait(timeout=5)
            if helper.state == "running":
                helper.state = "stopped"
                helper.exit_code = helper.proc.returncode

    # -- the run ------------------------------------------------------------------------------------
    def run(self) -> int:
        on_signal = lambda signum: self._events.put(("signal", signum))  # noqa: E731
        with stop_signals(on_signal, (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)):
            return self._run_in_workdir()

    def _run_in_workdir(self) -> int:
        try:
            for root in (None, ModuleStates.SHARED_MEMORY):
                for stale in remove_stale_workdirs(root):
                    self.say(f"removed {stale}, the temporary folder of a launcher that is gone")
            self._workdir = make_workdir()
            (self._workdir / "application.json").write_text(
                json.dumps(self._recording_metadata(), default=str)
            )
            (self._workdir / LAUNCH_FILE).write_text(json.dumps(self.description()))
            self.module_states = ModuleStates(fallback=self._workdir / "state")
            return self._run()
        finally:
            self.stop_all()
            release_router_claim(self.launch_id)
            if self._workdir is not None:
                shutil.rmtree(self._workdir, ignore_errors=True)
            if self.module_states is not None:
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
            watcher = self._watcher = NodeWatcher(node.session, self.network.namespace)
            try:
                if self.remote_hosts:
                    self._remote = RemoteExecutor(
                        node.session,
                        self.launch_id,
                        self.remote_hosts,
                        {FILES_MARK: self.workdir, STATE_MARK: self._module_states().root},
                    )
                    self._remote.wait_for_daemons()
                    self.say(f"daemons of {', '.join(self.remote_hosts)} found")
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
                if self._remote is not None:
                    self.stop_all()  # while the session still reaches the daemons
                    self._remote.close()
                self._watcher = None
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
            if kind == "helper":
                self._tend_helpers()
                continue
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
        rows: list[SupervisedProcess] = [*self.processes.values()]
        rows += [h for h in (self._router, self._recorder) if h is not None and h.proc is not None]
        for row in rows:
            pid = row.proc.pid if row.proc is not None else "-"
            restarts = f", {row.restarts} restart(s)" if row.restarts else ""
            self.say(
                f"  {row.name:<{self._width}} {row.state:<9} pid {pid} {_exit_text(row.exit_code)}{restarts}"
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
    log_dir: Path | None = None,
) -> int:
    overrides = list(overrides)
    app = load_application(path, overrides, params, host=host)
    launcher = Launcher(
        app, host, output=output, record=record, app_file=Path(path), overrides=overrides, log_dir=log_dir
    )
    return launcher.run()
