"""Transport overhead of tactile-mw ports against raw zenoh-python and YARP, side by side in one run.

The method is the one a user comparing middlewares on one host uses. A ping process and a pong (echo)
process per pair, started with ``subprocess`` (``bench/_transport_peer.py``), in two topologies:

- ``peer``: the pong listens on a loopback port and the ping connects to it directly, no router;
- ``client``: both are clients of a router in this process (tactile-mw's single-machine default).

Every ping builds its message inside the timed round trip (a typed ``BenchTap`` for tactile-mw, bytes
for zenoh, a Bottle for YARP) and reads the echo with a blocking read; the tactile-mw pong echoes in an
inline callback. Pairs:

- ``tmw`` / ``zenoh`` in both topologies: the headline ratios, target tmw <= 1.1 x zenoh in each;
- ``tmw-buffered`` (peer): the pong's callback on the port's own thread, a module's default;
- ``yarp-tcp`` / ``yarp-fast_tcp``: YARP ``BufferedPort<Bottle>`` over its tcp carriers, with a real
  ``yarpserver`` in a private network namespace (tests/yarp/lab.py); target tmw (peer) below it. Skipped,
  with the reason printed, where YARP's bindings (``make install-yarp``) or root are missing;
- ``tmw-image-shm`` / ``tmw-image-tcp`` (peer): a 640 x 480 uint8 image (300 KB) with shared memory on
  and off; target shm >= 3 x faster;
- ``tmw-image-tcp-returned`` (peer): the same 300 KB over tcp with ``network.keep_large_buffers`` off, as
  glibc's allocator does by default; target: keeping them is at least 10 % faster.

Rounds take the pairs in turn, in short slices of round trips whose order alternates, so that the noise
of this shared machine hits all alike; figures are medians over all samples, with each round's median
ratio as the range. One-way throughput (client topology, tmw and zenoh) and the in-process encode +
decode time of one tap complete the picture. A missed target is reported, never raised: benchmarks
measure, tests assert.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import platform
import queue
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib.metadata import version
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from tactile_mw.messages import COMPILED, Array, Message, bind, decode, decode_frame, encode
from tactile_mw.network import NetworkConfig, open_session
from tactile_mw.ports import Fifo, QoS

REPO = Path(__file__).resolve().parent.parent
RESULTS = Path(__file__).resolve().parent / "results" / "transport.json"

ROUNDS = 8
RTT_SLICES = 6
RTT_PER_SLICE = 60
IMAGE_RTT_PER_SLICE = 15
# Discarded before every timed slice: switching pairs leaves the one coming in cold (caches, scheduler).
RTT_SLICE_WARMUP = 8
RTT_WARMUP = 200
RTT_TIMEOUT_S = 1.0
STREAM_PER_ROUND = 50_000
STREAM_WARMUP = 2_000
STREAM_TIMEOUT_S = 30.0
CODEC_BATCHES = 100
CODEC_BATCH = 100
START_TIMEOUT_S = 30.0
# Past this, no new round starts: the figures so far are reported rather than the run overstaying.
BUDGET_S = 150.0

TARGET_RTT_RATIO = 1.1
TARGET_THROUGHPUT_RATIO = 0.8
TARGET_CODEC_US = 20.0
TARGET_SHM_SPEEDUP = 3.0

# One QoS per pattern, for every implementation: the raw side takes ``publisher_options()`` of the same
# object. Blocking congestion control: nothing is dropped.
RTT_QOS = QoS(priority="data_high", congestion="block", express=True)
# Batching stays on for the stream: it is what makes zenoh fast one way, and both sides get it.
STREAM_QOS = QoS(priority="data", congestion="block", express=False)
STREAM_BUFFERING = Fifo(depth=1024, block_s=5.0)

TAP_SHAPE = (12, 100)
IMAGE_SHAPE = (480, 640)
_TAG_BYTES = 8


class BenchTap(Message):
    """A tap as the sensor sends it: 12 taxels x 100 samples of uint8 (the middleware knows no touch)."""

    schema_name = "bench.Tap"
    taxels: Annotated[np.ndarray, Array("uint8", TAP_SHAPE)]
    #: The round trip's tag in the tmw-fields pair; 0 (a steady header) in the others and in images.
    tag: int = 0


class BenchImage(Message):
    """A large message: one 640 x 480 uint8 image (a tactile camera's), 300 KB."""

    schema_name = "bench.Image"
    taxels: Annotated[np.ndarray, Array("uint8", IMAGE_SHAPE)]
    tag: int = 0


def tap_taxels(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, TAP_SHAPE, dtype=np.uint8)


# Each round trip carries a tag, so that a ping tells its own echo from a late one of an earlier, timed-out
# round trip: the typed message's stamp (tmw; its tag field in the tmw-fields pair), an integer of the
# Bottle (YARP), the last 8 bytes of the frame (raw zenoh). Each side tags as its own user would.
def tagged_frame(template: bytes, tag: int) -> bytes:
    return template[:-_TAG_BYTES] + tag.to_bytes(_TAG_BYTES, "little")


def frame_tag(frame: bytes) -> int:
    return int.from_bytes(frame[-_TAG_BYTES:], "little")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class PeerError(RuntimeError):
    """A helper process failed, answered nonsense or did not answer in time."""


class Peer:
    """A ping or pong process: commands on its stdin, one JSON answer per line on its stdout.

    ``prefix`` runs it under another command (``ip netns exec NS`` for the YARP pairs)."""

    def __init__(self, argv: list[str], name: str, prefix: list[str], env: dict[str, str]) -> None:
        self.name = name
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, "-m", "bench._transport_peer", *argv],
            cwd=REPO,
            env=dict(env, PYTHONUNBUFFERED="1"),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        # Reads happen on threads: every wait for an answer has a timeout, and stderr is drained (a full
        # pipe would block the process) while its tail is kept to explain a failure.
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._errors: deque[str] = deque(maxlen=40)
        self._readers = [
            threading.Thread(target=self._read, args=(self.proc.stdout, True), daemon=True),
            threading.Thread(target=self._read, args=(self.proc.stderr, False), daemon=True),
        ]
        for reader in self._readers:
            reader.start()

    def _read(self, stream: Any, answers: bool) -> None:
        for line in stream:
            # YARP logs to stdout too: only JSON objects are answers, the rest is kept with stderr.
            (self._lines.put if answers and line.startswith("{") else self._errors.append)(line)
        if answers:
            self._lines.put(None)

    def expect(self, timeout: float) -> dict[str, Any]:
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            raise PeerError(f"{self.name}: no answer within {timeout} s\n{''.join(self._errors)}") from None
        if line is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=5)
            raise PeerError(f"{self.name} exited with code {self.proc.returncode}\n{''.join(self._errors)}")
        try:
            answer: dict[str, Any] = json.loads(line)
        except json.JSONDecodeError:
            raise PeerError(f"{self.name} answered {line!r}") from None
        if "error" in answer:
            raise PeerError(f"{self.name}: {answer['error']}")
        return answer

    def request(self, command: str, timeout: float) -> dict[str, Any]:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(command + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            raise PeerError(f"{self.name} is gone\n{''.join(self._errors)}") from None
        return self.expect(timeout)

    def stop(self) -> None:
        """Ask it to close its session and leave; end it by PID if it does not."""
        if self.proc.poll() is None:
            with contextlib.suppress(PeerError, OSError):
                self.request("quit", timeout=5.0)
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5.0)
        for stream in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        for reader in self._readers:
            reader.join(timeout=2.0)


