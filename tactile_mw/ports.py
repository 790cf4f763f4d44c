"""Typed ports over Zenoh: publishers, buffered subscribers, and their quality of service.

Like YARP's BufferedPort, a subscriber keeps what arrives in a bounded buffer filled by Zenoh's thread,
and the reader (a blocking ``read``, a callback thread, or the module runtime) decodes it on its own
thread. Zenoh's callback only copies bytes and appends them, so a slow reader never stalls the session.

A callback given to a subscriber runs on the port's own thread, fed from the buffer. With ``inline=True``
it runs on Zenoh's thread instead, decoded as the sample arrives: one thread handoff less per sample, for
handlers that only forward or count. An inline handler that blocks stalls the whole session.

Where the compiled hot path (``tactile_mw/_fast.c``) is built, a publisher's ``publish`` and the callback
Zenoh calls for each sample are C objects: no Python frame of this module runs per sample. They count,
check and refuse exactly as the Python code below, to which they hand every case but the common one.

A subscriber takes a sample only when it was put on exactly the port's key (Zenoh also delivers puts on
key expressions that merely intersect it, such as ``ns/**``), and only once: each publisher writes its
id (``source``) into every frame, and the port refuses a (source, seq) it delivered before.

Two buffer policies:

- :class:`Latest` (default, for sensor streams): keep the newest ``depth`` samples, drop the oldest;
- :class:`Fifo` (for commands): keep every sample in order up to ``depth``; when full, a sample waits up to
  ``block_s`` for room (beside the buffer, at most ``depth`` of them) before it is dropped and counted.
  Nothing waits on Zenoh's thread: a full Fifo holds up no other port of the session. (Without the
  compiled hot path the wait happens on the thread zenoh-python runs for the subscriber.)
"""

from __future__ import annotations

import itertools
import logging
import struct
import threading
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, Literal, overload

import zenoh

from tactile_mw import messages
from tactile_mw.errors import DecodeError, PortError, ReadTimeout
from tactile_mw.messages import M, decoder, encoder, new_source, now, screen

log = logging.getLogger("tactile_mw.ports")

ENCODING_PREFIX = "application/x-tmw"

_PRIORITIES = {
    "realtime": zenoh.Priority.REAL_TIME,
    "interactive_high": zenoh.Priority.INTERACTIVE_HIGH,
    "interactive_low": zenoh.Priority.INTERACTIVE_LOW,
    "data_high": zenoh.Priority.DATA_HIGH,
    "data": zenoh.Priority.DATA,
    "data_low": zenoh.Priority.DATA_LOW,
    "background": zenoh.Priority.BACKGROUND,
}
Priority = Literal[
    "realtime", "interactive_high", "interactive_low", "data_high", "data", "data_low", "background"
]


@dataclass(frozen=True)
class QoS:
    """Per-port delivery: priority, what to do under congestion, reliability, batching."""

    priority: Priority = "data"
    congestion: Literal["drop", "block"] = "drop"
    reliable: bool = True
    express: bool = False

    def publisher_options(self) -> dict[str, Any]:
        return {
            "priority": _PRIORITIES[self.priority],
            "congestion_control": zenoh.CongestionControl.BLOCK
            if self.congestion == "block"
            else zenoh.CongestionControl.DROP,
            "reliability": zenoh.Reliability.RELIABLE if self.reliable else zenoh.Reliability.BEST_EFFORT,
            "express": self.express,
        }


#: Sensor streams: newest wins, never block the producer, skip batching for latency.
SENSOR = QoS(priority="data_high", congestion="drop", express=True)
#: Commands: never lost, ahead of data.
COMMAND = QoS(priority="interactive_high", congestion="block", express=True)
#: Reflexes and safety stops: ahead of everything.
SAFETY = QoS(priority="realtime", congestion="block", express=True)
DEFAULT = QoS()


@dataclass(frozen=True)
class Latest:
    """Keep the newest ``depth`` samples; older ones are dropped and counted."""

    depth: int = 1

    def __post_init__(self) -> None:
        if self.depth < 1:
            raise PortError("Latest(depth) needs depth >= 1")


