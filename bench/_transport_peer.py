"""One side of ``bench.transport``: a ping or a pong, over tactile-mw ports or raw zenoh-python.

Started by the benchmark as ``python -m bench._transport_peer ROLE IMPL ENDPOINT``; it is a client of the
benchmark's router. It answers one JSON line on stdout for each command line on stdin:

- ping: ``rtt N TIMEOUT_S`` (N round trips, nanoseconds each), ``stream N`` (N one-way messages, as fast as
  the publisher takes them), ``quit``;
- pong: echoes everything from the ping key to the pong key by itself; ``arm N`` resets the stream counter,
  ``collect TIMEOUT_S`` waits for the N armed messages and reports the receive window, ``quit``.

The first line, ``{"ready": true}``, comes once the ports are declared; a ping also waits for its
publishers to match and for one echo to come back (which proves the pong's way back is up), so the
benchmark never starts timing a half-connected pair.
"""

from __future__ import annotations

import json
import struct
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import zenoh

from bench.transport import (
    FLOOR_PING_KEY,
    FLOOR_PONG_KEY,
    FLOOR_STREAM_KEY,
    PING_PORT,
    PONG_PORT,
    RAW_PING_KEY,
    RAW_PONG_KEY,
    RAW_STREAM_KEY,
    RTT_QOS,
    STREAM_BUFFERING,
    STREAM_PORT,
    STREAM_QOS,
    TAP_SHAPE,
    BenchTap,
    frame_tag,
    tagged_frame,
    tagged_taxels,
    tap_taxels,
    taxels_tag,
)
from tactile_mw.errors import ReadTimeout
from tactile_mw.messages import MAGIC, encode
from tactile_mw.network import NetworkConfig, open_session
from tactile_mw.node import Node
from tactile_mw.ports import Fifo, matching

READY_TIMEOUT_S = 15.0


@dataclass(frozen=True)
class Keys:
    """The raw Zenoh keys of one raw implementation's ping, pong and stream."""

    ping: str
    pong: str
    stream: str


RAW_KEYS = Keys(RAW_PING_KEY, RAW_PONG_KEY, RAW_STREAM_KEY)
FLOOR_KEYS = Keys(FLOOR_PING_KEY, FLOOR_PONG_KEY, FLOOR_STREAM_KEY)
FLOOR_PREFIX = struct.Struct("<4sIQdQ")


def reply(data: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(data) + "\n")
    sys.stdout.flush()


def wait_for(predicate: Any, timeout: float, what: str) -> None:
    # Matching is announced asynchronously by the router; poll it, but never for ever.
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not matched within {timeout} s")
        time.sleep(0.005)


class Ping(Protocol):
    def prepare(self, tag: int) -> Any:
        """What ``round_trip`` sends for ``tag``: the user's work, done for a whole block before its
        round trips, so that it never runs in, beside or between them."""

    def round_trip(self, sent: Any, tag: int, timeout: float) -> int | None:
        """Nanoseconds for one echo of ``sent``; None if it did not come back in time."""

    def stream(self, n: int) -> None: ...

    def close(self) -> None: ...


class TmwPing:
    def __init__(self, network: NetworkConfig) -> None:
        self.node = Node("bench-ping", network)
        try:
            self.pub = self.node.publisher(PING_PORT, BenchTap, RTT_QOS)
            self.echo = self.node.subscriber(PONG_PORT, BenchTap, Fifo(depth=64))
            self.stream_pub = self.node.publisher(STREAM_PORT, BenchTap, STREAM_QOS)
            wait_for(lambda: self.pub.has_subscribers, READY_TIMEOUT_S, "tmw ping publisher")
            wait_for(lambda: self.stream_pub.has_subscribers, READY_TIMEOUT_S, "tmw stream publisher")
        except BaseException:
            self.node.close()
            raise
        self.base = tap_taxels()
        self.stream_msg = BenchTap(taxels=self.base)

    def prepare(self, tag: int) -> BenchTap:
        return BenchTap(taxels=tagged_taxels(self.base, tag))

    def round_trip(self, sent: BenchTap, tag: int, timeout: float) -> int | None:
        start = time.perf_counter_ns()
        deadline = time.monotonic() + timeout
        self.pub.publish(sent)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                echoed = self.echo.read(timeout=remaining)
            except ReadTimeout:
                return None
            # An echo of an earlier, timed-out round trip must not end this one.
            if taxels_tag(echoed.taxels) == tag:
                return time.perf_counter_ns() - start

    def stream(self, n: int) -> None:
        # Looked up once, as the raw side does with its put.
        publish = self.stream_pub.publish
        msg = self.stream_msg
        for _ in range(n):
            publish(msg)

    def close(self) -> None:
        self.node.close()