# ----------------------------------------------------------------------------------------------- codec


def _per_op_us(fn: Callable[[], object]) -> float:
    """Median over batches of the time per call, in microseconds (batches hide the timer's own cost)."""
    per_op: list[float] = []
    for _ in range(CODEC_BATCHES):
        start = time.perf_counter_ns()
        for _ in range(CODEC_BATCH):
            fn()
        per_op.append((time.perf_counter_ns() - start) / CODEC_BATCH / 1000)
    return round(statistics.median(per_op), 3)


def bench_codec() -> dict[str, float]:
    taxels = tap_taxels()
    msg = BenchTap(taxels=taxels)
    frame = encode(msg, seq=1, stamp=time.time())
    parsed = decode_frame(frame)
    stamp = time.time()
    python = BenchTap._codec  # the pure-Python codec, which the compiled one stands in front of
    for _ in range(200):  # warm the caches (dtype table, pydantic's validators) before timing
        decode(encode(msg, seq=1, stamp=stamp), BenchTap)
        python.decode(python.encode(msg, 1, stamp))
    return {
        "compiled": float(COMPILED is not None),
        "roundtrip_us": _per_op_us(lambda: decode(encode(msg, seq=1, stamp=stamp), BenchTap)),
        "python_roundtrip_us": _per_op_us(lambda: python.decode(python.encode(msg, 1, stamp))),
        "encode_us": _per_op_us(lambda: encode(msg, seq=1, stamp=stamp)),
        "decode_us": _per_op_us(lambda: decode(frame, BenchTap)),
        "bind_us": _per_op_us(lambda: bind(parsed, BenchTap)),
        "construct_us": _per_op_us(lambda: BenchTap(taxels=taxels)),
        # The same message through pydantic's validator alone, which the compiled builder stands in for.
        "validate_us": _per_op_us(lambda: BenchTap.model_validate({"taxels": taxels})),
        "frame_bytes": float(len(frame)),
    }