@dataclass(frozen=True)
class Fifo:
    """Keep every sample in order, up to ``depth``. A sample that finds it full waits up to ``block_s`` for
    room, in order behind the others waiting (at most ``depth`` of them), then is dropped and counted;
    with ``block_s=0`` it is dropped at once. The wait never holds up Zenoh's thread or another port."""

    depth: int = 256
    block_s: float = 1.0

    def __post_init__(self) -> None:
        if self.depth < 1:
            raise PortError("Fifo(depth) needs depth >= 1")


Buffering = Latest | Fifo


class _CountedIn:
    """A figure of PortStats: the count kept in Python, in slot ``own``, plus the compiled port's."""

    def __init__(self, own: str) -> None:
        self.own = own
        self.name = own.lstrip("_")

    def _compiled(self, stats: PortStats) -> int:
        compiled = stats._compiled
        return int(getattr(compiled, self.name, 0)) if compiled is not None else 0

    @overload
    def __get__(self, stats: None, owner: type) -> _CountedIn: ...

    @overload
    def __get__(self, stats: PortStats, owner: type | None = None) -> int: ...

    def __get__(self, stats: PortStats | None, owner: type | None = None) -> int | _CountedIn:
        if stats is None:
            return self
        return int(getattr(stats, self.own)) + self._compiled(stats)

    def __set__(self, stats: PortStats, value: int) -> None:
        setattr(stats, self.own, value - self._compiled(stats))


class PortStats:
    """What a port has seen; ``rejected`` counts undecodable samples by reason.

    A port on the compiled hot path counts its samples in C (``count_with``: its sender, its inline
    receiver or its buffer): the figures read here add those counts to the ones kept in Python, and
    writing a figure keeps the sum right. The ports' own Python code counts in the underscored slots
    directly: it does so for every sample.
    """

    __slots__ = ("_compiled", "_delivered", "_dropped", "_published", "_received", "rejected")

    def __init__(self) -> None:
        self._received = 0
        self._delivered = 0
        self._dropped = 0
        self._published = 0
        self.rejected: Counter[str] = Counter()
        self._compiled: Any = None

    def count_with(self, compiled: Any) -> None:
        """Add the counts (``received``, ``delivered``, ``published``, ``dropped``: those it has) of a
        compiled sender, receiver or buffer."""
        self._compiled = compiled

    received = _CountedIn("_received")
    delivered = _CountedIn("_delivered")
    published = _CountedIn("_published")
    dropped = _CountedIn("_dropped")

    def as_dict(self) -> dict[str, Any]:
        return {
            "received": self.received,
            "delivered": self.delivered,
            "dropped": self.dropped,
            "published": self.published,
            "rejected": dict(self.rejected),
        }

    def __repr__(self) -> str:
        return f"PortStats({self.as_dict()})"


