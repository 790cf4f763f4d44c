"""One side of ``bench.transport``: a ping or a pong, over tactile-mw ports, raw zenoh-python or YARP.

Started by the benchmark as ``python -m bench._transport_peer ROLE IMPL TOPOLOGY LISTEN CONNECT``
(``-`` for no endpoint). TOPOLOGY ``client``: CONNECT is the benchmark's router; ``peer``: the pong listens
on LISTEN and the ping, listening on its own, connects to it directly (no router in between). YARP pairs
ignore both: they find each other through the ``yarpserver`` of their network namespace. One JSON line
on stdout answers each command line on stdin:

- ping: ``rtt N TIMEOUT_S`` (N round trips, nanoseconds each), ``stream N`` (N one-way messages, as fast as
  the publisher takes them), ``quit``;
- pong: echoes everything from the ping to the pong port by itself; ``arm N`` resets the stream counter,
  ``collect TIMEOUT_S`` waits for the N armed messages and reports the receive window, ``usage`` (CPU
  time and voluntary context switches so far), ``quit``.

Pings run on the first core, pongs on the second (``pin``).

Every ping builds each message inside the timed round trip, as a user's loop does (a typed message for
tactile-mw, bytes for zenoh, a Bottle for YARP), and waits for its echo with a blocking read: ``read()`` on
a Fifo port, ``recv()`` on zenoh's default channel, ``read()`` on a YARP ``BufferedPort<Bottle>``.

The first line, ``{"ready": true}``, comes once the ports are declared; a ping also waits for one echo
to come back (which proves the pong's way back is up), so the benchmark never times a half-connected pair.
"""

from __future__ import annotations

import json
import os
import queue
import resource
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol, cast

import numpy as np
import zenoh

from bench.transport import (
    IMAGE_SHAPE,
    RTT_QOS,
    STREAM_BUFFERING,
    STREAM_QOS,
    BenchImage,
    BenchTap,
    frame_tag,
    tagged_frame,
    tap_taxels,
)
from tactile_mw.errors import ReadTimeout
from tactile_mw.large_messages import keep_large_buffers
from tactile_mw.messages import Message, encode
from tactile_mw.network import NetworkConfig, open_session
from tactile_mw.node import Node
from tactile_mw.ports import Fifo, matching

READY_TIMEOUT_S = 15.0
PING_PORT = "/bench/ping"
PONG_PORT = "/bench/pong"
STREAM_PORT = "/bench/stream"
YARP_TEXT_BYTES = 1_200


def reply(data: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(data) + "\n")
    sys.stdout.flush()


def wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    # Matching is announced asynchronously; poll it, but never for ever.
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not matched within {timeout} s")
        time.sleep(0.005)


def pin(role: str) -> None:
    """Pings on the first core, pongs on the second, before any thread starts (threads inherit it).

    On a two-core machine the scheduler otherwise places each pair's processes its own way for their
    whole life: a pair that shares a core waits for it on every hop, and one run measured raw zenoh at
    60 us, the next at 140 us, each with tight rounds, whatever the interleaving.
    """
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(cpus) >= 2:
        os.sched_setaffinity(0, {cpus[0] if role == "ping" else cpus[1]})


def network_for(impl: str, topology: str, listen: str, connect: str) -> NetworkConfig:
    """Each implementation in its own namespace: pairs of the same library use the same port names."""
    namespace = impl.replace("-", "")
    shm = impl.endswith("-shm")
    # "-returned": freed large buffers go back to the kernel at once, as glibc does by default.
    keep = not impl.endswith("-returned")
    if topology == "client":
        return NetworkConfig(
            connect=[connect], namespace=namespace, shared_memory=shm, keep_large_buffers=keep
        )
    return NetworkConfig(
        mode="peer",
        listen=[] if listen == "-" else [listen],
        connect=[] if connect == "-" else [connect],
        namespace=namespace,
        shared_memory=shm,
        keep_large_buffers=keep,
    )


