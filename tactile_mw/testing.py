"""Test a module's logic without a network, like dora's MockNode.

``MockRuntime(module)`` opens the module's ports in memory: ``feed`` delivers a message to an input (through
the real codec and buffer, so bad samples are rejected exactly as on the network), ``outputs`` lists what
the module published, ``tick`` runs ``update``, ``command`` talks to its RPC port. Several runtimes can
share one :class:`MockBus`, so modules wired by port name talk to each other in-process.

``state`` gives the module a :class:`tactile_mw.state.StateStore`, as ``tmw run --state-dir`` does: a
crash and restart is a second module instance run with ``StateStore(same_folder, restarts=1)``.

:func:`check_module` and :func:`check_backend` check an implementation against the contract the runtime
relies on, as Gymnasium's ``check_env`` does for environments: declared ports, a strict config whose
defaults validate, the lifecycle on a :class:`MockRuntime` (starts, answers ``help``, ``status`` and
``describe``, stops cleanly, ends every thread it started). They raise
:class:`~tactile_mw.errors.ConformanceError` listing every problem found::

    check_module("tactile_sensor")           # a registered name, a "pkg.mod:Class" path or a class
    check_backend("sim", sensor_backends)    # a backend by name in its kind's registry
    check_backend(LabSkin, sensor_backends, params={"port": "/dev/ttyACM0"})
"""

from __future__ import annotations

import inspect
import json
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any, Generic

from pydantic import BaseModel, ValidationError

from tactile_mw.backends import Backend, BackendParams, BackendRegistry
from tactile_mw.config import format_validation_error
from tactile_mw.errors import ConformanceError, ModuleError, RpcNoServer, TmwError
from tactile_mw.messages import M, Message, decode, encode
from tactile_mw.module import Command, CommandReply, Input, Module, ModuleConfig, Output
from tactile_mw.module import modules as module_registry
from tactile_mw.names import check_module_name, check_port_name, connection_port, resolve_port
from tactile_mw.node import Closable
from tactile_mw.ports import DEFAULT, Buffering, Publisher, QoS, Subscriber
from tactile_mw.rpc import Executor, Rep, Req
from tactile_mw.state import StateStore

MAX_EVENTS_PER_PUMP = 100_000


class MockBus:
    """In-memory transport shared by mock nodes: publishing on a port delivers to its subscribers."""

    def __init__(self) -> None:
        self.subscribers: dict[str, list[Subscriber[Any]]] = defaultdict(list)
        self.frames: dict[str, list[bytes]] = defaultdict(list)
        self.order: list[str] = []  # the port of every frame, in publication order
        self.rpc: dict[str, Callable[[Any], Any]] = {}
        self.runtimes: list[MockRuntime] = []

    def deliver(self, port: str, payload: bytes) -> None:
        self.frames[port].append(payload)
        self.order.append(port)
        for sub in self.subscribers[port]:
            sub.inject(payload)

    def pump(self) -> int:
        """Run every runtime's pending events until all are idle; returns how many ran."""
        total = 0
        while True:
            ran = sum(runtime.pump() for runtime in self.runtimes)
            total += ran
            if ran == 0 or total > MAX_EVENTS_PER_PUMP:
                return total


class _MockRpcServer:
    def __init__(self, bus: MockBus, port: str) -> None:
        self._bus = bus
        self.port = port

    def close(self) -> None:
        self._bus.rpc.pop(self.port, None)


class _MockRpcClient(Generic[Req, Rep]):
    def __init__(self, bus: MockBus, port: str, reply_type: type[Rep]) -> None:
        self._bus = bus
        self.port = port
        self.reply_type = reply_type

    def call(self, request: Req, timeout: float | None = None) -> Rep:
        handler = self._bus.rpc.get(self.port)
        if handler is None:
            raise RpcNoServer(f"nobody serves {self.port}")
        return decode(encode(handler(request)), self.reply_type)

    def close(self) -> None:
        pass