# ------------------------------------------------------------------------------------------- the pairs


@dataclass
class Pair:
    """One ping and its pong, and what they measured across rounds."""

    impl: str
    topology: str  # "peer", "client" or "yarp"
    per_slice: int = RTT_PER_SLICE
    ping: Peer | None = None
    pong: Peer | None = None
    rtt_ns: list[int] = field(default_factory=list)
    round_medians_us: list[float] = field(default_factory=list)
    lost: int = 0
    rates: list[float] = field(default_factory=list)
    stream_missing: int = 0
    #: Per slice and round trip: ping CPU ns, ping voluntary switches, pong CPU ns, pong switches.
    usage: list[list[float]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"{self.impl} {self.topology}"

    def median_us(self) -> float | None:
        return round(statistics.median(self.rtt_ns) / 1000, 2) if self.rtt_ns else None

    def summary(self) -> dict[str, Any]:
        rtt = np.asarray(self.rtt_ns, dtype=np.float64) / 1000
        return {
            "rtt_median_us": self.median_us(),
            "rtt_p99_us": round(float(np.percentile(rtt, 99)), 2) if rtt.size else None,
            "rtt_samples": int(rtt.size),
            "rtt_lost": self.lost,
            "rtt_round_medians_us": [round(v, 1) for v in self.round_medians_us],
            "msgs_per_s": round(statistics.median(self.rates)) if self.rates else None,
            "stream_missing": self.stream_missing,
            **self.per_round_trip(),
        }

    def per_round_trip(self) -> dict[str, float | None]:
        """Medians over slices of what one round trip costs each process: CPU (all its threads, so a
        runtime's idle polling counts too) and voluntary context switches (a thread's wait and wake)."""
        names = ("ping_cpu_us", "ping_switches", "pong_cpu_us", "pong_switches")
        if not self.usage:
            return dict.fromkeys(names)
        medians = [statistics.median(row[i] for row in self.usage) for i in range(4)]
        return {
            name: round(value / 1000 if name.endswith("_us") else value, 2)
            for name, value in zip(names, medians, strict=True)
        }

    def stop(self) -> None:
        # Ping first: a pong outliving its ping is harmless, the reverse leaves a ping waiting on echoes.
        for peer in (self.ping, self.pong):
            if peer is not None:
                peer.stop()


def _zenoh_pairs() -> list[Pair]:
    if os.environ.get("BENCH_TRANSPORT_PAIRS"):  # a subset, e.g. "tmw:peer,zenoh:peer"
        chosen = [p.split(":") for p in os.environ["BENCH_TRANSPORT_PAIRS"].split(",")]
        return [Pair(impl, topology, IMAGE_RTT_PER_SLICE if "image" in impl else RTT_PER_SLICE)
                for impl, topology in chosen]  # fmt: skip
    return [
        Pair("tmw", "peer"),
        Pair("zenoh", "peer"),
        Pair("tmw", "client"),
        Pair("zenoh", "client"),
        Pair("tmw-buffered", "peer"),
        Pair("tmw-fields", "peer"),
        Pair("tmw-image-shm", "peer", IMAGE_RTT_PER_SLICE),
        Pair("tmw-image-tcp", "peer", IMAGE_RTT_PER_SLICE),
        Pair("tmw-image-tcp-returned", "peer", IMAGE_RTT_PER_SLICE),
        Pair("zenoh-image-shm", "peer", IMAGE_RTT_PER_SLICE),
        Pair("zenoh-image-tcp", "peer", IMAGE_RTT_PER_SLICE),
    ]


def _host_env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("TMW_PURE_PYTHON", None)
    return env


def start_pair(pair: Pair, router: str, prefix: list[str], env: dict[str, str]) -> None:
    """The pong, then the ping; each answers ``ready`` once up (the ping: after one echo came back)."""
    if pair.topology == "peer":
        pong_listen = f"tcp/127.0.0.1:{free_port()}"
        pong_args = ["pong", pair.impl, "peer", pong_listen, "-"]
        ping_args = ["ping", pair.impl, "peer", f"tcp/127.0.0.1:{free_port()}", pong_listen]
    else:
        pong_args = ["pong", pair.impl, pair.topology, "-", router]
        ping_args = ["ping", pair.impl, pair.topology, "-", router]
    pair.pong = Peer(pong_args, f"{pair.name} pong", prefix, env)
    pair.pong.expect(START_TIMEOUT_S)
    pair.ping = Peer(ping_args, f"{pair.name} ping", prefix, env)
    pair.ping.expect(START_TIMEOUT_S)
    pair.ping.request(f"rtt {RTT_WARMUP // (4 if 'image' in pair.impl else 1)} {RTT_TIMEOUT_S}", 120)


def run_slice(pair: Pair) -> list[int]:
    assert pair.ping is not None
    pair.ping.request(f"rtt {RTT_SLICE_WARMUP} {RTT_TIMEOUT_S}", timeout=60)
    assert pair.pong is not None
    pong_before = pair.pong.request("usage", 10)
    answer = pair.ping.request(f"rtt {pair.per_slice} {RTT_TIMEOUT_S}", timeout=pair.per_slice + 60)
    pong_after = pair.pong.request("usage", 10)
    pair.lost += answer["lost"]
    pair.usage.append(
        [(after[k] - before[k]) / pair.per_slice for before, after in
         ((answer["before"], answer["after"]), (pong_before, pong_after)) for k in ("cpu_ns", "switches")]
    )  # fmt: skip
    return list(answer["samples_ns"])


def run_round(pairs: list[Pair], rnd: int) -> None:
    """Round trips in short slices, the pairs taking turns and swapping order each slice: whichever pair
    ran first after a pause was up to 25 % faster, an order effect that long blocks would keep."""
    order = pairs if rnd % 2 == 0 else pairs[::-1]
    samples: dict[str, list[int]] = {pair.name: [] for pair in pairs}
    for piece in range(RTT_SLICES):
        for pair in order if piece % 2 == 0 else order[::-1]:
            samples[pair.name].extend(run_slice(pair))
    for pair in pairs:
        got = samples[pair.name]
        pair.rtt_ns.extend(got)
        if got:
            pair.round_medians_us.append(statistics.median(got) / 1000)


def run_stream(pair: Pair) -> None:
    assert pair.ping is not None and pair.pong is not None
    pair.pong.request(f"arm {STREAM_PER_ROUND}", timeout=10)
    pair.ping.request(f"stream {STREAM_PER_ROUND}", timeout=STREAM_TIMEOUT_S + 30)
    got = pair.pong.request(f"collect {STREAM_TIMEOUT_S}", timeout=STREAM_TIMEOUT_S + 30)
    pair.stream_missing += STREAM_PER_ROUND - got["count"]
    window_ns = got["last_ns"] - got["first_ns"]
    if got["count"] > 1 and window_ns > 0:
        pair.rates.append((got["count"] - 1) * 1e9 / window_ns)


def ecal_unavailable() -> str | None:
    """Why the eCAL rows cannot run here, or None: they need eCAL's Python package (the ``bench`` extra)."""
    if importlib.util.find_spec("ecal") is None:
        return "eCAL's Python package is not installed (pip install -e '.[bench]', or make bench)"
    return None


def yarp_unavailable() -> str | None:
    from tests.yarp.lab import yarp_unavailable_reason

    return yarp_unavailable_reason()


@contextlib.contextmanager
def yarp_namespace() -> Iterator[tuple[list[str], dict[str, str]] | str]:
    """(command prefix, environment) for processes in a private namespace with a ``yarpserver``, or why
    there can be none."""
    reason = yarp_unavailable()
    if reason is not None:
        yield reason
        return
    from tests.yarp.lab import LabError, YarpLab

    with tempfile.TemporaryDirectory(prefix="bench-transport-yarp-") as workdir:
        lab = YarpLab(Path(workdir))
        try:
            lab.make()
            lab.yarpserver()
        except (LabError, AssertionError) as exc:
            lab.close()
            yield f"the YARP lab failed: {str(exc).splitlines()[0]}"
            return
        try:
            yield ["ip", "netns", "exec", lab.netns], lab.env()
        finally:
            lab.close()


def measure(pairs: list[Pair], yarp: tuple[list[str], dict[str, str]] | None) -> tuple[int, float]:
    """Start every pair, run the rounds and the streams; (rounds done, seconds)."""
    started = time.monotonic()
    router_endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(NetworkConfig(mode="router", listen=[router_endpoint], connect=[]))
    rounds = 0
    try:
        for pair in pairs:
            prefix, env = yarp if pair.topology == "yarp" and yarp is not None else ([], _host_env())
            start_pair(pair, router_endpoint, prefix, env)
        streams = [p for p in pairs if p.topology == "client" and p.impl in ("tmw", "zenoh")]
        for pair in streams:
            pair.ping.request(f"stream {STREAM_WARMUP}", timeout=60)  # type: ignore[union-attr]
        for rnd in range(ROUNDS):
            if time.monotonic() - started > BUDGET_S:
                print(f"  time budget of {BUDGET_S:.0f} s spent: stopping after {rnd} rounds", flush=True)
                break
            run_round(pairs, rnd)
            for pair in streams if rnd % 2 == 0 else streams[::-1]:
                run_stream(pair)
            rounds += 1
            print(f"  round {rnd + 1}/{ROUNDS}: " + _round_line(pairs), flush=True)
    finally:
        try:
            for pair in pairs:
                pair.stop()
        finally:
            router.close()
    return rounds, time.monotonic() - started


def _round_line(pairs: list[Pair]) -> str:
    return ", ".join(f"{p.name} {p.round_medians_us[-1]:.0f}" for p in pairs if p.round_medians_us) + " us"


# ---------------------------------------------------------------------------------------------- report


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 3) if a is not None and b else None