class Ping(Protocol):
    def round_trip(self, tag: int, timeout: float) -> int | None:
        """Nanoseconds to build a message carrying ``tag``, send it and read its echo; None if lost."""

    def stream(self, n: int) -> None: ...

    def close(self) -> None: ...


# ------------------------------------------------------------------------------------------ tactile-mw


class TmwPing:
    """Publishes a typed message built in the loop and reads its echo with a blocking ``read()``.

    The round trip's tag is the message's ``stamp`` (kept by the echo, as a ping tool's originate time
    is), or with ``tag_field`` its ``tag`` field: a plain field that changes with every message, as a
    command id or a reading does."""

    def __init__(self, network: NetworkConfig, large: bool = False, tag_field: bool = False) -> None:
        self.tag_field = tag_field
        self.msg_type: type[BenchTap] | type[BenchImage] = BenchImage if large else BenchTap
        self.node = Node("bench-ping", network)
        try:
            self.pub = self.node.publisher(PING_PORT, self.msg_type, RTT_QOS)
            self.echo = self.node.subscriber(PONG_PORT, self.msg_type, Fifo(depth=64))
            self.stream_pub = self.node.publisher(STREAM_PORT, BenchTap, STREAM_QOS)
            wait_for(lambda: self.pub.has_subscribers, READY_TIMEOUT_S, "tmw ping publisher")
        except BaseException:
            self.node.close()
            raise
        self.base = np.zeros(IMAGE_SHAPE, np.uint8) if large else tap_taxels()
        self.stream_msg = BenchTap(taxels=tap_taxels())

    def round_trip(self, tag: int, timeout: float) -> int | None:
        start = time.perf_counter_ns()
        deadline = time.monotonic() + timeout
        # The user's work: fill an array, build the message around it.
        if self.tag_field:
            self.pub.publish(self.msg_type(taxels=self.base.copy(), tag=tag))
        else:
            self.pub.publish(self.msg_type(taxels=self.base.copy(), stamp=float(tag)))
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                echoed = self.echo.read(timeout=remaining)
            except ReadTimeout:
                return None
            # An echo of an earlier, timed-out round trip must not end this one.
            if (echoed.tag if self.tag_field else echoed.stamp) == tag:
                return time.perf_counter_ns() - start

    def stream(self, n: int) -> None:
        wait_for(lambda: self.stream_pub.has_subscribers, READY_TIMEOUT_S, "tmw stream publisher")
        publish = self.stream_pub.publish
        msg = self.stream_msg
        for _ in range(n):
            publish(msg)

    def close(self) -> None:
        self.node.close()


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
            if self.done.wait(1.0) or self.count == seen:
                break
            seen = self.count
        return {"count": self.count, "first_ns": self.first_ns, "last_ns": self.last_ns}


class Pong(Protocol):
    counter: Counter

    def close(self) -> None: ...


class TmwPong:
    """Echoes and counts in callbacks: ``inline`` (on Zenoh's thread, as the raw pong does) or on the
    port's own thread (what a module's handlers get by default)."""

    def __init__(self, network: NetworkConfig, inline: bool, large: bool = False) -> None:
        msg_type: type[BenchTap] | type[BenchImage] = BenchImage if large else BenchTap
        self.counter = Counter()
        self.node = Node("bench-pong", network)
        try:
            self.pub = self.node.publisher(PONG_PORT, msg_type, RTT_QOS)
            self.sub = self.node.subscriber(
                PING_PORT,
                msg_type,
                Fifo(depth=64),
                callback=cast(Callable[[Message], None], self.pub.publish),
                inline=inline,
            )
            self.stream_sub = self.node.subscriber(
                STREAM_PORT, BenchTap, STREAM_BUFFERING, callback=self._count, inline=inline
            )
        except BaseException:
            self.node.close()
            raise

    def _count(self, msg: BenchTap) -> None:
        self.counter.hit()

    def close(self) -> None:
        self.node.close()


# -------------------------------------------------------------------------------------- raw zenoh-python


