"""Test a module's logic without a network, like dora's MockNode.

``MockRuntime(module)`` opens the module's ports in memory: ``feed`` delivers a message to an input (through
the real codec and buffer, so bad samples are rejected exactly as on the network), ``outputs`` lists what
the module published, ``tick`` runs ``update``, ``command`` talks to its RPC port. Several runtimes can
share one :class:`MockBus`, so modules wired by port name talk to each other in-process.

``state`` gives the module a :class:`tactile_mw.state.StateStore`, as ``tmw run --state-dir`` does: a
crash and restart is a second module instance run with ``StateStore(same_folder, restarts=1)``.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any, Generic

from tactile_mw.errors import ModuleError, RpcNoServer
from tactile_mw.messages import M, Message, decode, encode
from tactile_mw.module import Command, CommandReply, Module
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
