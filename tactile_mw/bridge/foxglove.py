"""A live Foxglove bridge: every port of a namespace as a channel of a Foxglove WebSocket server.

Channels are those of a recording (:func:`tactile_mw.views.port_channels`): the port's JSON channel with
its Foxglove-valid schema, and its views (a tap's heat map). A port is advertised as soon as discovery
sees its publisher (its liveliness token) when its type is known here, else at its first sample; it is
withdrawn when the last of its publishers is gone. Zenoh's callbacks only queue; a worker thread converts,
and only for channels a Foxglove client subscribes to.

The server is ``foxglove-sdk``'s (protocol ``foxglove.sdk.v1``); it binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import zenoh

from tactile_mw.discovery import parse_token
from tactile_mw.errors import DecodeError, NetworkError, RegistryError
from tactile_mw.messages import Frame, decode_frame, message_type
from tactile_mw.names import ALIVE, key_port
from tactile_mw.node import Node
from tactile_mw.views import ChannelSpec, port_channels

log = logging.getLogger("tactile_mw.bridge.foxglove")

_MAX_QUEUE = 4096  # samples waiting for the worker; beyond, the oldest are dropped (a viewer, not a log)


@dataclass
class BridgeStats:
    forwarded: int = 0
    rejected: int = 0
    dropped: int = 0
    view_errors: int = 0
    per_port: Counter[str] = field(default_factory=Counter)


@dataclass
class _Port:
    channels: list[tuple[Any, ChannelSpec]]
    publishers: set[str] = field(default_factory=set)


class FoxgloveBridge:
    """Serves the ports of ``node``'s namespace (or only ``ports``) over the Foxglove WebSocket protocol."""

    def __init__(
        self, node: Node, host: str = "127.0.0.1", port: int = 8765, ports: list[str] | None = None
    ) -> None:
        import foxglove

        self.node = node
        self.namespace = node.namespace
        self.only = set(ports or [])
        self.stats = BridgeStats()
        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=f"tactile-mw {self.namespace}", host=host, port=port, context=self._context
            )
        except RuntimeError as exc:
            raise NetworkError(
                f"the Foxglove server cannot listen on {host}:{port} ({exc}): choose another --port"
            ) from None
        self._ports: dict[str, _Port] = {}
        self._queue: deque[tuple[str, str, Any]] = deque()
        self._cond = threading.Condition()
        self._stopping = False
        self._on_new_channel: list[Any] = []
        self._worker = threading.Thread(target=self._work, name="tmw-foxglove", daemon=True)
        self._worker.start()
        session = node.session
        self._subscriber = session.declare_subscriber(f"{self.namespace}/**", self._on_sample)
        self._tokens = session.liveliness().declare_subscriber(
            f"{self.namespace}/{ALIVE}/**", self._on_token, history=True
        )

    @property
    def port(self) -> int:
        return int(self.server.port)

    def topics(self) -> list[str]:
        with self._cond:
            return sorted(spec.topic for p in self._ports.values() for _, spec in p.channels)

    def on_new_channel(self, callback: Any) -> None:
        """``callback(spec)`` for every channel advertised from now on (the CLI prints them)."""
        self._on_new_channel.append(callback)

    # -- Zenoh's threads: queue only -----------------------------------------------------------------
    def _push(self, item: tuple[str, str, Any]) -> None:
        with self._cond:
            if len(self._queue) >= _MAX_QUEUE:
                self._queue.popleft()
                self.stats.dropped += 1
            self._queue.append(item)
            self._cond.notify()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._push(("sample", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_token(self, sample: zenoh.Sample) -> None:
        self._push(("token", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    # -- the worker -----------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._stopping:
                    self._cond.wait()
                if self._stopping:
                    return
                kind, key, value = self._queue.popleft()
            try:
                if kind == "sample":
                    self._forward(key, value)
                else:
                    self._token(key, bool(value))
            except Exception:
                self.stats.rejected += 1
                log.exception("foxglove bridge: %s on %s could not be handled; serving goes on", kind, key)

    def _wanted(self, port: str) -> bool:
        return not self.only or port in self.only

    def _token(self, key: str, alive: bool) -> None:
        parsed = parse_token(self.namespace, key)
        if parsed is None or parsed[1] is None or parsed[1].direction != "out":
            return
        info = parsed[1]
        if not self._wanted(info.port):
            return
        entry = self._ports.get(info.port)
        if alive:
            if entry is None:
                name, _, version = info.schema.rpartition("/")
                if not version.isdigit():
                    return
                # A type known here gives its channels before any sample: empty frame, full schema.
                probe = Frame(name, int(version), 0, 0.0, {}, {})
                entry = self._open(info.port, probe, known_only=True)
            if entry is not None:
                entry.publishers.add(key)
            return
        if entry is not None:
            entry.publishers.discard(key)
            if not entry.publishers:
                self._close_port(info.port)

    def _open(self, port: str, frame: Frame, *, known_only: bool = False) -> _Port | None:
        if known_only:
            try:
                if message_type(frame.schema).schema_version != frame.version:
                    return None
            except RegistryError:
                return None  # not known here: its first sample will describe it
        channels = []
        for spec in port_channels(port, frame, self.node.key(port)):
            schema = self._foxglove.Schema(
                name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
            )
            channel = self._foxglove.Channel(
                spec.topic,
                schema=schema,
                message_encoding=spec.message_encoding,
                context=self._context,
                metadata=spec.metadata,
            )
            channels.append((channel, spec))
            for callback in self._on_new_channel:
                callback(spec)
        entry = _Port(channels)
        with self._cond:
            self._ports[port] = entry
        return entry

    def _close_port(self, port: str) -> None:
        with self._cond:
            entry = self._ports.pop(port, None)
        for channel, _ in entry.channels if entry else []:
            channel.close()

    def _forward(self, key: str, payload: bytes) -> None:
        port = key_port(self.namespace, key)
        if not self._wanted(port):
            return
        try:
            frame = decode_frame(payload)
        except DecodeError:
            self.stats.rejected += 1
            return
        entry = self._ports.get(port)
        if entry is None or entry.channels[0][1].schema_name != f"{frame.schema}/{frame.version}":
            if entry is not None:
                self._close_port(port)
            entry = self._open(port, frame)
            if entry is None:
                return
        log_time = int(frame.stamp * 1e9) if frame.stamp > 0 else time.time_ns()
        for channel, spec in entry.channels:
            if not channel.has_sinks():
                continue  # nobody looks: no conversion
            data = spec.message(frame, "foxglove bridge")
            if data is None:
                self.stats.view_errors += 1
                continue
            channel.log(data, log_time=log_time)
        self.stats.forwarded += 1
        self.stats.per_port[port] += 1

    def close(self) -> None:
        """Stop listening to Zenoh, close every channel, then the server."""
        self._tokens.undeclare()
        self._subscriber.undeclare()
        with self._cond:
            self._stopping = True
            self._cond.notify()
        self._worker.join(timeout=10)
        for port in list(self._ports):
            self._close_port(port)
        self.server.stop()
