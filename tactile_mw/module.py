"""The module runtime, like YARP's RFModule.

A module is a class with a pydantic config model and typed ports declared on the class::

    class Echo(Module[EchoConfig]):
        config_model = EchoConfig
        default_name = "echo"
        default_connections = {"taps": "sensor/taps"}   # what `tmw run echo` reads when not told
        taps = Input(Tap, handler="on_tap")
        out = Output(Tap, "taps")                        # published as /<name>/taps

        def on_tap(self, tap: Tap) -> None:
            self.out.publish(tap)

Connections: a module publishes only under its own name (``/<name>/<output>``) and names no peer. Each
input, and each RPC client of a peer (:class:`Client`), is connected from outside: the config's ``inputs``
and ``clients`` (``{taps: sensor/taps}``, an address ``MODULE/PORT``; ``null`` leaves it unconnected),
which the launcher fills in from the application file, else the module's ``default_connections``. An
input or client connected by neither fails at start, naming the setting to give. A module also serves
RPC services of its own (:class:`Service`, ``/<name>/<service>``) beside its ``/<name>/rpc``.

The runtime owns the loop. Message handlers, the periodic ``update``, RPC commands and ``on_stop`` all
run on one thread, so module code never needs locks. It also gives every module an RPC port
``/<name>/rpc`` with ``help``, ``status``, ``describe``, ``get``, ``set`` and ``quit``, announces the
module and its ports for discovery, and on SIGINT/SIGTERM closes everything and returns within 2 s.

State across restarts: a module that must survive its own crash saves a small JSON-able checkpoint with
``self.save_state(obj)`` (atomic and durable, see :mod:`tactile_mw.state`) whenever it changes something
that must not be lost, and reads it back in ``on_start`` with ``self.restored_state()``: ``None`` on a
fresh start, else what the previous process of the same module saved last. ``self.restarts`` says how
many times the launcher restarted the module (0 for its first process). The launcher gives each module its
own state folder, kept for the length of a launch; ``tmw run --state-dir DIR --restarts N`` does the same
by hand. Without a folder the state lives in memory (a new process starts fresh)::

    def on_start(self) -> None:
        saved = self.restored_state() or {}
        self.next_id = saved.get("next_id", 1)

    def send(self) -> None:
        self.save_state({"next_id": self.next_id + 1})   # before the effect: an id is never reused
        ...
"""

from __future__ import annotations

import inspect
import logging
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, Generic, Literal, TypeVar, overload

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from tactile_mw.config import did_you_mean, format_validation_error
from tactile_mw.errors import ConfigError, ModuleError, RpcNoServer, TmwError
from tactile_mw.messages import Message
from tactile_mw.names import check_module_name, connection_port, resolve_port
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node, NodeProtocol, message_schema
from tactile_mw.ports import DEFAULT, Buffering, Latest, Publisher, QoS, Subscriber
from tactile_mw.registry import Registry
from tactile_mw.rpc import RpcClient
from tactile_mw.signals import stop_signals
from tactile_mw.state import StateStore

log = logging.getLogger("tactile_mw.module")

MsgT = TypeVar("MsgT", bound=Message)
ReqT = TypeVar("ReqT", bound=Message)
RepT = TypeVar("RepT", bound=Message)


class ModuleConfig(BaseModel):
    """Settings every module has; a module's own config model derives from it.

    ``inputs`` and ``clients`` connect the module's inputs and RPC clients: input (or client) name ->
    ``MODULE/PORT`` it reads (``tactile_sensor/taps``, ``sim_world/robot``), or ``null`` for none. What is
    not named keeps the module's ``default_connections``.
    """

    model_config = ConfigDict(extra="forbid")

    name: str | None = Field(default=None, description="instance name; default: the module's own")
    period_s: float | None = Field(default=None, gt=0, description="period of update(); default: module's")
    inputs: dict[str, str | None] = Field(
        default_factory=dict, description="input -> MODULE/PORT it reads (null: unconnected)"
    )
    clients: dict[str, str | None] = Field(
        default_factory=dict, description="RPC client -> MODULE/SERVICE it calls (null: unconnected)"
    )


ConfigT = TypeVar("ConfigT", bound=ModuleConfig)


class Command(Message):
    """A request to a module's RPC port: ``command`` and its arguments, as on a YARP rpc port."""

    schema_name = "tmw.Command"
    # Each command travels on a key of its own, <ns>/<module>/rpc/<command>: access control tells them apart.
    rpc_route_field: ClassVar[str] = "command"
    command: str
    args: list[str] = Field(default_factory=list)