@dataclass(frozen=True)
class Comparison:
    """``slower`` against ``faster``-is-better ``base``: the ratio of medians, its per-round range, and the
    target it must meet (ratio <= ``at_most``)."""

    label: str
    pair: str
    base: str
    at_most: float | None  # None: a figure to compare with, no target

    def figures(self, by_name: dict[str, Pair]) -> dict[str, Any]:
        pair, base = by_name.get(self.pair), by_name.get(self.base)
        target = "-" if self.at_most is None else f"<= {self.at_most:.2g}"
        if pair is None or base is None or not pair.rtt_ns or not base.rtt_ns:
            return {"ratio": None, "rounds": [], "met": None, "target": target}
        rounds = [round(a / b, 3) for a, b in zip(pair.round_medians_us, base.round_medians_us, strict=False)]
        ratio = _ratio(pair.median_us(), base.median_us())
        met = None if self.at_most is None or ratio is None else ratio <= self.at_most
        return {"ratio": ratio, "rounds": rounds, "met": met, "target": target}


COMPARISONS = [
    Comparison("tmw / zenoh, peer", "tmw peer", "zenoh peer", TARGET_RTT_RATIO),
    Comparison("tmw / zenoh, client", "tmw client", "zenoh client", TARGET_RTT_RATIO),
    Comparison("tmw / YARP tcp", "tmw peer", "yarp-tcp yarp", 1.0),
    Comparison("tmw / YARP fast_tcp", "tmw peer", "yarp-fast_tcp yarp", 1.0),
    # The speed-up's inverse: shared memory must take at most a third of the tcp path's time.
    Comparison("300 KB shm / tcp", "tmw-image-shm peer", "tmw-image-tcp peer", 1 / TARGET_SHM_SPEEDUP),
    Comparison("300 KB shm / tcp, raw zenoh", "zenoh-image-shm peer", "zenoh-image-tcp peer", 1 / 3),
    Comparison("300 KB tcp, buffers kept", "tmw-image-tcp peer", "tmw-image-tcp-returned peer", 0.9),
    Comparison("tmw-buffered / zenoh, peer", "tmw-buffered peer", "zenoh peer", 1.2),
    # A plain field that changes with every message writes and parses only the fields' JSON.
    Comparison("changing field / steady, peer", "tmw-fields peer", "tmw peer", 1.1),
    # eCAL's own shared memory, where its Python package is installed: figures to compare with.
    Comparison("300 KB shm, tmw / eCAL", "tmw-image-shm peer", "ecal-image-shm local", None),
    Comparison("300 KB shm, raw zenoh / eCAL", "zenoh-image-shm peer", "ecal-image-shm local", None),
    Comparison("tmw peer / eCAL, 1,200 B", "tmw peer", "ecal local", None),
]