class ZenohPing:
    def __init__(self, network: NetworkConfig, keys: Keys = RAW_KEYS) -> None:
        self.session = open_session(network)
        try:
            self.pub = self.session.declare_publisher(keys.ping, **RTT_QOS.publisher_options())
            self.stream_pub = self.session.declare_publisher(keys.stream, **STREAM_QOS.publisher_options())
            self.echoes: deque[Any] = deque()
            self.arrived = threading.Event()
            self.sub = self.session.declare_subscriber(keys.pong, self._on_echo)
            wait_for(lambda: matching(self.pub.matching_status), READY_TIMEOUT_S, "zenoh ping publisher")
            wait_for(
                lambda: matching(self.stream_pub.matching_status), READY_TIMEOUT_S, "zenoh stream publisher"
            )
        except BaseException:
            self.session.close()
            raise
        # The same bytes the tmw side sends: an encoded tap, so both carry the same byte count.
        self.template = encode(BenchTap(taxels=tap_taxels()), seq=1, stamp=time.time())

    def _on_echo(self, sample: zenoh.Sample) -> None:
        self.echoes.append(sample.payload.to_bytes())
        self.arrived.set()

    def prepare(self, tag: int) -> Any:
        return tagged_frame(self.template, tag)

    def send(self, sent: Any) -> None:
        self.pub.put(sent)

    def tag_of(self, echo: Any) -> int:
        return frame_tag(echo)

    def round_trip(self, sent: Any, tag: int, timeout: float) -> int | None:
        start = time.perf_counter_ns()
        deadline = time.monotonic() + timeout
        self.send(sent)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self.arrived.wait(remaining):
                return None
            # Cleared before draining: an echo appended after the drain sets it again, none is missed.
            self.arrived.clear()
            while self.echoes:
                if self.tag_of(self.echoes.popleft()) == tag:
                    return time.perf_counter_ns() - start

    def stream(self, n: int) -> None:
        put = self.stream_pub.put
        payload = self.template
        for _ in range(n):
            put(payload)

    def close(self) -> None:
        self.session.close()


class FloorCodec:
    """The least any typed Python port does per message, as a yardstick: no checks, no statistics.

    Sending packs seq and stamp and joins a ready header with the array bytes; receiving makes one numpy
    view and one bare message object. What tmw costs beyond raw zenoh-python can shrink towards this,
    not below it, without leaving Python.
    """

    def __init__(self) -> None:
        frame = encode(BenchTap(taxels=tap_taxels()), seq=1, stamp=1.0)
        (head_len,) = struct.unpack_from("<I", frame, 4)
        self.head = frame[FLOOR_PREFIX.size : FLOOR_PREFIX.size + head_len]
        self.body = FLOOR_PREFIX.size + head_len
        self.seq = 0

    def encode(self, msg: BenchTap) -> bytes:
        self.seq += 1
        prefix = FLOOR_PREFIX.pack(MAGIC, len(self.head), self.seq, 1.0, 1)
        return b"".join([prefix, self.head, msg.taxels.tobytes()])

    def decode(self, payload: bytes) -> BenchTap:
        msg = BenchTap.__new__(BenchTap)
        object.__setattr__(msg, "__dict__", {"taxels": np.ndarray(TAP_SHAPE, np.uint8, payload, self.body)})
        return msg