class MockNode:
    """Stands in for :class:`tactile_mw.node.Node` (both implement :class:`NodeProtocol`); frames still go
    through the codec. ``close`` closes every port it made, as a real node does."""

    def __init__(self, name: str = "mock", bus: MockBus | None = None, namespace: str = "tmw") -> None:
        self.name = name
        self.namespace = namespace
        self.bus = bus or MockBus()
        self.opened: list[Closable] = []
        self.closed = False

    def key(self, port: str) -> str:
        return f"{self.namespace}{port}"

    def publisher(self, port: str, msg_type: type[M], qos: QoS = DEFAULT) -> Publisher[M]:
        pub = Publisher(None, self.key(port), port, msg_type, qos, sink=lambda b: self.bus.deliver(port, b))
        self.opened.append(pub)
        return pub

    def subscriber(
        self,
        port: str,
        msg_type: type[M],
        buffering: Buffering | None = None,
        callback: Callable[[M], None] | None = None,
        inline: bool = False,
    ) -> Subscriber[M]:
        sub = Subscriber(None, self.key(port), port, msg_type, buffering, callback, inline)
        self.bus.subscribers[port].append(sub)
        self.opened.append(_Unsubscribe(self.bus, port, sub))
        return sub

    def rpc_server(
        self,
        port: str,
        request_type: type[Req],
        reply_type: type[Rep],
        handler: Callable[[Req], Rep],
        executor: Executor | None = None,
    ) -> _MockRpcServer:
        self.bus.rpc[port] = handler
        server = _MockRpcServer(self.bus, port)
        self.opened.append(server)
        return server

    def rpc_client(
        self, port: str, request_type: type[Req], reply_type: type[Rep], timeout: float = 2.0
    ) -> _MockRpcClient[Req, Rep]:
        client: _MockRpcClient[Req, Rep] = _MockRpcClient(self.bus, port, reply_type)
        self.opened.append(client)
        return client

    def close(self) -> None:
        """Close every port this node made (the bus forgets its subscribers and servers). Safe twice."""
        if self.closed:
            return
        self.closed = True
        for port in reversed(self.opened):
            port.close()
        self.opened.clear()


class _Unsubscribe:
    """Closes an in-memory subscriber and takes it off the bus."""

    def __init__(self, bus: MockBus, port: str, sub: Subscriber[Any]) -> None:
        self._bus, self._port, self._sub = bus, port, sub

    def close(self) -> None:
        self._sub.close()
        self._bus.subscribers[self._port] = [
            s for s in self._bus.subscribers[self._port] if s is not self._sub
        ]