class Publisher(Generic[M]):
    """Publishes messages of exactly one type on one port."""

    def __init__(
        self,
        session: zenoh.Session | None,
        key: str,
        port: str,
        msg_type: type[M],
        qos: QoS = DEFAULT,
        sink: Callable[[bytes], None] | None = None,
    ) -> None:
        self.port = port
        self.key = key
        self.msg_type = msg_type
        self.qos = qos
        self.stats = PortStats()
        #: This publisher's id in every frame it sends: subscribers tell its frames from a restarted one's.
        self.source = new_source()
        # next() on a count is atomic in CPython: publishers on several threads never share a number.
        self._seq = itertools.count(1)
        self._closed = False
        self._encode = encoder(msg_type)
        # Without a session, frames go to ``sink`` instead of the network (tests, tactile_mw.testing).
        self._sink = sink
        self._publisher = (
            session.declare_publisher(
                key,
                encoding=zenoh.Encoding(f"{ENCODING_PREFIX};{msg_type.schema_id()}"),
                **qos.publisher_options(),
            )
            if session is not None
            else None
        )
        self._sender: Any = None
        if messages.COMPILED is not None:
            put = self._publisher.put if self._publisher is not None else sink or _discard
            # Zenoh copies a payload before put returns, so one buffer can serve every frame; a sink may keep
            # what it is given, so it gets bytes of its own each time.
            self._sender = messages.COMPILED.Sender(
                msg_type._codec.compiled(),
                put,
                self._refuse,
                put_copies=self._publisher is not None,
                source=self.source,
            )
            self.stats.count_with(self._sender)
            # The compiled publish, called directly: no Python frame runs per sample. Same checks, same
            # errors (it calls _refuse), same counting as the method it stands in for.
            self.publish = self._sender  # type: ignore[method-assign]

    def publish(self, msg: M) -> int:
        """Send ``msg``; returns its sequence number. ``stamp`` is now unless the message sets one."""
        if type(msg) is not self.msg_type or self._closed:
            self._refuse(msg)
        seq = next(self._seq)
        self.publish_bytes(self._encode(msg, seq, msg.stamp or now(), self.source))
        return seq

    def _refuse(self, msg: object) -> None:
        if type(msg) is not self.msg_type:
            raise PortError(
                f"port {self.port} carries {self.msg_type.schema_name}, not {type(msg).__name__}; "
                f"build a {self.msg_type.__name__}"
            )
        raise PortError(f"port {self.port} is closed")

    def publish_bytes(self, payload: bytes) -> None:
        """Send an already encoded frame as it is (its seq and source included); no type check."""
        if self._publisher is not None:
            self._publisher.put(payload)
        elif self._sink is not None:
            self._sink(payload)
        self.stats._published += 1

    @property
    def has_subscribers(self) -> bool:
        if self._publisher is None:
            return self._sink is not None
        return matching(self._publisher.matching_status)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._sender is not None:
                self._sender.closed = True
            if self._publisher is not None:
                self._publisher.undeclare()


def _discard(payload: bytes) -> None:
    """Where a publisher with neither session nor sink sends its frames."""


def matching(status: Any) -> bool:
    # The type stubs say bool; at run time it is a MatchingStatus with a ``matching`` field.
    return bool(getattr(status, "matching", status))


# A frame's seq (bytes 8-15) and source (bytes 24-31).
_SEQ_SOURCE = struct.Struct("<Q8xQ")
SEEN_DEPTH = 64
SEEN_SOURCES = 64
_ALL_BITS = (1 << SEEN_DEPTH) - 1


class SeenWindow:
    """What a port has delivered, per publisher: the newest seq and which of the ``SEEN_DEPTH`` seqs at
    and below it came (IPsec's anti-replay window). A seq seen before, or too far behind the newest to
    tell, is a duplicate. At most ``SEEN_SOURCES`` publishers are kept; a new one takes the place of the
    one that delivered least recently. Source 0 (a frame encoded outside a port) is never checked.

    The compiled ``tactile_mw._fast.SeenWindow`` is the same, and decides alike.
    """

    def __init__(self) -> None:
        # source -> [newest seq, bitmap: bit i set when newest - i was delivered]; least recent first.
        self._entries: OrderedDict[int, list[int]] = OrderedDict()
        self._lock = threading.Lock()

    def peek(self, frame: bytes) -> str | None:
        """None, or why ``frame`` is a duplicate; remembers nothing (a screen before buffering)."""
        with self._lock:
            return self._verdict(frame, record=False)

    def admit(self, frame: bytes) -> str | None:
        """None, remembering ``frame`` as delivered, or why it is a duplicate."""
        with self._lock:
            return self._verdict(frame, record=True)

    def _verdict(self, frame: bytes, record: bool) -> str | None:
        if len(frame) < messages._PREFIX:
            return None  # not a frame: the decoder says why
        seq, source = _SEQ_SOURCE.unpack_from(frame, 8)
        if source == 0:
            return None
        entry = self._entries.get(source)
        if entry is None:
            if record:
                if len(self._entries) >= SEEN_SOURCES:
                    self._entries.popitem(last=False)
                self._entries[source] = [seq, 1]
            return None
        top, bits = entry
        if seq > top:
            if record:
                ahead = seq - top
                entry[0] = seq
                entry[1] = 1 if ahead >= SEEN_DEPTH else ((bits << ahead) | 1) & _ALL_BITS
                self._entries.move_to_end(source)
            return None
        behind = top - seq
        if behind >= SEEN_DEPTH:
            return f"seq {seq} of publisher {source:016x} is {SEEN_DEPTH} or more behind its newest, {top}"
        if bits >> behind & 1:
            return f"seq {seq} of publisher {source:016x} was delivered before"
        if record:
            entry[1] = bits | 1 << behind
            self._entries.move_to_end(source)
        return None