class FloorPing(ZenohPing):
    def __init__(self, network: NetworkConfig) -> None:
        super().__init__(network, FLOOR_KEYS)
        self.codec = FloorCodec()
        self.base = tap_taxels()

    def _on_echo(self, sample: zenoh.Sample) -> None:
        self.echoes.append(self.codec.decode(sample.payload.to_bytes()).taxels)
        self.arrived.set()

    def prepare(self, tag: int) -> BenchTap:
        return BenchTap(taxels=tagged_taxels(self.base, tag))

    def send(self, sent: Any) -> None:
        self.pub.put(self.codec.encode(sent))

    def tag_of(self, echo: Any) -> int:
        return taxels_tag(echo)

    def stream(self, n: int) -> None:
        put = self.stream_pub.put
        encode_msg = self.codec.encode
        msg = self.prepare(0)
        for _ in range(n):
            put(encode_msg(msg))


class Counter:
    """Counts stream samples and the window they arrived in; fed by one receiving thread."""

    def __init__(self) -> None:
        self.target = 0
        self.count = 0
        self.first_ns = 0
        self.last_ns = 0
        self.done = threading.Event()

    def arm(self, n: int) -> None:
        self.target = n
        self.count = 0
        self.first_ns = self.last_ns = 0
        self.done.clear()

    def hit(self) -> None:
        now = time.perf_counter_ns()
        if self.count == 0:
            self.first_ns = now
        self.last_ns = now
        self.count += 1
        if self.count == self.target:
            self.done.set()

    def collect(self, timeout: float) -> dict[str, Any]:
        # Stop early if the stream stalls (samples dropped somewhere): report what came, do not hang.
        deadline = time.monotonic() + timeout
        seen = -1
        while not self.done.is_set() and time.monotonic() < deadline:
            if self.done.wait(1.0):
                break
            if self.count == seen:
                break
            seen = self.count
        return {"count": self.count, "first_ns": self.first_ns, "last_ns": self.last_ns}


