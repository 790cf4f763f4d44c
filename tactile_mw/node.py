"""A node: one Zenoh session, the ports declared on it, and its presence in discovery.

Use it as a context manager so the session is closed on every path (a process holding callback
subscribers hangs at exit otherwise)::

    with Node("viewer") as node:
        taps = node.subscriber("/sensor/taps", Tap)
        print(taps.read(timeout=5))
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from types import TracebackType
from typing import Any, Protocol, TypeVar

import zenoh

from tactile_mw.discovery import node_token_key, port_token_key
from tactile_mw.errors import ModuleError, PortError
from tactile_mw.messages import M, Message
from tactile_mw.names import check_module_name, check_port_name, port_key
from tactile_mw.network import NetworkConfig, open_session
from tactile_mw.ports import DEFAULT, Buffering, Publisher, QoS, Subscriber
from tactile_mw.rpc import Executor, Rep, Req, RpcClient, RpcServer

log = logging.getLogger("tactile_mw.node")


class Closable(Protocol):
    def close(self) -> None: ...


RequestT_contra = TypeVar("RequestT_contra", bound=Message, contravariant=True)
ReplyT_co = TypeVar("ReplyT_co", bound=Message, covariant=True)


class RpcCaller(Protocol[RequestT_contra, ReplyT_co]):
    """The client side of an RPC port, as :meth:`NodeProtocol.rpc_client` gives it."""

    port: str

    def call(self, request: RequestT_contra, timeout: float | None = None) -> ReplyT_co: ...

    def close(self) -> None: ...


class NodeProtocol(Protocol):
    """What a module and its backends may use of a node: its identity, ports and RPC.

    :class:`Node` (over Zenoh) and :class:`tactile_mw.testing.MockNode` (in memory) both implement it, and
    mypy checks both against it where the runtime hands a node to :meth:`Module.start
    <tactile_mw.module.Module.start>` and a module to a backend's ``open``. Code that needs more (the
    Zenoh session, for discovery) asks ``isinstance(node, Node)`` and says what it does without one.
    """

    @property
    def name(self) -> str: ...

    @property
    def namespace(self) -> str: ...

    def key(self, port: str) -> str:
        """The Zenoh key of ``port`` in this node's namespace."""
        ...

    def publisher(self, port: str, msg_type: type[M], qos: QoS = DEFAULT) -> Publisher[M]: ...

    def subscriber(
        self,
        port: str,
        msg_type: type[M],
        buffering: Buffering | None = None,
        callback: Callable[[M], None] | None = None,
        inline: bool = False,
    ) -> Subscriber[M]: ...

    def rpc_server(
        self,
        port: str,
        request_type: type[Req],
        reply_type: type[Rep],
        handler: Callable[[Req], Rep],
        executor: Executor | None = None,
    ) -> Closable: ...

    def rpc_client(
        self, port: str, request_type: type[Req], reply_type: type[Rep], timeout: float = 2.0
    ) -> RpcCaller[Req, Rep]: ...


class Node:
    """Owns a session; every port it makes is closed with it.

    ``announce`` makes the node and its ports visible to ``tmw list``; tools (``tmw echo`` and friends)
    pass ``announce=False``. A second node announcing the same name is refused. With ``ready=False`` the
    node's own token waits for :meth:`declare_ready`, so that others who wait for it to be alive (the
    launcher, a controller) see it only once it can serve (the module runtime: after ``on_start``).
    """

    def __init__(
        self, name: str, network: NetworkConfig | None = None, *, announce: bool = True, ready: bool = True
    ) -> None:
        self.name = check_module_name(name)
        self.network = network or NetworkConfig()
        self.namespace = self.network.namespace
        self.announce = announce
        self.session: zenoh.Session = open_session(self.network)
        self._ports: list[Closable] = []
        self._tokens: list[zenoh.LivelinessToken] = []
        self._closed = False
        self._ready = False
        try:
            if announce:
                self._refuse_duplicate()
                if ready:
                    self.declare_ready()
        except BaseException:
            self.session.close()
            raise

    def declare_ready(self) -> None:
        """Announce the node itself (once)."""
        if self.announce and not self._ready:
            self._ready = True
            token = self.session.liveliness().declare_token(node_token_key(self.namespace, self.name))
            self._tokens.append(token)

    def _refuse_duplicate(self) -> None:
        key = node_token_key(self.namespace, self.name)
        for reply in self.session.liveliness().get(key, timeout=1.0):
            if reply.ok is not None:
                raise ModuleError(
                    f"a module named {self.name!r} is already running in namespace {self.namespace!r}; "
                    "stop it or give this one another name (--name)"
                )

    def key(self, port: str) -> str:
        return port_key(self.namespace, port)

    def _track(self, port: Any, direction: str, schema: str, name: str) -> None:
        self._ports.append(port)
        if self.announce:
            token_key = port_token_key(self.namespace, self.name, direction, schema, name)
            self._tokens.append(self.session.liveliness().declare_token(token_key))

    def _check_open(self) -> None:
        if self._closed:
            raise PortError(f"node {self.name} is closed")

    def publisher(self, port: str, msg_type: type[M], qos: QoS = DEFAULT) -> Publisher[M]:
        self._check_open()
        check_port_name(port)
        pub = Publisher(self.session, self.key(port), port, msg_type, qos)
        self._track(pub, "out", msg_type.schema_id(), port)
        return pub

    def subscriber(
        self,
        port: str,
        msg_type: type[M],
        buffering: Buffering | None = None,
        callback: Callable[[M], None] | None = None,
        inline: bool = False,
    ) -> Subscriber[M]:
        self._check_open()
        check_port_name(port)
        sub = Subscriber(self.session, self.key(port), port, msg_type, buffering, callback, inline)
        self._track(sub, "in", msg_type.schema_id(), port)
        return sub

    def rpc_server(
        self,
        port: str,
        request_type: type[Req],
        reply_type: type[Rep],
        handler: Callable[[Req], Rep],
        executor: Executor | None = None,
    ) -> RpcServer[Req, Rep]:
        self._check_open()
        check_port_name(port)
        server = RpcServer(self.session, self.key(port), port, request_type, reply_type, handler, executor)
        self._track(server, "rpc", f"{request_type.schema_id()}+{reply_type.schema_id()}", port)
        return server

    def rpc_client(
        self, port: str, request_type: type[Req], reply_type: type[Rep], timeout: float = 2.0
    ) -> RpcClient[Req, Rep]:
        self._check_open()
        check_port_name(port)
        client = RpcClient(self.session, self.key(port), port, request_type, reply_type, timeout)
        # Announced as "call", so a live graph shows who calls whom as it shows who reads what.
        self._track(client, "call", f"{request_type.schema_id()}+{reply_type.schema_id()}", port)
        return client

    def close(self) -> None:
        """Close ports, withdraw from discovery, close the session. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            for port in reversed(self._ports):
                port.close()
            for token in self._tokens:
                token.undeclare()
        finally:
            self._ports.clear()
            self._tokens.clear()
            self.session.close()

    def __enter__(self) -> Node:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def message_schema(msg_type: type[Message]) -> dict[str, Any]:
    """The JSON schema of a message type, with its wire identity (for ``tmw describe``)."""
    schema = msg_type.model_json_schema()
    schema["x-schema-id"] = msg_type.schema_id()
    return schema