class CommandReply(Message):
    schema_name = "tmw.CommandReply"
    ok: bool
    text: str = ""
    data: Any = None


class Client(Generic[ReqT, RepT]):
    """An RPC client of a peer, named by its attribute and connected like an input: the config's
    ``clients`` (``{world: sim_world/rpc}``), else the module's ``default_connections``. Unconnected
    (``null``), each call raises :class:`RpcNoServer`, as for a peer that is not running."""

    direction: ClassVar[str] = "client"

    def __init__(self, request: type[ReqT], reply: type[RepT], *, timeout: float = 2.0) -> None:
        self.msg_type = request
        self.reply_type = reply
        self.timeout = timeout
        self.attr = ""

    def __set_name__(self, owner: type, attr: str) -> None:
        self.attr = attr

    @overload
    def __get__(self, obj: None, owner: type) -> Client[ReqT, RepT]: ...
    @overload
    def __get__(self, obj: object, owner: type) -> RpcClient[ReqT, RepT]: ...
    def __get__(self, obj: object | None, owner: type) -> Any:
        if obj is None:
            return self
        raise ModuleError(f"client {self.attr!r} is used before the module started")


class Service(Generic[ReqT, RepT]):
    """An RPC service the module serves at ``/<name>/<attribute>``; ``handler`` names the method that
    answers, run on the module's thread."""

    direction: ClassVar[str] = "service"

    def __init__(self, request: type[ReqT], reply: type[RepT], *, handler: str) -> None:
        self.msg_type = request
        self.reply_type = reply
        self.handler = handler
        self.attr = ""

    def __set_name__(self, owner: type, attr: str) -> None:
        self.attr = attr


class _Unconnected:
    """The client of a connection left open: every call says so, as a peer that is not there would."""

    def __init__(self, module: str, attr: str) -> None:
        self.port = ""
        self._text = f"{module}: client {attr} is not connected (clients.{attr} is null)"

    def call(self, request: Message, timeout: float | None = None) -> Any:
        raise RpcNoServer(self._text)

    def close(self) -> None:
        """Nothing to close."""


class _PortDecl:
    def __init__(self, msg_type: type[Message], name: str | None) -> None:
        self.msg_type = msg_type
        self.name = name
        self.attr = ""

    def __set_name__(self, owner: type, attr: str) -> None:
        self.attr = attr
        if self.name is None:
            self.name = attr

    @property
    def declared(self) -> str:
        return self.name or self.attr


class Input(_PortDecl, Generic[MsgT]):
    """An input port, named by its attribute. It names no port: what it reads is its connection (the
    config's ``inputs``, else the module's ``default_connections``). ``handler`` names a method called for
    each message on the module's thread."""

    direction: ClassVar[str] = "in"

    def __init__(
        self,
        msg_type: type[MsgT],
        *,
        buffering: Buffering | None = None,
        handler: str | None = None,
    ) -> None:
        super().__init__(msg_type, None)
        self.buffering = buffering or Latest()
        self.handler = handler

    @overload
    def __get__(self, obj: None, owner: type) -> Input[MsgT]: ...
    @overload
    def __get__(self, obj: object, owner: type) -> Subscriber[MsgT]: ...
    def __get__(self, obj: object | None, owner: type) -> Any:
        if obj is None:
            return self
        if self.attr in getattr(obj, "_unconnected", ()):
            raise ModuleError(f"input {self.attr!r} is not connected (inputs.{self.attr} is null)")
        raise ModuleError(f"input {self.attr!r} is used before the module started")


class Output(_PortDecl, Generic[MsgT]):
    """An output port with its quality of service."""

    direction: ClassVar[str] = "out"

    def __init__(self, msg_type: type[MsgT], name: str | None = None, *, qos: QoS = DEFAULT) -> None:
        if name is not None and name.startswith("/"):
            raise ModuleError(
                f"Output {name!r}: a module publishes under its own name only; give a relative name "
                "and connect the reader's input to it in the application"
            )
        super().__init__(msg_type, name)
        self.qos = qos

    @overload
    def __get__(self, obj: None, owner: type) -> Output[MsgT]: ...
    @overload
    def __get__(self, obj: object, owner: type) -> Publisher[MsgT]: ...
    def __get__(self, obj: object | None, owner: type) -> Any:
        if obj is None:
            return self
        raise ModuleError(f"output {self.attr!r} is used before the module started")