class MockRuntime:
    """Runs one module's callbacks synchronously on the caller's thread, through the module's own lifecycle
    (:meth:`Module.start_runtime`, :meth:`Module.handle_command`, :meth:`Module.stop_runtime`)."""

    def __init__(
        self, module: Module[Any], bus: MockBus | None = None, *, state: StateStore | None = None
    ) -> None:
        self.module = module
        if state is not None:
            module.attach_state(state)
        self.bus = bus or MockBus()
        self.node = MockNode(module.name, self.bus)
        try:
            module.start_runtime(self.node)
        except BaseException:
            self.node.close()
            raise
        self.bus.runtimes.append(self)

    def feed(self, attr: str, msg: Message) -> None:
        """Deliver ``msg`` to the input ``attr`` and run the handlers it triggers."""
        self.feed_raw(attr, encode(msg, seq=msg.seq or 1, stamp=msg.stamp or time.time()))

    def feed_raw(self, attr: str, payload: bytes) -> None:
        port = self.module.opened_ports.get(attr)
        if not isinstance(port, Subscriber):
            raise ModuleError(f"{attr!r} is not an input of {type(self.module).__name__}")
        port.inject(payload)
        self.bus.pump()

    def pump(self) -> int:
        return self.module.run_pending(MAX_EVENTS_PER_PUMP)

    def tick(self, times: int = 1) -> None:
        for _ in range(times):
            self.module.run_update()
            self.bus.pump()

    def outputs(self, attr: str) -> list[Any]:
        """Every message the module published on output ``attr``, decoded."""
        port = self.module.opened_ports.get(attr)
        if not isinstance(port, Publisher):
            raise ModuleError(f"{attr!r} is not an output of {type(self.module).__name__}")
        return [decode(frame, port.msg_type) for frame in self.bus.frames[port.port]]

    def command(self, command: str, *args: str) -> CommandReply:
        reply = self.module.handle_command(Command(command=command, args=list(args)))
        self.bus.pump()
        return reply

    @property
    def stop_requested(self) -> bool:
        return self.module.stop_requested

    def stop(self) -> None:
        """Stop the module as the runtime does: ``on_stop``, then its node closes every port."""
        try:
            self.module.stop_runtime()
        finally:
            self.node.close()
            if self in self.bus.runtimes:
                self.bus.runtimes.remove(self)

    def crash(self) -> None:
        """End the module as ``kill -9`` would: off the bus at once, without ``on_stop``.

        What it saved with ``save_state`` stays in its store, for a new runtime of the module to restore."""
        self.node.close()
        if self in self.bus.runtimes:
            self.bus.runtimes.remove(self)
        self.module.lifecycle = "stopped"


# -- conformance ------------------------------------------------------------------------------------------
#: How long what a module or backend started may take to end once it stopped.
THREADS_END_WITHIN_S = 5.0
#: The methods a module overrides, called by the runtime with these arguments (beyond ``self``).
_MODULE_HOOKS = {"on_start": 0, "update": 0, "on_stop": 0, "on_set": 2, "status": 0}
_BUILTIN_COMMANDS = ("help", "status", "describe", "get", "set", "quit")


def check_module(target: type[Module[Any]] | str, config: dict[str, Any] | None = None) -> None:
    """Check a module class (or registered name, or ``"pkg.mod:Class"``) against the runtime's contract.

    Declarations: a config model deriving from :class:`~tactile_mw.module.ModuleConfig` with
    ``extra="forbid"`` whose defaults (or ``config``) validate, ports of :class:`Message` types with valid
    names, handlers that exist, settable parameters that are config fields, commands not named like the
    built-in ones, overridden hooks the runtime can call, a ``describe`` that is JSON. Lifecycle: the module
    starts on a :class:`MockRuntime`, answers ``help``, ``status`` and ``describe``, stops on ``quit`` and
    ``stop`` with no error counted, leaves no port on the bus and no thread of its own running.
    """
    cls = _load_module_class(target)
    where = cls.__name__
    problems = _model_problems(cls.config_model, ModuleConfig, "config_model")
    problems += _override_problems(cls, Module, _MODULE_HOOKS)
    problems += _port_problems(cls)
    fields = set(cls.config_model.model_fields)
    problems += [
        f"runtime_params names {p!r}, which is no field of {cls.config_model.__name__}"
        for p in cls.runtime_params
        if p not in fields
    ]
    problems += [
        f"rpc command {name!r} hides the built-in command of that name; rename it"
        for name in cls.rpc_commands()
        if name in _BUILTIN_COMMANDS
    ]
    problems += _json_problems("describe()", cls.describe)
    module_config: ModuleConfig | None = None
    try:
        module_config = cls.config_model.model_validate(config or {})
    except ValidationError as exc:
        which = "the given config" if config else "the default config (no settings)"
        problems.append(f"{which} does not validate: {format_validation_error(exc, cls.default_name)}")
    if problems or module_config is None:
        raise ConformanceError(_report(where, problems))
    _raise_if(where, _module_lifecycle_problems(cls, module_config))