class ZenohPing:
    """Puts bytes made in the loop and reads the echo with ``recv()`` on zenoh's default channel."""

    def __init__(self, network: NetworkConfig, large: bool = False) -> None:
        self.session = open_session(network)
        try:
            raw = network.namespace  # pairs through one router must not hear each other
            self.pub = self.session.declare_publisher(f"{raw}/ping", **RTT_QOS.publisher_options())
            self.stream_pub = self.session.declare_publisher(
                f"{raw}/stream", **STREAM_QOS.publisher_options()
            )
            self.sub = self.session.declare_subscriber(f"{raw}/pong")
            wait_for(lambda: matching(self.pub.matching_status), READY_TIMEOUT_S, "zenoh ping publisher")
        except BaseException:
            self.session.close()
            raise
        # The same bytes the tmw side sends: an encoded message, so both carry the same byte count.
        base = BenchImage(taxels=np.zeros(IMAGE_SHAPE, np.uint8)) if large else BenchTap(taxels=tap_taxels())
        self.template = encode(base, seq=1, stamp=time.time())

    def round_trip(self, tag: int, timeout: float) -> int | None:
        # recv() has no timeout: the benchmark ends this process by PID if an echo never comes.
        start = time.perf_counter_ns()
        self.pub.put(tagged_frame(self.template, tag))
        while True:
            if frame_tag(self.sub.recv().payload.to_bytes()) == tag:
                return time.perf_counter_ns() - start

    def stream(self, n: int) -> None:
        wait_for(lambda: matching(self.stream_pub.matching_status), READY_TIMEOUT_S, "zenoh stream")
        put = self.stream_pub.put
        payload = self.template
        for _ in range(n):
            put(payload)

    def close(self) -> None:
        self.session.close()


class ZenohPong:
    def __init__(self, network: NetworkConfig) -> None:
        self.counter = Counter()
        self.session = open_session(network)
        try:
            raw = network.namespace
            self.pub = self.session.declare_publisher(f"{raw}/pong", **RTT_QOS.publisher_options())
            self.sub = self.session.declare_subscriber(f"{raw}/ping", self._echo)
            self.stream_sub = self.session.declare_subscriber(f"{raw}/stream", self._count)
        except BaseException:
            self.session.close()
            raise

    def _echo(self, sample: zenoh.Sample) -> None:
        self.pub.put(sample.payload)

    def _count(self, sample: zenoh.Sample) -> None:
        # A raw user needs the bytes to do anything with a sample: take them, as tmw does.
        sample.payload.to_bytes()
        self.counter.hit()

    def close(self) -> None:
        self.session.close()


# ------------------------------------------------------------------------------------------------ YARP


class YarpPing:
    """``BufferedPort<Bottle>`` out and in, connected to the pong's with ``carrier`` (tcp, fast_tcp)."""

    def __init__(self, carrier: str) -> None:
        import yarp

        ports = f"/bench/{carrier}"  # one pair per carrier, in one name server
        yarp.Network.init()
        self.yarp = yarp
        self.out = yarp.BufferedPortBottle()
        self.inp = yarp.BufferedPortBottle()
        self.inp.setStrict()
        if not (self.out.open(f"{ports}/ping:o") and self.inp.open(f"{ports}/ping:i")):
            raise RuntimeError("cannot open the YARP ping ports")
        wait_for(lambda: yarp.Network.exists(f"{ports}/pong:i", True), READY_TIMEOUT_S, "YARP pong ports")
        for src, dst in ((f"{ports}/ping:o", f"{ports}/pong:i"), (f"{ports}/pong:o", f"{ports}/ping:i")):
            if not yarp.Network.connect(src, dst, carrier):
                raise RuntimeError(f"cannot connect {src} to {dst} with {carrier}")
        # A tap's worth of bytes as text (a Bottle holds no raw buffer from Python): 1,200 characters.
        self.text = tap_taxels().tobytes().hex()[:YARP_TEXT_BYTES]

    def round_trip(self, tag: int, timeout: float) -> int | None:
        # read(True) has no timeout: the benchmark ends this process by PID if an echo never comes.
        start = time.perf_counter_ns()
        bottle = self.out.prepare()
        bottle.clear()
        bottle.addInt64(tag)
        bottle.addString(self.text)
        self.out.writeStrict()
        while True:
            echoed = self.inp.read(True)
            if echoed is not None and echoed.get(0).asInt64() == tag:
                return time.perf_counter_ns() - start

    def stream(self, n: int) -> None:
        raise RuntimeError("the YARP pair measures round trips only")

    def close(self) -> None:
        self.out.close()
        self.inp.close()
        self.yarp.Network.fini()


