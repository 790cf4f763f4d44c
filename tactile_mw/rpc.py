"""Request/reply ports over Zenoh queryables, like YARP's RpcServer and RpcClient.

A server answers typed requests with typed replies. The handler never runs on Zenoh's thread: queries
are handed to a worker thread of the server's own, or to an executor such as the module runtime's loop
(so module code is never called concurrently). A client call raises :class:`RpcNoServer` when nobody
serves the port, :class:`RpcTimeout` when the server did not answer in time, and
:class:`RpcRemoteError` when it answered with an error.

A request type may name a *route field* (``rpc_route_field``, a class variable): its value becomes the
last chunk of the key each request is sent on, so that a module's commands travel on
``<ns>/<module>/rpc/<command>`` and a router's access-control list can allow or deny each command by
key. Every server takes a request only on its exact key: the port's key, or for a routed type the port's
key and the request's own route value. A query on a wildcard (``<ns>/*/rpc/*``, ``<ns>/**``, ``**``) or
on another command's key is refused with the reason ``wrong-key`` and counted, whatever its payload: a
wildcard can never carry a request past a rule written for exact keys.
"""

from __future__ import annotations

import json
import logging
import queue
import re
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from tactile_mw.errors import DecodeError, RpcError, RpcNoServer, RpcRemoteError, RpcTimeout, TmwError
from tactile_mw.messages import Message, decode, encode
from tactile_mw.ports import ENCODING_PREFIX, PortStats, matching

log = logging.getLogger("tactile_mw.rpc")

Req = TypeVar("Req", bound=Message)
Rep = TypeVar("Rep", bound=Message)
Executor = Callable[[Callable[[], None]], None]

_ERROR_ENCODING = zenoh.Encoding.APPLICATION_JSON
# A route value is one plain key chunk: nothing Zenoh would read as a separator, wildcard or selector.
_PLAIN_CHUNK = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


def route_field(request_type: type[Message]) -> str | None:
    """The field whose value routes a request type's requests (``rpc_route_field``), if it has one."""
    field = getattr(request_type, "rpc_route_field", None)
    return field if isinstance(field, str) else None


def route_value(request: Message, field: str) -> str:
    """The key chunk ``request`` is sent on; raises :class:`RpcError` when it is not a plain chunk."""
    value = getattr(request, field)
    if not isinstance(value, str) or not _PLAIN_CHUNK.fullmatch(value):
        raise RpcError(
            f"{field} {value!r} is not a plain name: use letters, digits, '_', '-' and '.', "
            "with no '/', '*', '$', '?' or '#'"
        )
    return value