#: What a module reads and calls: an input or an RPC client, each connected to a peer's port.
Connection = Input[Any] | Client[Any, Any]


def rpc_command(name: str, help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Mark a method ``(self, *args: str) -> Any`` as an extra command of the module's RPC port."""

    def mark(func: Callable[..., Any]) -> Callable[..., Any]:
        func.__tmw_command__ = (name, help)  # type: ignore[attr-defined]
        return func

    return mark


#: Attributes every module instance has; a port of the same name would hide one.
_INSTANCE_ATTRS = frozenset(
    {"config", "name", "period_s", "lifecycle", "node", "exit_code", "started_at", "application"}
)

State = Literal["created", "starting", "running", "stopping", "stopped"]


@dataclass
class _Counters:
    handler_errors: int = 0
    updates: int = 0
    overruns: int = 0


class Module(Generic[ConfigT]):
    """Base class of modules. Override ``on_start``, ``update``, handlers and ``on_stop`` as needed.

    Class attributes: ``config_model`` (the pydantic config), ``default_name``, ``default_period_s``
    (``None``: no periodic update), ``runtime_params`` (config fields ``set`` may change while running;
    ``on_set`` is called after each).
    """

    config_model: ClassVar[type[ModuleConfig]] = ModuleConfig
    default_name: ClassVar[str] = "module"
    default_period_s: ClassVar[float | None] = None
    runtime_params: ClassVar[tuple[str, ...]] = ()
    description: ClassVar[str] = ""
    #: Input or client name -> ``MODULE/PORT`` it reads when neither the config nor the application says
    #: (``tmw run`` alone); the module's peers under their default names.
    default_connections: ClassVar[dict[str, str | None]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for attr, value in vars(cls).items():
            if isinstance(value, Input | Output | Client | Service) and (
                hasattr(Module, attr) or attr in _INSTANCE_ATTRS
            ):
                raise ModuleError(
                    f"{cls.__name__}.{attr}: a port may not be named like Module.{attr}; rename it"
                )
        connectable = {decl.attr for decl in cls.connection_declarations()}
        for attr in cls.default_connections:
            if attr not in connectable:
                raise ModuleError(
                    f"{cls.__name__}.default_connections: {attr!r} is no input or client"
                    f"{did_you_mean(attr, connectable)}"
                )

    def __init__(self, config: ConfigT) -> None:
        self.config = config
        self.name = check_module_name(config.name or self.default_name)
        self.period_s = config.period_s if config.period_s is not None else self.default_period_s
        self.lifecycle: State = "created"
        self.node: NodeProtocol | None = None
        self.exit_code = 0
        self.started_at = 0.0
        self._counters = _Counters()
        self._events: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._stop_reason = ""
        self._stop_requested = threading.Event()
        self._ports: dict[str, Subscriber[Any] | Publisher[Any]] = {}
        self._unconnected: set[str] = set()
        self._logged_errors: set[str] = set()
        self._state = StateStore()
        self._restored: Any = None
        for decl in self.port_declarations():
            handler = getattr(decl, "handler", None)
            if handler is not None and not callable(getattr(self, handler, None)):
                raise ModuleError(f"{type(self).__name__}: input {decl.attr} names no method {handler}")
        #: What the launcher that started this module ran (application file, overrides, parameters), handed
        #: over with ``tmw run --application FILE``; None when started by hand.
        self.application: dict[str, Any] | None = None

    # -- what modules override ----------------------------------------------------------------------
    def on_start(self) -> None:
        """Called once ports are open, before any message or update."""

    def update(self) -> None:
        """Called every ``period_s`` seconds when a period is set."""

    def on_stop(self) -> None:
        """Called once before ports close."""

    def on_set(self, param: str, value: Any) -> None:
        """Called after ``set`` changed a runtime parameter."""

    def status(self) -> dict[str, Any]:
        """Extra fields for the ``status`` command."""
        return {}

    # -- what modules call ----------------------------------------------------------------------------
    def request_stop(self, reason: str = "", exit_code: int = 0) -> None:
        """Ask the runtime to stop after the current callback (thread-safe)."""
        self._stop_reason = reason or self._stop_reason
        self.exit_code = exit_code or self.exit_code
        self._stop_requested.set()
        self._events.put(None)

    def call_soon(self, func: Callable[[], None]) -> None:
        """Run ``func`` on the module's thread (thread-safe), e.g. from a backend's own thread."""
        self._events.put(func)

    @property
    def restarts(self) -> int:
        """How many times the launcher restarted this module before this process (0: the first)."""
        return self._state.restarts

    @property
    def stop_reason(self) -> str:
        """Why the module is stopping (``signal SIGINT``, ``quit requested over rpc``, ...); "" if unknown."""
        return self._stop_reason

    def restored_state(self) -> Any:
        """What the previous process of this module saved last with :meth:`save_state`; ``None`` if none."""
        return self._restored

    def save_state(self, state: Any) -> None:
        """Checkpoint ``state`` (plain JSON) so that a restarted process finds it; atomic and durable."""
        self._state.save(state)

    def attach_state(self, store: StateStore) -> None:
        """Give the module its state store and read what it holds; the runtime calls it before on_start."""
        self._state = store
        self._restored = store.load()

    # -- declarations ---------------------------------------------------------------------------------
    @classmethod
    def _declared(cls, *kinds: type) -> Iterator[Any]:
        """The class attributes of these declaration types, the subclass's first, each name once."""
        seen: set[str] = set()
        for klass in cls.__mro__:
            for attr, value in vars(klass).items():
                if isinstance(value, kinds) and attr not in seen:
                    seen.add(attr)
                    yield value

    @classmethod
    def port_declarations(cls) -> Iterator[Input[Any] | Output[Any]]:
        return cls._declared(Input, Output)

    @classmethod
    def connection_declarations(cls) -> Iterator[Connection]:
        """The inputs and RPC clients: what the application connects to its peers' outputs and services."""
        return cls._declared(Input, Client)

    @classmethod
    def service_declarations(cls) -> Iterator[Service[Any, Any]]:
        return cls._declared(Service)

    @classmethod
    def check_connections(cls, config: ModuleConfig, where: str = "") -> None:
        """Each name in ``inputs`` and ``clients`` is an input or client of this module; a
        :class:`ConfigError` names the bad one with the close matches."""
        where = where or cls.default_name
        for section, kind in (("inputs", Input), ("clients", Client)):
            declared = [d.attr for d in cls.connection_declarations() if isinstance(d, kind)]
            for name, address in getattr(config, section).items():
                if name not in declared:
                    raise ConfigError(
                        f"{where}.{section}.{name}: {cls.__name__} has no such "
                        f"{section[:-1]}{did_you_mean(name, declared)}"
                    )
                if address is not None:
                    connection_port(address, f"{where}.{section}.{name}")

    @classmethod
    def connection_of(cls, config: ModuleConfig, decl: Connection) -> str | None:
        """The port ``decl`` is connected to (``/module/port``), or ``None`` when left unconnected.

        The config's ``inputs``/``clients`` first, then ``default_connections``; neither is an error."""
        section = "inputs" if isinstance(decl, Input) else "clients"
        given: dict[str, str | None] = getattr(config, section)
        if decl.attr in given:
            address = given[decl.attr]
        elif decl.attr in cls.default_connections:
            address = cls.default_connections[decl.attr]
        else:
            raise ConfigError(
                f"{config.name or cls.default_name}: {section[:-1]} {decl.attr} is not connected: set "
                f"{section}.{decl.attr} to the MODULE/PORT it reads (null leaves it unconnected)"
            )
        return None if address is None else connection_port(address, f"{section}.{decl.attr}")

    def connection(self, attr: str) -> str | None:
        """The port input or client ``attr`` is connected to, ``None`` when unconnected."""
        decl = next((d for d in self.connection_declarations() if d.attr == attr), None)
        if decl is None:
            raise ModuleError(f"{type(self).__name__} has no input or client {attr!r}")
        return self.connection_of(self.config, decl)

    @classmethod
    def rpc_commands(cls) -> dict[str, tuple[str, Callable[..., Any]]]:
        found: dict[str, tuple[str, Callable[..., Any]]] = {}
        for attr in dir(cls):
            func = getattr(cls, attr, None)
            mark = getattr(func, "__tmw_command__", None)
            if mark is not None and func is not None:
                found[mark[0]] = (mark[1], func)
        return found

    def resolved_ports(self) -> list[dict[str, Any]]:
        return [
            {
                "attr": decl.attr,
                "declared": decl.declared,
                "port": self._port_name(decl),
                "direction": decl.direction,
                "schema": decl.msg_type.schema_id(),
            }
            for decl in self.port_declarations()
        ]

    def resolved_clients(self) -> list[dict[str, Any]]:
        """Each RPC client with the service it calls here (``default``: as ``describe`` names it)."""
        return [
            {"attr": d.attr, "schema": d.msg_type.schema_id(), "default": self.connection(d.attr)}
            for d in self.connection_declarations()
            if isinstance(d, Client)
        ]

    def _port_name(self, decl: Input[Any] | Output[Any]) -> str | None:
        if isinstance(decl, Input):
            return self.connection_of(self.config, decl)
        return resolve_port(decl.declared, self.name)

    @classmethod
    def describe(cls) -> dict[str, Any]:
        """Ports and parameters from the schemas, without running (``tmw describe``)."""
        return {
            "module": cls.__name__,
            "default_name": cls.default_name,
            "description": cls.description or inspect.getdoc(cls) or "",
            "period_s": cls.default_period_s,
            "ports": [
                {
                    "attr": decl.attr,
                    "declared": decl.declared,
                    "direction": decl.direction,
                    "schema": decl.msg_type.schema_id(),
                    "message": message_schema(decl.msg_type),
                    **({"default": cls.default_connections.get(decl.attr)} if decl.direction == "in" else {}),
                }
                for decl in cls.port_declarations()
            ],
            "clients": [
                {
                    "attr": d.attr,
                    "schema": d.msg_type.schema_id(),
                    "default": cls.default_connections.get(d.attr),
                }
                for d in cls.connection_declarations()
                if isinstance(d, Client)
            ],
            "services": [
                {"attr": s.attr, "schema": f"{s.msg_type.schema_id()}+{s.reply_type.schema_id()}"}
                for s in cls.service_declarations()
            ],
            "default_connections": dict(cls.default_connections),
            "parameters": cls.config_model.model_json_schema(),
            "runtime_params": list(cls.runtime_params),
            "commands": {name: text for name, (text, _) in cls.rpc_commands().items()},
        }

    # -- the runtime ----------------------------------------------------------------------------------
    def run(self, network: NetworkConfig | None = None, *, state: StateStore | None = None) -> int:
        """Open the node, run until stopped, close everything. Returns the exit code.

        ``state`` is where the module's checkpoint lives (default: in memory, nothing restored). SIGINT and
        SIGTERM stop the module when it runs on the main thread."""
        if state is not None:
            self.attach_state(state)
        try:
            with (
                stop_signals(lambda signum: self.request_stop(f"signal {signal.Signals(signum).name}")),
                Node(self.name, network, ready=False) as node,
            ):
                try:
                    self.start_runtime(node)
                except TmwError as exc:
                    log.error("%s failed to start: %s", self.name, exc)
                    self.exit_code = 1
                    return 1
                node.declare_ready()
                if self.restarts:
                    restored = "its saved state" if self._restored is not None else "no saved state"
                    log.info("%s running again after restart %d, with %s", self.name, self.restarts, restored)
                log.info("%s running (%d ports)", self.name, len(self._ports))
                try:
                    self._loop()
                finally:
                    self.stop_runtime()
            if self._stop_reason:
                log.info("%s stopped: %s", self.name, self._stop_reason)
            return self.exit_code
        finally:
            self.node = None

    # The lifecycle, in the order the runtime calls it; :class:`tactile_mw.testing.MockRuntime` drives a
    # module through the same calls on an in-memory node.
    def start_runtime(self, node: NodeProtocol) -> None:
        """Open the declared ports and the RPC port on ``node``, then run ``on_start``: the module is
        ``running`` when this returns. An error of ``on_start`` propagates (the module is not running)."""
        if self.lifecycle != "created":
            raise ModuleError(f"{self.name} is {self.lifecycle}: a module starts once; make a new instance")
        self.lifecycle = "starting"
        self.node = node
        self._open_ports(node)
        node.rpc_server(f"/{self.name}/rpc", Command, CommandReply, self.handle_command, self.call_soon)
        self.started_at = time.time()
        self.on_start()
        self.lifecycle = "running"

    def run_pending(self, limit: int) -> int:
        """Run up to ``limit`` queued callbacks (handlers, ``call_soon``) without waiting; says how many."""
        ran = 0
        while ran < limit:
            try:
                event = self._events.get_nowait()
            except queue.Empty:
                break
            if event is not None:
                event()
            ran += 1
        return ran

    def run_update(self) -> None:
        """Run ``update`` once, as the period does: an error is counted and logged, and the module goes on."""
        self._counters.updates += 1
        self._safely("update", self.update)

    @property
    def stop_requested(self) -> bool:
        """Whether :meth:`request_stop` was called (by the module, ``quit``, a signal)."""
        return self._stop_requested.is_set()

    @property
    def opened_ports(self) -> Mapping[str, Subscriber[Any] | Publisher[Any]]:
        """The open ports by attribute name (empty before :meth:`start_runtime`)."""
        return MappingProxyType(self._ports)

    def stop_runtime(self) -> None:
        """Run ``on_stop`` (an error is logged) and put the last saved state on the disk; the ports close
        with the node. Safe to call twice."""
        if self.lifecycle not in ("starting", "running"):
            return
        self.lifecycle = "stopping"
        try:
            self._safely("on_stop", self.on_stop)
        finally:
            self._state.close()
            self.lifecycle = "stopped"

    def _open_ports(self, node: NodeProtocol) -> None:
        for decl in self.port_declarations():
            port_name = self._port_name(decl)
            port: Subscriber[Any] | Publisher[Any]
            if port_name is None:
                self._unconnected.add(decl.attr)
                continue
            if isinstance(decl, Input):
                port = node.subscriber(port_name, decl.msg_type, decl.buffering)
                if decl.handler is not None:
                    port.set_ready_callback(self._drainer(port, getattr(self, decl.handler)))
            else:
                port = node.publisher(port_name, decl.msg_type, decl.qos)
            self._ports[decl.attr] = port
            self.__dict__[decl.attr] = port
        for client in self.connection_declarations():
            if not isinstance(client, Client):
                continue
            target = self.connection_of(self.config, client)
            self.__dict__[client.attr] = (
                node.rpc_client(target, client.msg_type, client.reply_type, timeout=client.timeout)
                if target is not None
                else _Unconnected(self.name, client.attr)
            )
        for service in self.service_declarations():
            answer = getattr(self, service.handler, None)
            if not callable(answer):
                raise ModuleError(
                    f"{type(self).__name__}: service {service.attr} names no method {service.handler}"
                )
            node.rpc_server(
                f"/{self.name}/{service.attr}", service.msg_type, service.reply_type, answer, self.call_soon
            )

    def _drainer(self, port: Subscriber[Any], handler: Callable[[Any], None]) -> Callable[[], None]:
        scheduled = threading.Event()

        def drain() -> None:
            scheduled.clear()
            while (msg := port.try_read()) is not None:
                self._safely(f"handler {handler.__name__}", handler, msg)
                if self._stop_requested.is_set():
                    return

        def notify() -> None:
            # On Zenoh's thread: schedule one drain, however many samples arrive before it runs.
            if not scheduled.is_set():
                scheduled.set()
                self._events.put(drain)

        return notify

    def _loop(self) -> None:
        period = self.period_s
        next_update = time.monotonic() + period if period else float("inf")
        while not self._stop_requested.is_set():
            wait = min(next_update - time.monotonic(), 1.0)
            event: Callable[[], None] | None = None
            if wait > 0:
                try:
                    event = self._events.get(timeout=wait)
                except queue.Empty:
                    event = None
            if event is not None:
                event()
            if period and time.monotonic() >= next_update and not self._stop_requested.is_set():
                self.run_update()
                next_update += period
                now = time.monotonic()
                if next_update < now:  # fell behind: skip the missed ticks rather than burst
                    self._counters.overruns += 1
                    next_update = now + period

    def _safely(self, what: str, func: Callable[..., Any], *args: Any) -> None:
        try:
            func(*args)
        except Exception as exc:
            self._counters.handler_errors += 1
            key = f"{what}:{type(exc).__name__}"
            if key not in self._logged_errors:
                self._logged_errors.add(key)
                log.exception(
                    "%s: %s failed; the module keeps running (repeats are counted)", self.name, what
                )

    # -- built-in RPC ---------------------------------------------------------------------------------
    def handle_command(self, request: Command) -> CommandReply:
        """Answer one request of the module's RPC port (the built-in commands and the module's own)."""
        builtins: dict[str, Callable[[list[str]], CommandReply]] = {
            "help": self._cmd_help,
            "status": lambda args: CommandReply(ok=True, data=self.status_report()),
            "describe": lambda args: CommandReply(
                ok=True,
                data={**self.describe(), "ports": self.resolved_ports(), "clients": self.resolved_clients()},
            ),
            "get": self._cmd_get,
            "set": self._cmd_set,
            "quit": self._cmd_quit,
        }
        if request.command in builtins:
            return builtins[request.command](request.args)
        extra = self.rpc_commands().get(request.command)
        if extra is None:
            return CommandReply(ok=False, text=f"unknown command {request.command!r}; try 'help'")
        try:
            result = extra[1](self, *request.args)
        except TypeError as exc:
            return CommandReply(ok=False, text=f"{request.command}: {exc}")
        except TmwError as exc:
            return CommandReply(ok=False, text=str(exc))
        return CommandReply(ok=True, data=result)

    def _cmd_help(self, args: list[str]) -> CommandReply:
        lines = {
            "help": "this list",
            "status": "state, uptime, message counts per port, rejected samples",
            "describe": "ports and parameters with their schemas",
            "get [PARAM]": f"read a parameter ({', '.join(self.runtime_params) or 'none settable'})",
            "set PARAM VALUE": "change a runtime parameter",
            "quit": "stop the module",
        }
        lines.update({name: text for name, (text, _) in self.rpc_commands().items()})
        return CommandReply(ok=True, text="\n".join(f"{k:18} {v}" for k, v in lines.items()), data=lines)

    def status_report(self) -> dict[str, Any]:
        ports = {
            attr: {
                "port": port.port,
                "direction": "in" if isinstance(port, Subscriber) else "out",
                **port.stats.as_dict(),
            }
            for attr, port in self._ports.items()
        }
        rejected = sum(sum(p["rejected"].values()) for p in ports.values())
        return {
            "name": self.name,
            "module": type(self).__name__,
            "state": self.lifecycle,
            "uptime_s": round(time.time() - self.started_at, 3) if self.started_at else 0.0,
            "ports": ports,
            "rejected_total": rejected,
            "handler_errors": self._counters.handler_errors,
            "updates": self._counters.updates,
            "overruns": self._counters.overruns,
            "restarts": self.restarts,
            "state_saves": self._state.saves,
            **self.status(),
        }

    def _cmd_get(self, args: list[str]) -> CommandReply:
        values = self.config.model_dump(mode="json")
        if not args:
            return CommandReply(ok=True, data=values)
        missing = [a for a in args if a not in values]
        if missing:
            return CommandReply(ok=False, text=f"no parameter {missing[0]!r}; known: {', '.join(values)}")
        return CommandReply(ok=True, data={a: values[a] for a in args})

    def _cmd_set(self, args: list[str]) -> CommandReply:
        if len(args) != 2:
            return CommandReply(ok=False, text="usage: set PARAM VALUE")
        param, raw = args
        if param not in self.runtime_params:
            settable = ", ".join(self.runtime_params) or "none"
            return CommandReply(ok=False, text=f"{param!r} cannot change at run time; settable: {settable}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        data = self.config.model_dump()
        data[param] = value
        try:
            new_config = type(self.config).model_validate(data)
        except ValidationError as exc:
            return CommandReply(ok=False, text=format_validation_error(exc, ""))
        self.config = new_config
        new_value = getattr(new_config, param)
        self._safely("on_set", self.on_set, param, new_value)
        return CommandReply(ok=True, text=f"{param} = {new_value!r}", data={param: new_value})

    def _cmd_quit(self, args: list[str]) -> CommandReply:
        self.request_stop("quit requested over rpc")
        return CommandReply(ok=True, text=f"{self.name} stopping")


#: Modules known to ``tmw run``: entry points of group ``tactile_mw.modules`` and any registered here.
modules: Registry[Module[Any]] = Registry("module", group="tactile_mw.modules")


def build_module(target: str | type[Module[Any]], config_data: dict[str, Any] | None = None) -> Module[Any]:
    """Resolve a module by registry name, ``package.module:Class`` path or class, and configure it."""
    cls = modules.load(target) if isinstance(target, str) else target
    if not (isinstance(cls, type) and issubclass(cls, Module)):
        raise ConfigError(f"{target!r} is not a Module subclass")
    try:
        config = cls.config_model.model_validate(config_data or {})
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, cls.default_name)) from None
    cls.check_connections(config)
    for decl in cls.connection_declarations():
        cls.connection_of(config, decl)  # an input connected by nothing fails here, before any port opens
    return cls(config)