def _verdict(met: bool | None, target: str = "") -> str:
    if target == "-":
        return "(to compare)"
    return "no figure" if met is None else ("target met" if met else "target missed")


def _throughput(by_name: dict[str, Pair]) -> dict[str, Any]:
    rates = [
        by_name[name].summary()["msgs_per_s"] if name in by_name else None
        for name in ("tmw client", "zenoh client")
    ]
    ratio = _ratio(rates[0], rates[1])
    met = None if ratio is None else ratio >= TARGET_THROUGHPUT_RATIO
    print(
        f"  one way, client: tmw {rates[0]} msgs/s, zenoh {rates[1]} msgs/s, ratio {ratio} "
        f"(target >= {TARGET_THROUGHPUT_RATIO}) {_verdict(met)}"
    )
    return {"ratio": ratio, "met": met, "target": f">= {TARGET_THROUGHPUT_RATIO}"}


def _print_pairs(pairs: list[Pair]) -> None:
    print(f"  {'pair':30}{'rtt median':>12}{'p99':>9}{'rounds':>11}   per round trip: CPU us, switches")
    for pair in pairs:
        s = pair.summary()
        spread = (
            f"{min(pair.round_medians_us):.0f}-{max(pair.round_medians_us):.0f}" if s["rtt_samples"] else "-"
        )
        median, p99 = s["rtt_median_us"] or 0, s["rtt_p99_us"] or 0
        costs = (
            f"ping {s['ping_cpu_us']}, {s['ping_switches']}; pong {s['pong_cpu_us']}, {s['pong_switches']}"
        )
        print(f"  {pair.name:30}{median:>10.1f}us{p99:>7.0f}us{spread:>11}   {costs}")