def yarp_pong(carrier: str) -> Pong:
    """Echoes in the port's callback (YARP's reader thread), as the tmw pong does on Zenoh's."""
    import yarp

    class Echo(yarp.BottleCallback):
        def __init__(self, out: Any) -> None:
            super().__init__()
            self.out = out

        def onRead(self, bottle: Any, *args: Any) -> None:
            echo = self.out.prepare()
            echo.copy(bottle)
            self.out.writeStrict()

    class YarpPong:
        def __init__(self) -> None:
            yarp.Network.init()
            self.counter = Counter()
            self.out = yarp.BufferedPortBottle()
            self.inp = yarp.BufferedPortBottle()
            self.inp.setStrict()
            self.echo = Echo(self.out)
            self.inp.useCallback(self.echo)
            ports = f"/bench/{carrier}"
            if not (self.out.open(f"{ports}/pong:o") and self.inp.open(f"{ports}/pong:i")):
                raise RuntimeError("cannot open the YARP pong ports")

        def close(self) -> None:
            self.inp.disableCallback()
            self.inp.close()
            self.out.close()
            yarp.Network.fini()

    return YarpPong()


# ------------------------------------------------------------------------------------------------ eCAL


class EcalPing:
    """eCAL 6's Python API with its default (shared-memory) local transport: bytes made in the loop and
    sent on a topic; the echo comes to a receive callback, eCAL's only way to read from Python, which
    hands it over on a queue."""

    def __init__(self, impl: str, large: bool) -> None:
        import ecal.nanobind_core as ecal

        self.ecal = ecal
        keep_large_buffers()  # as every other pair's process does when it opens its session
        ecal.initialize(f"bench-{impl}-ping")
        self.echoes: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.pub = ecal.Publisher(f"bench_{impl}_ping")
        self.sub = ecal.Subscriber(f"bench_{impl}_pong")
        self.sub.set_receive_callback(self._on_echo)
        # The same bytes the other pairs send: an encoded message, so all carry the same byte count.
        base = BenchImage(taxels=np.zeros(IMAGE_SHAPE, np.uint8)) if large else BenchTap(taxels=tap_taxels())
        self.template = encode(base, seq=1, stamp=time.time())

    def _on_echo(self, topic_id: Any, data_type: Any, data: Any) -> None:
        self.echoes.put(data.buffer)

    def round_trip(self, tag: int, timeout: float) -> int | None:
        start = time.perf_counter_ns()
        deadline = time.monotonic() + timeout
        self.pub.send(tagged_frame(self.template, tag))
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                echoed = self.echoes.get(timeout=remaining)
            except queue.Empty:
                return None
            if frame_tag(echoed) == tag:
                return time.perf_counter_ns() - start

    def stream(self, n: int) -> None:
        raise RuntimeError("the eCAL pairs measure round trips only")

    def close(self) -> None:
        self.ecal.finalize()


class EcalPong:
    """Echoes in the receive callback (eCAL's thread), as the other pongs do on their library's."""

    def __init__(self, impl: str) -> None:
        import ecal.nanobind_core as ecal

        self.ecal = ecal
        self.counter = Counter()
        keep_large_buffers()
        ecal.initialize(f"bench-{impl}-pong")
        self.pub = ecal.Publisher(f"bench_{impl}_pong")
        self.sub = ecal.Subscriber(f"bench_{impl}_ping")
        self.sub.set_receive_callback(self._echo)

    def _echo(self, topic_id: Any, data_type: Any, data: Any) -> None:
        self.pub.send(data.buffer)

    def close(self) -> None:
        self.ecal.finalize()