def key_error(key: str, port_key: str) -> DecodeError:
    """Why a sample put on ``key`` is refused by the port of ``port_key``."""
    if "*" in key:
        return DecodeError(
            "wildcard-key", f"put on key expression {key!r}, not on this port's key {port_key!r}"
        )
    return DecodeError("foreign-key", f"put on key {key!r}, not on this port's key {port_key!r}")


class _SampleBuffer:
    """Bounded buffer of raw payloads, filled on Zenoh's thread, drained by readers."""

    def __init__(self, buffering: Buffering, stats: PortStats, port: str) -> None:
        self._buffering = buffering
        self._depth = buffering.depth
        self._items: deque[bytes] = deque()
        # A plain lock: nothing here re-enters it, and it is taken twice per sample.
        self._cond = threading.Condition(threading.Lock())
        # Threads blocked in wait(), readers or a pusher waiting for room: nobody to notify when zero.
        self._waiting = 0
        self._stats = stats
        self._port = port
        self._closed = False
        self.on_ready: Callable[[], None] | None = None

    def push(self, payload: bytes) -> None:
        with self._cond:
            self._stats._received += 1
            if len(self._items) >= self._depth and not self._make_room():
                return
            self._items.append(payload)
            if self._waiting:
                self._cond.notify_all()
        callback = self.on_ready
        if callback is not None:
            callback()

    def _make_room(self) -> bool:
        """With the lock held and the buffer full: drop the oldest (Latest) or wait for a reader (Fifo);
        False when the new sample is dropped instead."""
        buffering = self._buffering
        if isinstance(buffering, Latest):
            self._items.popleft()
            self._stats.dropped += 1
            return True
        deadline = time.monotonic() + buffering.block_s
        while len(self._items) >= self._depth and not self._closed:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._stats.dropped += 1
                if self._stats.dropped == 1:
                    log.warning(
                        "port %s: FIFO full for %.1f s, dropping (read faster or raise the depth)",
                        self._port,
                        buffering.block_s,
                    )
                return False
            self._wait(remaining)
        return True

    def _wait(self, timeout: float | None) -> None:
        self._waiting += 1
        try:
            self._cond.wait(timeout)
        finally:
            self._waiting -= 1

    def pop(self, timeout: float | None) -> bytes | None:
        """The oldest payload; waits up to ``timeout`` (None: forever, 0: not at all)."""
        with self._cond:
            items = self._items
            if not items and timeout != 0:
                deadline = None if timeout is None else time.monotonic() + timeout
                while not items and not self._closed:
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        break
                    self._wait(remaining)
            if not items:
                return None
            item = items.popleft()
            if self._waiting:
                self._cond.notify_all()
            return item

    def pop_all(self) -> list[bytes]:
        """Every buffered payload, oldest first, waiting for at least one (or the buffer's closing)."""
        with self._cond:
            while not self._items and not self._closed:
                self._wait(None)
            items = list(self._items)
            self._items.clear()
            if self._waiting:
                self._cond.notify_all()
            return items

    def __len__(self) -> int:
        return len(self._items)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class Subscriber(Generic[M]):
    """Receives messages of one type on one port, decoding and validating each sample.

    A sample that fails to decode is never passed on: it is counted in ``stats.rejected`` by reason and
    logged once per reason, and the subscriber keeps running.
    """

    def __init__(
        self,
        session: zenoh.Session | None,
        key: str,
        port: str,
        msg_type: type[M],
        buffering: Buffering | None = None,
        callback: Callable[[M], None] | None = None,
        inline: bool = False,
    ) -> None:
        if inline and callback is None:
            raise PortError(f"port {port}: inline=True runs a callback on Zenoh's thread; pass callback=")
        self.port = port
        self.key = key
        self.msg_type = msg_type
        self.buffering = buffering or Latest()
        self.stats = PortStats()
        self._buffer: Any = self._new_buffer()
        self._logged_reasons: set[str] = set()
        self._closed = False
        self._dispatcher: threading.Thread | None = None
        self._inline = callback if inline else None
        self._decode_frame = decoder(msg_type)
        self._receiver: Any = None
        self._window: Any = messages.COMPILED.SeenWindow() if messages.COMPILED is not None else SeenWindow()
        on_sample: Any = self._on_sample
        handler: Any = on_sample
        if messages.COMPILED is not None and msg_type._codec.direct:
            # Zenoh calls the compiled receiver itself, with no Python frame of ours per sample. Inline, it
            # counts, decodes and delivers; buffered, it passes our own frames of this type to the buffer
            # and every other sample to inject(). Rejects and failing handlers go to the same methods.
            buffered = (
                {}
                if inline
                else {
                    "push": self._buffer.push,
                    "screen_start": msg_type._header_start,
                    "inject": self.inject,
                }
            )
            receiver = messages.COMPILED.Receiver(
                msg_type._codec.compiled(),
                self._inline,
                self._reject,
                self._failed,
                DecodeError,
                key,
                self._foreign,
                self._window,
                # Compared with each sample's own: cheaper than its str. In memory there are no samples.
                zenoh.KeyExpr(key) if session is not None else None,
                **buffered,
            )
            # On Zenoh's own receiving thread (indirect=False), not on a thread zenoh-python would start
            # for this subscriber (its default): one thread hand-off and wake-up less per sample. The
            # receiver keeps that thread's Python state between samples, which makes it as cheap per
            # sample as the hand-off thread, and the compiled buffer never waits there (a full Fifo's
            # frames wait beside it), so no port holds up the others (docs/performance.md).
            on_sample = receiver
            handler = zenoh.handlers.Callback(receiver, indirect=False)
            if inline:
                self._receiver = receiver
                self.stats.count_with(receiver)
        # Without a session the subscriber is in-memory: ``inject`` feeds it (tests, tactile_mw.testing).
        self._sample_handler = on_sample
        self._subscriber = session.declare_subscriber(key, handler) if session is not None else None
        if callback is not None and not inline:
            self._dispatcher = threading.Thread(
                target=self._dispatch, args=(callback,), name=f"tmw-sub{port}", daemon=True
            )
            self._dispatcher.start()

    def _new_buffer(self) -> Any:
        """The compiled buffer (its readers wait without the GIL and are handed the GIL with the frame:
        see ``Buffer`` in _fast.c) or, without the hot path, its Python twin."""
        if messages.COMPILED is None:
            return _SampleBuffer(self.buffering, self.stats, self.port)
        latest = isinstance(self.buffering, Latest)
        block_s = 0.0 if latest else self.buffering.block_s  # type: ignore[union-attr]
        buffer = messages.COMPILED.Buffer(self.buffering.depth, latest, block_s, self._fifo_full)
        self.stats.count_with(buffer)
        return buffer

    def _fifo_full(self) -> None:
        """A full Fifo dropped a sample after waiting ``block_s``: said once, counted always."""
        if "fifo-full" not in self._logged_reasons:
            self._logged_reasons.add("fifo-full")
            log.warning(
                "port %s: FIFO full for %.1f s, dropping (read faster or raise the depth)",
                self.port,
                self.buffering.block_s,  # type: ignore[union-attr]
            )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on Zenoh's thread: a quick screen, copy the bytes and leave (or, inline, deliver).
        key = str(sample.key_expr)
        if key != self.key:
            self._foreign(key)
            return
        self.inject(sample.payload.to_bytes())

    def _foreign(self, key: str) -> None:
        """Count and log a sample put on another key expression than the port's own (``ns/**``, say)."""
        self.stats._received += 1
        self._reject(key_error(key, self.key))

    def inject(self, payload: bytes) -> None:
        """Buffer a raw sample as if it had arrived from the network on the port's own key.

        A sample that is not a frame of this port's type, or that was delivered before, is rejected here,
        before it takes a place in the buffer: garbage never pushes a real command out of a FIFO. Full
        validation happens on the reader.
        """
        if not isinstance(payload, bytes):
            payload = bytes(payload)
        if self._receiver is not None:
            self._receiver.inject(payload)
            return
        if self._inline is not None:
            self.stats._received += 1
            self._deliver(self._inline, payload)
            return
        try:
            screen(payload, self.msg_type)
            duplicate = self._window.peek(payload)
            if duplicate is not None:
                raise DecodeError("duplicate", duplicate)
        except DecodeError as exc:
            self.stats._received += 1
            self._reject(exc)
            return
        self._buffer.push(payload)

    def set_ready_callback(self, callback: Callable[[], None] | None) -> None:
        """Called (on Zenoh's thread, so it must be quick) each time a sample is buffered."""
        self._buffer.on_ready = callback

    def read(self, timeout: float | None = None) -> M:
        """The next valid message, waiting up to ``timeout`` seconds; raises :class:`ReadTimeout`."""
        started = time.monotonic() if timeout else 0.0
        payload = self._buffer.pop(timeout)
        while True:
            if payload is None:
                if self._closed:
                    raise PortError(f"port {self.port} is closed")
                raise ReadTimeout(f"no message on {self.port} within {timeout} s")
            msg = self._decode(payload)
            if msg is not None:
                return msg
            # A rejected sample: wait on for a valid one, within what is left of the timeout.
            payload = self._buffer.pop(
                None if timeout is None else max(0.0, started + timeout - time.monotonic())
            )

    def try_read(self) -> M | None:
        """The next valid message if one is buffered, else None; never waits."""
        while True:
            payload = self._buffer.pop(0)
            if payload is None:
                return None
            msg = self._decode(payload)
            if msg is not None:
                return msg

    def pending(self) -> int:
        return len(self._buffer)

    def _decode(self, payload: bytes) -> M | None:
        try:
            msg: M = self._decode_frame(payload)
            # Only a whole, valid frame moves the window: no broken frame can shut real ones out.
            duplicate = self._window.admit(payload)
            if duplicate is not None:
                raise DecodeError("duplicate", duplicate)
        except DecodeError as exc:
            self._reject(exc)
            return None
        self.stats._delivered += 1
        return msg

    def _reject(self, exc: DecodeError) -> None:
        self.stats.rejected[exc.reason] += 1
        if exc.reason not in self._logged_reasons:
            self._logged_reasons.add(exc.reason)
            log.warning(
                "port %s rejected a sample (%s); further rejects of this kind are counted, not logged",
                self.port,
                exc,
            )

    def _dispatch(self, callback: Callable[[M], None]) -> None:
        # Everything buffered at once: under a stream, one lock round per batch instead of per sample.
        while not self._closed:
            for payload in self._buffer.pop_all():
                self._deliver(callback, payload)

    def _deliver(self, callback: Callable[[M], None], payload: bytes) -> None:
        msg = self._decode(payload)
        if msg is None or self._closed:
            return
        try:
            callback(msg)
        except Exception as exc:  # noqa: BLE001 - logged with its traceback by _failed
            self._failed(exc)

    def _failed(self, exc: Exception) -> None:
        log.error("port %s: callback failed; the subscriber keeps running", self.port, exc_info=exc)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._receiver is not None:
            self._receiver.closed = True
        if self._subscriber is not None:
            self._subscriber.undeclare()
        self._buffer.close()
        if self._dispatcher is not None and self._dispatcher is not threading.current_thread():
            self._dispatcher.join(timeout=2.0)