def check_backend(
    target: type[Backend] | str,
    registry: BackendRegistry[Any] | None = None,
    *,
    params: dict[str, Any] | None = None,
    open_it: bool = True,
    prepare: Callable[[Any], None] | None = None,
) -> None:
    """Check a backend class (or its name in ``registry``) against the contract of its kind.

    The class derives from the kind's base (``registry.base``; :class:`~tactile_mw.backends.Backend` without
    a registry) and leaves no abstract method unimplemented; the methods it overrides take what the base's
    take; its ``Params`` model forbids unknown fields and validates with ``params`` (default: none given).
    Lifecycle (unless ``open_it=False``, for a machine without the device or its SDK): it opens on an
    in-memory node, reports a JSON ``status``, closes, and every thread it started has ended. ``prepare``
    is given the backend before ``open``, to hand it what its module would (e.g. a robot's world client).
    """
    if isinstance(target, str):
        if registry is None:
            raise ConformanceError(f"check_backend({target!r}): pass the registry the name is in")
        cls = registry.load(target)
    else:
        cls = target
    base: type[Backend] = registry.base if registry is not None else Backend
    where = getattr(cls, "__name__", repr(cls))
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ConformanceError(_report(where, [f"is not a subclass of {base.__name__}"]))
    problems: list[str] = []
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(getattr(cls, "__abstractmethods__", ())))
        problems.append(f"leaves abstract methods of {base.__name__} unimplemented: {missing}")
    problems += _override_problems(cls, base, _public_methods(base))
    problems += _model_problems(cls.Params, BackendParams, "Params")
    backend_params: BackendParams | None = None
    try:
        backend_params = cls.Params.model_validate(params or {})
    except ValidationError as exc:
        which = "the given params" if params else "no params (the defaults)"
        problems.append(
            f"{which} do not validate: {format_validation_error(exc, 'params')}; "
            "pass check_backend(..., params={...}) as a config would"
        )
    if problems or backend_params is None:
        raise ConformanceError(_report(where, problems))
    if open_it:
        _raise_if(where, _backend_lifecycle_problems(cls, backend_params, prepare))


def _load_module_class(target: type[Module[Any]] | str) -> type[Module[Any]]:
    cls = module_registry.load(target) if isinstance(target, str) else target
    if not (isinstance(cls, type) and issubclass(cls, Module)):
        raise ConformanceError(f"{target!r} is not a Module subclass")
    return cls


def _model_problems(model: Any, base: type[BaseModel], attr: str) -> list[str]:
    if not (isinstance(model, type) and issubclass(model, base)):
        return [f"{attr} must be a subclass of {base.__name__}"]
    problems = []
    if model.model_config.get("extra") != "forbid":
        problems.append(
            f"{attr} {model.__name__} must forbid unknown fields "
            '(model_config = ConfigDict(extra="forbid")), so that a misspelt setting fails at load'
        )
    problems += _json_problems(f"{attr}.model_json_schema()", model.model_json_schema)
    return problems


def _public_methods(base: type) -> dict[str, int]:
    """The public methods of ``base`` with how many arguments beyond ``self`` the callers pass."""
    counts = {}
    for name, func in inspect.getmembers(base, inspect.isfunction):
        if not name.startswith("_"):
            counts[name] = len(inspect.signature(func).parameters) - 1
    return counts


def _override_problems(cls: type, base: type, methods: dict[str, int]) -> list[str]:
    problems = []
    for name, n_args in methods.items():
        override = getattr(cls, name, None)
        if override is None or override is getattr(base, name, None) or not inspect.isfunction(override):
            continue
        try:
            inspect.signature(override).bind(None, *([None] * n_args))
        except TypeError:
            problems.append(
                f"{_call_form(name, override)} cannot be called as "
                f"{base.__name__}.{_call_form(name, getattr(base, name))}"
            )
    return problems