def _print_ratios(ratios: dict[str, dict[str, Any]]) -> None:
    for label, r in ratios.items():
        rounds = f"rounds {min(r['rounds']):.2f}-{max(r['rounds']):.2f}" if r.get("rounds") else ""
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}"
        print(f"  {label:28}{ratio:>8}  {rounds:22} target {r['target']:8} {_verdict(r['met'], r['target'])}")
    for label in ("300 KB shm / tcp", "300 KB shm / tcp, raw zenoh"):
        if ratios.get(label, {}).get("ratio"):
            speedup = 1 / ratios[label]["ratio"]
            print(f"  {label}: shared memory {speedup:.1f}x faster (target >= {TARGET_SHM_SPEEDUP})")


def _print_codec(codec: dict[str, float]) -> None:
    met = codec["roundtrip_us"] <= TARGET_CODEC_US
    path = "compiled" if COMPILED is not None else "tactile_mw._fast is not built"
    print(
        f"  codec enc+dec {codec['roundtrip_us']:.2f} us (target <= {TARGET_CODEC_US}) {_verdict(met)}; "
        f"encode {codec['encode_us']:.2f}, decode {codec['decode_us']:.2f}, build a message "
        f"{codec['construct_us']:.2f} (pydantic's validator {codec['validate_us']:.2f}), pure Python enc+dec "
        f"{codec['python_roundtrip_us']:.1f} ({path})"
    )