class Pong(Protocol):
    counter: Counter

    def stats(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


class TmwPong:
    """Echoes and counts in callbacks: on Zenoh's thread (``inline``, as the raw pong does) or, buffered,
    on the port's own thread (what a module's handlers get by default)."""

    def __init__(self, network: NetworkConfig, inline: bool) -> None:
        self.counter = Counter()
        self.node = Node("bench-pong", network)
        try:
            self.pub = self.node.publisher(PONG_PORT, BenchTap, RTT_QOS)
            self.sub = self.node.subscriber(
                PING_PORT, BenchTap, Fifo(depth=64), callback=self._echo, inline=inline
            )
            self.stream_sub = self.node.subscriber(
                STREAM_PORT, BenchTap, STREAM_BUFFERING, callback=self._count, inline=inline
            )
        except BaseException:
            self.node.close()
            raise

    def _echo(self, msg: BenchTap) -> None:
        self.pub.publish(msg)

    def _count(self, msg: BenchTap) -> None:
        self.counter.hit()

    def stats(self) -> dict[str, Any]:
        return {"echo": self.sub.stats.as_dict(), "stream": self.stream_sub.stats.as_dict()}

    def close(self) -> None:
        self.node.close()


class ZenohPong:
    def __init__(self, network: NetworkConfig, keys: Keys = RAW_KEYS) -> None:
        self.counter = Counter()
        self.session = open_session(network)
        try:
            self.pub = self.session.declare_publisher(keys.pong, **RTT_QOS.publisher_options())
            self.sub = self.session.declare_subscriber(keys.ping, self._echo)
            self.stream_sub = self.session.declare_subscriber(keys.stream, self._count)
        except BaseException:
            self.session.close()
            raise

    def _echo(self, sample: zenoh.Sample) -> None:
        self.pub.put(sample.payload)

    def _count(self, sample: zenoh.Sample) -> None:
        # A raw user needs the bytes to do anything with a sample: take them, as tmw does.
        sample.payload.to_bytes()
        self.counter.hit()

    def stats(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self.session.close()


class FloorPong(ZenohPong):
    def __init__(self, network: NetworkConfig) -> None:
        self.codec = FloorCodec()
        super().__init__(network, FLOOR_KEYS)

    def _echo(self, sample: zenoh.Sample) -> None:
        self.pub.put(self.codec.encode(self.codec.decode(sample.payload.to_bytes())))

    def _count(self, sample: zenoh.Sample) -> None:
        self.codec.decode(sample.payload.to_bytes())
        self.counter.hit()


def handshake(ping: Ping) -> None:
    # Matching says the ping's publisher has a subscriber; one echo proves the way back is up too.
    deadline = time.monotonic() + READY_TIMEOUT_S
    tag = 1
    while True:
        rtt = ping.round_trip(ping.prepare(tag), tag, 0.2)
        if rtt is not None:
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"no echo within {READY_TIMEOUT_S} s")
        tag += 1


def serve_ping(ping: Ping) -> None:
    handshake(ping)
    reply({"ready": True})
    # Tags only grow, so an echo left over from any earlier command can never match.
    tag = 1 << 32
    for line in sys.stdin:
        cmd, *args = line.split()
        if cmd == "rtt":
            n, timeout = int(args[0]), float(args[1])
            samples: list[int] = []
            lost = 0
            tags = range(tag + 1, tag + 1 + n)
            tag += n
            block = [(t, ping.prepare(t)) for t in tags]
            for t, sent in block:
                rtt = ping.round_trip(sent, t, timeout)
                if rtt is None:
                    lost += 1
                else:
                    samples.append(rtt)
            reply({"samples_ns": samples, "lost": lost})
        elif cmd == "stream":
            n = int(args[0])
            start = time.perf_counter_ns()
            ping.stream(n)
            reply({"sent": n, "send_ns": time.perf_counter_ns() - start})
        elif cmd == "quit":
            reply({"bye": True})
            return
        else:
            reply({"error": f"unknown command {cmd!r}"})


def serve_pong(pong: Pong) -> None:
    reply({"ready": True})
    for line in sys.stdin:
        cmd, *args = line.split()
        if cmd == "arm":
            pong.counter.arm(int(args[0]))
            reply({"armed": True})
        elif cmd == "collect":
            result = pong.counter.collect(float(args[0]))
            result["stats"] = pong.stats()
            reply(result)
        elif cmd == "quit":
            reply({"bye": True})
            return
        else:
            reply({"error": f"unknown command {cmd!r}"})


def main(argv: list[str]) -> int:
    role, impl, endpoint = argv
    # Each implementation in its own namespace: the two tmw pairs use the same node and port names.
    network = NetworkConfig(connect=[endpoint], namespace=impl.replace("-", ""))
    if role == "ping":
        pings: dict[str, Callable[[NetworkConfig], Ping]] = {
            "tmw": TmwPing,
            "tmw-buffered": TmwPing,
            "tmw-python": TmwPing,
            "floor": FloorPing,
            "zenoh": ZenohPing,
        }
        ping = pings[impl](network)
        try:
            serve_ping(ping)
        finally:
            ping.close()
    elif role == "pong":
        pongs: dict[str, Callable[[NetworkConfig], Pong]] = {
            "tmw": lambda net: TmwPong(net, inline=True),
            "tmw-buffered": lambda net: TmwPong(net, inline=False),
            "tmw-python": lambda net: TmwPong(net, inline=True),
            "floor": FloorPong,
            "zenoh": ZenohPong,
        }
        pong = pongs[impl](network)
        try:
            serve_pong(pong)
        finally:
            pong.close()
    else:
        raise SystemExit(f"unknown role {role!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