def _call_form(name: str, func: Callable[..., Any]) -> str:
    """``name(self, a, b=...)``: what a caller must pass, without the annotations."""
    shown = []
    for param in inspect.signature(func).parameters.values():
        stars: dict[inspect._ParameterKind, str] = {param.VAR_POSITIONAL: "*", param.VAR_KEYWORD: "**"}
        text = stars.get(param.kind, "") + param.name
        shown.append(text if param.default is param.empty else f"{text}=...")
    return f"{name}({', '.join(shown)})"


def _port_problems(cls: type[Module[Any]]) -> list[str]:
    problems = []
    resolved: dict[tuple[str, str], str] = {}
    for decl in cls.port_declarations():
        if not (isinstance(decl.msg_type, type) and issubclass(decl.msg_type, Message)):
            problems.append(f"port {decl.attr}: {decl.msg_type!r} is not a Message type")
            continue
        try:
            port = _declared_port(cls, decl)
            decl.msg_type.schema_id()
        except TmwError as exc:
            problems.append(f"port {decl.attr}: {exc}")
            continue
        handler = getattr(decl, "handler", None)
        if handler is not None and not callable(getattr(cls, handler, None)):
            problems.append(f"input {decl.attr} names no method {handler}")
        if port is None:
            continue  # an input the application connects
        other = resolved.setdefault((decl.direction, port), decl.attr)
        if other != decl.attr:
            problems.append(f"ports {other} and {decl.attr} are both {decl.direction} on {port}")
    return problems


def _declared_port(cls: type[Module[Any]], decl: Input[Any] | Output[Any]) -> str | None:
    """An output's port under the module's default name; an input's default connection, if it has one."""
    if isinstance(decl, Input):
        address = cls.default_connections.get(decl.attr)
        return None if address is None else connection_port(address, f"default_connections.{decl.attr}")
    return check_port_name(resolve_port(decl.declared, check_module_name(cls.default_name)))


def _json_problems(what: str, produce: Callable[[], Any]) -> list[str]:
    try:
        json.dumps(produce())
    except (TypeError, ValueError) as exc:
        return [f"{what} is not plain JSON: {exc}"]
    return []


def _module_lifecycle_problems(cls: type[Module[Any]], config: ModuleConfig) -> list[str]:
    with _ThreadWatch() as threads:
        problems = _module_lifecycle(cls, config)
    return problems + threads.problems


def _module_lifecycle(cls: type[Module[Any]], config: ModuleConfig) -> list[str]:
    module = cls(config)
    try:
        runtime = MockRuntime(module)
    except Exception as exc:  # noqa: BLE001 - the checker reports whatever the module raises
        return [f"does not start on a MockRuntime: {type(exc).__name__}: {exc}"]
    problems = []
    try:
        if module.lifecycle != "running":
            problems.append(f"is {module.lifecycle!r} after start, not 'running'")
        problems += _command_problems(runtime, cls)
        quit_reply = runtime.command("quit")
        if not (quit_reply.ok and runtime.stop_requested):
            problems.append(f"'quit' did not ask the module to stop: {quit_reply.text!r}")
    finally:
        runtime.stop()
    if module.lifecycle != "stopped":
        problems.append(f"is {module.lifecycle!r} after stop, not 'stopped'")
    errors = module.status_report()["handler_errors"]
    if errors:
        problems.append(f"{errors} error(s) in its handlers, update or on_stop (logged above)")
    left = [port for port, subs in runtime.bus.subscribers.items() if subs] + list(runtime.bus.rpc)
    if left:
        problems.append(f"ports still open on the bus after stop: {', '.join(sorted(left))}")
    return problems