def print_report(pairs: list[Pair], codec: dict[str, float], yarp_skipped: str | None) -> dict[str, Any]:
    by_name = {pair.name: pair for pair in pairs}
    print()
    _print_pairs(pairs)
    if yarp_skipped:
        print(f"  YARP rows skipped: {yarp_skipped}")
    ratios = {c.label: c.figures(by_name) for c in COMPARISONS}
    print()
    _print_ratios(ratios)
    ratios["throughput tmw / zenoh"] = _throughput(by_name)
    _print_codec(codec)
    return ratios


def main() -> None:
    print(
        f"transport: {ROUNDS} rounds x {RTT_SLICES} slices x {RTT_PER_SLICE} round trips per pair "
        f"({IMAGE_RTT_PER_SLICE} for 300 KB), messages built in the loop; streams of {STREAM_PER_ROUND}",
        flush=True,
    )
    codec = bench_codec()
    pairs = _zenoh_pairs()
    ecal_skipped = ecal_unavailable()
    if ecal_skipped is None and not os.environ.get("BENCH_TRANSPORT_PAIRS"):
        pairs += [Pair("ecal", "local"), Pair("ecal-image-shm", "local", IMAGE_RTT_PER_SLICE)]
    with yarp_namespace() as yarp:
        skipped = yarp if isinstance(yarp, str) else None
        if skipped is None:
            pairs += [Pair("yarp-tcp", "yarp"), Pair("yarp-fast_tcp", "yarp")]
        rounds, elapsed = measure(pairs, None if isinstance(yarp, str) else yarp)
    ratios = print_report(pairs, codec, skipped)
    if ecal_skipped:
        print(f"  eCAL rows skipped: {ecal_skipped}")
    result = {
        "pairs": {pair.name: pair.summary() for pair in pairs},
        "ratios": ratios,
        "codec": codec,
        "yarp_skipped": skipped,
        "ecal_skipped": ecal_skipped,
        "config": {
            "rounds": rounds,
            "rtt_slices": RTT_SLICES,
            "rtt_per_slice": RTT_PER_SLICE,
            "image_rtt_per_slice": IMAGE_RTT_PER_SLICE,
            "rtt_qos": RTT_QOS.__dict__,
            "stream_per_round": STREAM_PER_ROUND,
            "method": "messages built inside the timed loop; blocking reads; interleaved slices",
        },
        "env": {
            "when": datetime.now(UTC).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "eclipse_zenoh": version("eclipse-zenoh"),
            "cpus": os.cpu_count(),
            "loadavg_1m": os.getloadavg()[0],
            "elapsed_s": round(elapsed, 1),
        },
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(f"  wrote {RESULTS.relative_to(REPO)}")


if __name__ == "__main__":
    main()