class RpcServer(Generic[Req, Rep]):
    """Serves ``handler(request) -> reply`` on ``port``.

    A handler that raises a :class:`TmwError` answers with its message; any other exception is logged
    with its traceback and answered as an internal error, and the server keeps serving.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        port: str,
        request_type: type[Req],
        reply_type: type[Rep],
        handler: Callable[[Req], Rep],
        executor: Executor | None = None,
    ) -> None:
        self.port = port
        self.key = key
        self.request_type = request_type
        self.reply_type = reply_type
        self.stats = PortStats()
        self._handler = handler
        self._closed = False
        self._queue: queue.SimpleQueue[zenoh.Query | None] = queue.SimpleQueue()
        self._executor = executor
        self._worker: threading.Thread | None = None
        self._route = route_field(request_type)
        if executor is None:
            self._worker = threading.Thread(target=self._work, name=f"tmw-rpc{port}", daemon=True)
            self._worker.start()
        self._queryable = session.declare_queryable(
            f"{key}/*" if self._route is not None else key, self._on_query
        )

    def _on_query(self, query: zenoh.Query) -> None:
        # Zenoh's thread: hand over and leave.
        if self._executor is None:
            self._queue.put(query)
        else:
            self._executor(lambda: self._serve(query))

    def _work(self) -> None:
        while True:
            query = self._queue.get()
            if query is None:
                return
            self._serve(query)

    def _serve(self, query: zenoh.Query) -> None:
        try:
            self.stats._received += 1
            payload = query.payload
            try:
                request = decode(payload.to_bytes() if payload is not None else b"", self.request_type)
            except DecodeError as exc:
                self.stats.rejected[exc.reason] += 1
                _reply_error(
                    query, "bad-request", f"{self.port} expects {self.request_type.schema_name}: {exc}"
                )
                return
            refusal = self._wrong_key(str(query.key_expr), request)
            if refusal is not None:
                self.stats.rejected["wrong-key"] += 1
                log.warning("rpc %s: refused a request: %s", self.port, refusal)
                _reply_error(query, "wrong-key", refusal)
                return
            try:
                reply = self._handler(request)
            except TmwError as exc:
                _reply_error(query, type(exc).__name__, str(exc))
                return
            except Exception as exc:
                log.exception("rpc %s: handler failed", self.port)
                _reply_error(query, "internal", f"{type(exc).__name__}: {exc}")
                return
            if type(reply) is not self.reply_type:
                _reply_error(query, "internal", f"handler returned {type(reply).__name__}")
                return
            query.reply(
                query.key_expr,
                encode(reply),
                encoding=zenoh.Encoding(f"{ENCODING_PREFIX};{self.reply_type.schema_id()}"),
            )
            self.stats._delivered += 1
        finally:
            query.drop()

    def _wrong_key(self, key: str, request: Req) -> str | None:
        """Why a request that came on ``key`` is refused, or None when ``key`` is exactly its own."""
        expected = self.key
        if self._route is not None:
            try:
                expected = f"{self.key}/{route_value(request, self._route)}"
            except RpcError as exc:
                return str(exc)
        if key == expected:
            return None
        return (
            f"a request for {expected} came on {key}: requests are taken only on their own exact key "
            "(no wildcards), so that access control by key holds"
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._queryable.undeclare()
        self._queue.put(None)
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(timeout=2.0)


def _reply_error(query: zenoh.Query, kind: str, message: str) -> None:
    query.reply_err(json.dumps({"kind": kind, "message": message}), encoding=_ERROR_ENCODING)


class RpcClient(Generic[Req, Rep]):
    """Calls the server on ``port``; one call at a time per client is the expected use, but it is safe."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        port: str,
        request_type: type[Req],
        reply_type: type[Rep],
        timeout: float = 2.0,
    ) -> None:
        self.port = port
        self.key = key
        self.request_type = request_type
        self.reply_type = reply_type
        self.timeout = timeout
        self._session = session
        self._route = route_field(request_type)
        # A querier tells, for free, whether any queryable matches: "nobody" versus "too slow". A routed
        # type gets one per route value, made on first use: each command has a key of its own.
        self._queriers: dict[str, zenoh.Querier] = {}
        self._queriers_lock = threading.Lock()
        if self._route is None:
            self._queriers[key] = session.declare_querier(key, timeout=timeout)

    def _key_for(self, request: Req) -> str:
        if self._route is None:
            return self.key
        key = f"{self.key}/{route_value(request, self._route)}"
        with self._queriers_lock:
            if key not in self._queriers:
                self._queriers[key] = self._session.declare_querier(key, timeout=self.timeout)
        return key

    def call(self, request: Req, timeout: float | None = None) -> Rep:
        if type(request) is not self.request_type:
            raise RpcError(f"{self.port} takes {self.request_type.__name__}, not {type(request).__name__}")
        wait = self.timeout if timeout is None else timeout
        key = self._key_for(request)
        started = time.monotonic()
        replies = self._session.get(key, payload=encode(request), timeout=wait)
        for reply in replies:
            if reply.ok is not None:
                try:
                    return decode(reply.ok.payload.to_bytes(), self.reply_type)
                except DecodeError as exc:
                    raise RpcError(f"{self.port} answered with a malformed reply: {exc}") from None
            if reply.err is not None:
                raise _remote_error(self.port, reply.err.payload.to_bytes(), wait)
        elapsed = time.monotonic() - started
        if elapsed < 0.9 * wait or not matching(self._queriers[key].matching_status):
            raise RpcNoServer(
                f"nobody serves {self.port}: is the module running? `tmw list` shows what is alive"
            )
        raise RpcTimeout(f"{self.port} did not answer within {wait:g} s")

    def close(self) -> None:
        for querier in self._queriers.values():
            querier.undeclare()
        self._queriers.clear()


def _remote_error(port: str, payload: bytes, wait: float) -> RpcError:
    try:
        data: Any = json.loads(payload)
        message = f"{data['kind']}: {data['message']}"
    except (ValueError, KeyError, TypeError):
        message = payload.decode(errors="replace")
        if message == "Timeout":  # Zenoh's own error reply when a matched queryable is too slow
            return RpcTimeout(f"{port} did not answer within {wait:g} s")
    return RpcRemoteError(f"{port} answered with an error: {message}")