def _command_problems(runtime: MockRuntime, cls: type[Module[Any]]) -> list[str]:
    problems = []
    helped = runtime.command("help")
    listed = helped.data if helped.ok and isinstance(helped.data, dict) else {}
    missing = [
        c for c in (*_BUILTIN_COMMANDS, *cls.rpc_commands()) if not any(k.split()[0] == c for k in listed)
    ]
    if missing:
        problems.append(f"'help' does not list {', '.join(missing)}")
    status = runtime.command("status")
    report = status.data if status.ok and isinstance(status.data, dict) else {}
    if report.get("state") != "running" or report.get("name") != runtime.module.name:
        problems.append(f"'status' does not report the running module: {status.text or report!r}")
    module = runtime.module
    declared = {
        decl.attr
        for decl in cls.port_declarations()
        if not (isinstance(decl, Input) and module.connection(decl.attr) is None)  # left unconnected
    }
    if set(report.get("ports", {})) != declared:
        problems.append(
            f"'status' reports ports {sorted(report.get('ports', {}))}, declared and connected "
            f"{sorted(declared)}"
        )
    problems += _json_problems("'status'", lambda: report)
    described = runtime.command("describe")
    if not described.ok or [p["attr"] for p in described.data.get("ports", [])] != [
        d.attr for d in cls.port_declarations()
    ]:
        problems.append(f"'describe' does not describe the declared ports: {described.text!r}")
    problems += _json_problems("'describe'", lambda: described.data)
    return problems


def _backend_lifecycle_problems(
    cls: type[Backend], params: BackendParams, prepare: Callable[[Any], None] | None
) -> list[str]:
    with _ThreadWatch() as threads:
        problems = _backend_lifecycle(cls, params, prepare)
    return problems + threads.problems


def _backend_lifecycle(
    cls: type[Backend], params: BackendParams, prepare: Callable[[Any], None] | None
) -> list[str]:
    node = MockNode(f"check_{cls.__name__.lower()}")
    scheduled: list[Callable[[], None]] = []
    try:
        backend = cls(params)
        if prepare is not None:
            prepare(backend)
        backend.open(node, scheduled.append)
    except Exception as exc:  # noqa: BLE001 - the checker reports whatever the backend raises
        node.close()
        return [f"does not open on an in-memory node: {type(exc).__name__}: {exc}"]
    problems = []
    try:
        status = backend.status()
        if not isinstance(status, dict):
            problems.append(f"status() returns {type(status).__name__}, not a dict")
        problems += _json_problems("status()", lambda: status)
    finally:
        try:
            backend.close()
        except Exception as exc:  # noqa: BLE001 - reported, as any failure of the backend
            problems.append(f"close() failed: {type(exc).__name__}: {exc}")
        node.close()
    return problems


class _ThreadWatch:
    """What the threads started inside the block did: any still running (after a bounded wait) or ended by
    an exception nobody caught is a problem."""

    def __init__(self) -> None:
        self.problems: list[str] = []
        self._died: list[str] = []

    def __enter__(self) -> _ThreadWatch:
        self._before = set(threading.enumerate())
        self._previous_hook = threading.excepthook

        def on_uncaught(args: threading.ExceptHookArgs) -> None:
            name = args.thread.name if args.thread is not None else "?"
            self._died.append(f"{name}: {args.exc_type.__name__}: {args.exc_value}")
            self._previous_hook(args)

        threading.excepthook = on_uncaught
        return self

    def __exit__(self, *exc_info: object) -> None:
        deadline = time.monotonic() + THREADS_END_WITHIN_S
        while True:
            left = [t for t in threading.enumerate() if t not in self._before and t.is_alive()]
            if not left or time.monotonic() > deadline:
                break
            left[0].join(timeout=0.05)
        threading.excepthook = self._previous_hook
        self.problems += [f"a thread died of an uncaught exception: {died}" for died in self._died]
        if left:
            names = ", ".join(sorted(t.name for t in left))
            self.problems.append(
                f"threads still running {THREADS_END_WITHIN_S:g} s after it stopped: {names}; "
                "end them in on_stop (a module) or close (a backend)"
            )


def _report(where: str, problems: list[str]) -> str:
    return f"{where} does not conform:\n" + "\n".join(f"  - {p}" for p in problems)


def _raise_if(where: str, problems: list[str]) -> None:
    if problems:
        raise ConformanceError(_report(where, problems))