# ---------------------------------------------------------------------------------------------- serving


def handshake(ping: Ping) -> int:
    """Round trips until one echo comes back: the way back is up. Returns the next unused tag."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    tag = 1
    while ping.round_trip(tag, 0.2) is None:
        if time.monotonic() > deadline:
            raise TimeoutError(f"no echo within {READY_TIMEOUT_S} s")
        tag += 1
    return tag + 1


def usage() -> dict[str, int]:
    """CPU time (every thread, Zenoh's and YARP's included) and voluntary context switches so far: what
    a round trip costs the process besides its latency."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    return {"cpu_ns": time.process_time_ns(), "switches": own.ru_nvcsw}


def serve_ping(ping: Ping) -> None:
    # Tags only grow, so an echo left over from any earlier command can never match.
    tag = handshake(ping)
    reply({"ready": True})
    for line in sys.stdin:
        cmd, *args = line.split()
        if cmd == "rtt":
            n, timeout = int(args[0]), float(args[1])
            before = usage()
            samples = [ping.round_trip(t, timeout) for t in range(tag, tag + n)]
            after = usage()
            tag += n
            lost = samples.count(None)
            reply(
                {
                    "samples_ns": [s for s in samples if s is not None],
                    "lost": lost,
                    "before": before,
                    "after": after,
                }
            )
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
            reply(pong.counter.collect(float(args[0])))
        elif cmd == "usage":
            reply(usage())
        elif cmd == "quit":
            reply({"bye": True})
            return
        else:
            reply({"error": f"unknown command {cmd!r}"})


PINGS: dict[str, Callable[[NetworkConfig], Ping]] = {
    "tmw": TmwPing,
    "tmw-buffered": TmwPing,
    "tmw-fields": lambda net: TmwPing(net, tag_field=True),
    "zenoh": ZenohPing,
    "tmw-image-tcp": lambda net: TmwPing(net, large=True),
    "tmw-image-shm": lambda net: TmwPing(net, large=True),
    "tmw-image-tcp-returned": lambda net: TmwPing(net, large=True),
    "zenoh-image-tcp": lambda net: ZenohPing(net, large=True),
    "zenoh-image-shm": lambda net: ZenohPing(net, large=True),
    "yarp-tcp": lambda net: YarpPing("tcp"),
    "yarp-fast_tcp": lambda net: YarpPing("fast_tcp"),
    "ecal": lambda net: EcalPing("ecal", large=False),
    "ecal-image-shm": lambda net: EcalPing("ecalimage", large=True),
}
PONGS: dict[str, Callable[[NetworkConfig], Pong]] = {
    "tmw": lambda net: TmwPong(net, inline=True),
    "tmw-buffered": lambda net: TmwPong(net, inline=False),
    "tmw-fields": lambda net: TmwPong(net, inline=True),
    "zenoh": ZenohPong,
    "tmw-image-tcp": lambda net: TmwPong(net, inline=True, large=True),
    "tmw-image-shm": lambda net: TmwPong(net, inline=True, large=True),
    "tmw-image-tcp-returned": lambda net: TmwPong(net, inline=True, large=True),
    "zenoh-image-tcp": ZenohPong,
    "zenoh-image-shm": ZenohPong,
    "yarp-tcp": lambda net: yarp_pong("tcp"),
    "yarp-fast_tcp": lambda net: yarp_pong("fast_tcp"),
    "ecal": lambda net: EcalPong("ecal"),
    "ecal-image-shm": lambda net: EcalPong("ecalimage"),
}


def main(argv: list[str]) -> int:
    role, impl, topology, listen, connect = argv
    pin(role)
    network = network_for(impl, topology, listen, connect)
    if role == "ping":
        ping = PINGS[impl](network)
        try:
            serve_ping(ping)
        finally:
            ping.close()
    elif role == "pong":
        pong = PONGS[impl](network)
        try:
            serve_pong(pong)
        finally:
            pong.close()
    else:
        raise SystemExit(f"unknown role {role!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
