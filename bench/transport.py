"""Transport overhead of tactile-mw ports against raw zenoh-python, side by side in one run.

Every implementation uses the same topology: a router in this process on a free loopback port, and a
ping process and a pong (echo) process, clients of that router, started with ``subprocess``
(``bench/_transport_peer.py``). Five implementations:

- ``tmw``: tactile-mw ports; the pong echoes and counts in inline callbacks (on Zenoh's thread, as the
  raw pong does), the ping reads its echoes through a buffered port. These give the headline ratios.
- ``tmw-buffered``: the same with callbacks on the ports' own threads, a module's default.
- ``tmw-python``: as ``tmw``, with ``TMW_PURE_PYTHON=1``: the ports without their compiled hot path.
- ``floor``: raw zenoh-python plus the least any typed Python port does per message (a frame packed on
  send; one numpy view and one bare message object on receipt, no checks): how far towards raw zenoh
  code in pure Python can go at all.
- ``zenoh``: raw zenoh-python sending the bytes of an encoded tap, so all carry the same byte count.

Each ping builds every payload of a block of round trips before the first of them, so the user's work
never runs in, beside or between timed round trips (on two cores, building the next payload while an echo
was in flight delayed that echo). Rounds alternate the implementations (and their order), and within a
round the round trips come in short slices taken in turn, so that the noise of this shared machine, and
the advantage of whichever pair runs first, hit all alike.

Figures: round-trip latency (median, p99 over all samples), one-way throughput (median over rounds of the
receiver's rate over its receive window), and the in-process encode + decode time of one tap.
Targets: rtt ratio <= 1.2, throughput ratio >= 0.8, codec round trip <= 20 us. A miss is reported, never
raised: benchmarks measure, tests assert.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import queue
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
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

# Even, so each implementation goes first in as many rounds as the other.
ROUNDS = 10
RTT_PER_ROUND = 500
RTT_WARMUP = 200
# Each round's round trips come in this many slices, the implementations taking turns.
RTT_SLICES = 10
# Discarded before every timed slice: switching pairs leaves the one coming in cold (caches, scheduler).
RTT_SLICE_WARMUP = 10
RTT_TIMEOUT_S = 1.0
STREAM_PER_ROUND = 100_000
STREAM_WARMUP = 2_000
STREAM_TIMEOUT_S = 30.0
CODEC_BATCHES = 100
CODEC_BATCH = 100
CODEC_SPACED = 200
CODEC_GAP_S = 0.001
START_TIMEOUT_S = 30.0
# Past this, no new round starts: the figures so far are reported rather than the run overstaying.
BUDGET_S = 100.0

TARGET_RTT_RATIO = 1.2
TARGET_THROUGHPUT_RATIO = 0.8
TARGET_CODEC_US = 20.0

PING_PORT = "/bench/ping"
PONG_PORT = "/bench/pong"
STREAM_PORT = "/bench/stream"
RAW_PING_KEY = "bench/raw/ping"
RAW_PONG_KEY = "bench/raw/pong"
RAW_STREAM_KEY = "bench/raw/stream"
FLOOR_PING_KEY = "bench/floor/ping"
FLOOR_PONG_KEY = "bench/floor/pong"
FLOOR_STREAM_KEY = "bench/floor/stream"

# One QoS per pattern, applied to both implementations: the raw side takes ``publisher_options()`` of the
# same object, so the two can never drift apart. Blocking congestion control: nothing is dropped.
RTT_QOS = QoS(priority="data_high", congestion="block", express=True)
# Batching stays on for the stream: it is what makes zenoh fast one way, and both sides get it.
STREAM_QOS = QoS(priority="data", congestion="block", express=False)
# Deep enough to ride out scheduling hiccups; when full, zenoh's thread waits and back-pressure reaches
# the publisher instead of samples being dropped.
STREAM_BUFFERING = Fifo(depth=1024, block_s=5.0)

TAP_SHAPE = (12, 100)
_TAG_BYTES = 8


class BenchTap(Message):
    """A tap as the sensor sends it: 12 taxels x 100 samples of uint8 (the middleware knows no touch)."""

    schema_name = "bench.Tap"
    taxels: Annotated[np.ndarray, Array("uint8", TAP_SHAPE)]


def tap_taxels(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, TAP_SHAPE, dtype=np.uint8)


# Each round trip carries a tag in the last taxel bytes, which are also the last bytes of the frame: a
# ping tells its own echo from a late one of an earlier, timed-out round trip, on both sides alike.
def tagged_taxels(base: np.ndarray, tag: int) -> np.ndarray:
    arr = base.copy()
    arr.reshape(-1)[-_TAG_BYTES:] = np.frombuffer(tag.to_bytes(_TAG_BYTES, "little"), dtype=np.uint8)
    return arr


def taxels_tag(arr: np.ndarray) -> int:
    return int.from_bytes(arr.reshape(-1)[-_TAG_BYTES:].tobytes(), "little")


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
    """A ping or pong process: commands on its stdin, one JSON answer per line on its stdout."""

    def __init__(self, role: str, impl: str, endpoint: str) -> None:
        self.name = f"{impl}-{role}"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("TMW_PURE_PYTHON", None)
        if impl in PURE_PYTHON_IMPLS:
            env["TMW_PURE_PYTHON"] = "1"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bench._transport_peer", role, impl, endpoint],
            cwd=REPO,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        # Reads happen on threads: every wait for an answer can have a timeout, and stderr is drained
        # (a full pipe would block the process) while its tail is kept to explain a failure.
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._errors: deque[str] = deque(maxlen=40)
        self._readers = [
            threading.Thread(target=self._read, name=f"out-{self.name}", daemon=True),
            threading.Thread(target=self._drain, name=f"err-{self.name}", daemon=True),
        ]
        for reader in self._readers:
            reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def _drain(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self._errors.append(line)

    def stderr_tail(self) -> str:
        return "".join(self._errors)

    def expect(self, timeout: float) -> dict[str, Any]:
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            raise PeerError(f"{self.name}: no answer within {timeout} s\n{self.stderr_tail()}") from None
        if line is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=5)
            raise PeerError(
                f"{self.name} exited with code {self.proc.returncode}\n{self.stderr_tail()}"
            ) from None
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
            raise PeerError(f"{self.name} is gone\n{self.stderr_tail()}") from None
        return self.expect(timeout)

    def stop(self) -> None:
        """Ask it to close its session and leave; end it by PID if it does not."""
        try:
            if self.proc.poll() is None:
                with contextlib.suppress(PeerError, OSError):
                    self.request("quit", timeout=5.0)
                try:
                    self.proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=5.0)
        finally:
            if self.proc.stdin is not None:
                with contextlib.suppress(OSError):
                    self.proc.stdin.close()
            # The readers reach EOF once the process is gone; only then are their pipes closed.
            for reader in self._readers:
                reader.join(timeout=2.0)
            for stream in (self.proc.stdout, self.proc.stderr):
                if stream is not None:
                    with contextlib.suppress(OSError):
                        stream.close()


# ----------------------------------------------------------------------------------------------- codec


def _per_op_us(fn: Callable[[], object], batches: int = CODEC_BATCHES, batch: int = CODEC_BATCH) -> float:
    """Median over batches of the time per call, in microseconds (batches hide the timer's own cost)."""
    per_op: list[float] = []
    for _ in range(batches):
        start = time.perf_counter_ns()
        for _ in range(batch):
            fn()
        per_op.append((time.perf_counter_ns() - start) / batch / 1000)
    return round(statistics.median(per_op), 3)


def _spaced_us(fn: Callable[[], object]) -> float:
    """Median of single calls a millisecond apart: closer to what one message costs in a real echo, where
    caches have gone cold between samples (1.6-2x the batched figure on this machine)."""
    times: list[float] = []
    for _ in range(CODEC_SPACED):
        time.sleep(CODEC_GAP_S)
        start = time.perf_counter_ns()
        fn()
        times.append((time.perf_counter_ns() - start) / 1000)
    return round(statistics.median(times), 3)


def bench_codec() -> dict[str, float]:
    taxels = tap_taxels()
    msg = BenchTap(taxels=taxels)
    frame = encode(msg, seq=1, stamp=time.time())
    parsed = decode_frame(frame)
    stamp = time.time()

    def roundtrip() -> BenchTap:
        return decode(encode(msg, seq=1, stamp=stamp), BenchTap)

    python = BenchTap._codec  # the pure-Python codec, which the compiled one stands in front of

    def python_roundtrip() -> BenchTap:
        return python.decode(python.encode(msg, 1, stamp))

    # Warm the caches (dtype table, pydantic's validators) before timing.
    for _ in range(200):
        roundtrip()
        python_roundtrip()
    return {
        "compiled": float(COMPILED is not None),
        "roundtrip_us": _per_op_us(roundtrip),
        "python_roundtrip_us": _per_op_us(python_roundtrip),
        "python_encode_us": _per_op_us(lambda: python.encode(msg, 1, stamp)),
        "python_decode_us": _per_op_us(lambda: python.decode(frame)),
        "roundtrip_spaced_1ms_us": _spaced_us(roundtrip),
        "encode_us": _per_op_us(lambda: encode(msg, seq=1, stamp=stamp)),
        "decode_us": _per_op_us(lambda: decode(frame, BenchTap)),
        "decode_frame_us": _per_op_us(lambda: decode_frame(frame)),
        "bind_us": _per_op_us(lambda: bind(parsed, BenchTap)),
        "construct_us": _per_op_us(lambda: BenchTap(taxels=taxels)),
        "raw_numpy_roundtrip_us": _per_op_us(
            lambda: np.frombuffer(taxels.tobytes(), dtype=np.uint8).reshape(TAP_SHAPE)
        ),
        "frame_bytes": float(len(frame)),
    }


# ------------------------------------------------------------------------------------------- transport

# tmw: callbacks on Zenoh's thread, as the raw side; tmw-buffered: on the port's own thread, a module's
# default; tmw-python: as tmw, without the compiled hot path; floor: raw zenoh-python plus the least a
# typed Python port does (see FloorCodec).
IMPLS = ("tmw", "tmw-buffered", "tmw-python", "floor", "zenoh")
PURE_PYTHON_IMPLS = frozenset(["tmw-python"])


class Side:
    """What one implementation measured, accumulated across rounds."""

    def __init__(self) -> None:
        self.rtt_ns: list[int] = []
        self.rtt_round_medians_us: list[float] = []
        self.lost = 0
        self.rates: list[float] = []
        self.send_rates: list[float] = []
        self.stream_missing = 0
        self.receiver_stats: dict[str, Any] = {}

    def summary(self) -> dict[str, Any]:
        rtt_us = np.asarray(self.rtt_ns, dtype=np.float64) / 1000
        has_rtt = rtt_us.size > 0
        return {
            "rtt_median_us": _round(float(np.median(rtt_us)) if has_rtt else None, 2),
            "rtt_p99_us": _round(float(np.percentile(rtt_us, 99)) if has_rtt else None, 2),
            "msgs_per_s": _round(statistics.median(self.rates) if self.rates else None, 0),
            "rtt_p90_us": _round(float(np.percentile(rtt_us, 90)) if has_rtt else None, 2),
            "rtt_min_us": _round(float(rtt_us.min()) if has_rtt else None, 2),
            "rtt_samples": int(rtt_us.size),
            "rtt_lost": self.lost,
            "rtt_round_medians_us": [round(v, 1) for v in self.rtt_round_medians_us],
            "msgs_per_s_rounds": [round(v) for v in self.rates],
            "send_msgs_per_s_median": _round(
                statistics.median(self.send_rates) if self.send_rates else None, 0
            ),
            "stream_missing": self.stream_missing,
            "receiver_port_stats": self.receiver_stats,
        }


def run_rtt(ping: Peer, n: int) -> dict[str, Any]:
    return ping.request(f"rtt {n} {RTT_TIMEOUT_S}", timeout=n * RTT_TIMEOUT_S + 30)


def run_stream(ping: Peer, pong: Peer, n: int) -> tuple[dict[str, Any], dict[str, Any]]:
    pong.request(f"arm {n}", timeout=10)
    sent = ping.request(f"stream {n}", timeout=STREAM_TIMEOUT_S + 30)
    got = pong.request(f"collect {STREAM_TIMEOUT_S}", timeout=STREAM_TIMEOUT_S + 30)
    return sent, got


def bench_transport() -> tuple[dict[str, Side], int, float]:
    started = time.monotonic()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(NetworkConfig(mode="router", listen=[endpoint], connect=[]))
    peers: dict[tuple[str, str], Peer] = {}
    sides = {impl: Side() for impl in IMPLS}
    rounds_done = 0

    def start(role: str, impl: str) -> None:
        peers[impl, role] = Peer(role, impl, endpoint)

    try:
        # Pongs first, so that the pings find their subscribers as soon as they come up.
        for impl in IMPLS:
            start("pong", impl)
        for impl in IMPLS:
            peers[impl, "pong"].expect(START_TIMEOUT_S)
        for impl in IMPLS:
            start("ping", impl)
        for impl in IMPLS:
            peers[impl, "ping"].expect(START_TIMEOUT_S)

        for impl in IMPLS:
            run_rtt(peers[impl, "ping"], RTT_WARMUP)
            run_stream(peers[impl, "ping"], peers[impl, "pong"], STREAM_WARMUP)

        for rnd in range(ROUNDS):
            if time.monotonic() - started > BUDGET_S:
                print(f"  time budget of {BUDGET_S:.0f} s spent: stopping after {rnd} rounds", flush=True)
                break
            order = IMPLS if rnd % 2 == 0 else IMPLS[::-1]
            # Round trips in short slices, the implementations taking turns and swapping order each slice:
            # whichever pair ran first after the streams was up to 25 % faster, an order effect that long
            # blocks turned into a two-humped distribution.
            round_ns: dict[str, list[int]] = {impl: [] for impl in IMPLS}
            for piece in range(RTT_SLICES):
                for impl in order if piece % 2 == 0 else order[::-1]:
                    run_rtt(peers[impl, "ping"], RTT_SLICE_WARMUP)
                    answer = run_rtt(peers[impl, "ping"], RTT_PER_ROUND // RTT_SLICES)
                    round_ns[impl].extend(answer["samples_ns"])
                    sides[impl].lost += answer["lost"]
            for impl, samples in round_ns.items():
                sides[impl].rtt_ns.extend(samples)
                if samples:
                    sides[impl].rtt_round_medians_us.append(statistics.median(samples) / 1000)
            for impl in order:
                sent, got = run_stream(peers[impl, "ping"], peers[impl, "pong"], STREAM_PER_ROUND)
                side = sides[impl]
                side.stream_missing += STREAM_PER_ROUND - got["count"]
                window_ns = got["last_ns"] - got["first_ns"]
                if got["count"] > 1 and window_ns > 0:
                    side.rates.append((got["count"] - 1) * 1e9 / window_ns)
                if sent["send_ns"] > 0:
                    side.send_rates.append(sent["sent"] * 1e9 / sent["send_ns"])
                side.receiver_stats = got.get("stats", {})
            rounds_done += 1
            tmw_rtt = sides["tmw"].rtt_round_medians_us[-1:]
            raw_rtt = sides["zenoh"].rtt_round_medians_us[-1:]
            tmw_rate = sides["tmw"].rates[-1:]
            raw_rate = sides["zenoh"].rates[-1:]
            print(
                f"  round {rnd + 1}/{ROUNDS}: rtt median tmw {_fmt(tmw_rtt)} us, zenoh {_fmt(raw_rtt)} us; "
                f"throughput tmw {_fmt(tmw_rate, 0)}/s, zenoh {_fmt(raw_rate, 0)}/s",
                flush=True,
            )
    finally:
        # Pings first: a pong outliving its ping is harmless, the reverse leaves a ping waiting on echoes.
        try:
            for key in sorted(peers, key=lambda k: k[1] != "ping"):
                peers[key].stop()
        finally:
            router.close()
    return sides, rounds_done, time.monotonic() - started


def _fmt(values: list[float], digits: int = 1) -> str:
    return f"{values[0]:.{digits}f}" if values else "-"


# ---------------------------------------------------------------------------------------------- report


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 4) if a is not None and b else None


def _verdict(ok: bool | None) -> str:
    if ok is None:
        return "no figure"
    return "target met" if ok else "target missed"


def _cell(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:,.{digits}f}"


def main() -> None:
    print(
        f"codec: {CODEC_BATCHES} x {CODEC_BATCH} encode+decode; transport: {ROUNDS} rounds x "
        f"{RTT_PER_ROUND} round trips and {STREAM_PER_ROUND} one-way messages per implementation",
        flush=True,
    )
    codec = bench_codec()
    sides, rounds_done, elapsed = bench_transport()
    tmw = sides["tmw"].summary()
    raw = sides["zenoh"].summary()
    buffered = sides["tmw-buffered"].summary()
    pure = sides["tmw-python"].summary()
    floor = sides["floor"].summary()
    # Round by round, each pair measured side by side: the spread of the ratio on this machine.
    rtt_rounds = zip(tmw["rtt_round_medians_us"], raw["rtt_round_medians_us"], strict=False)
    rtt_ratio_rounds = [round(a / b, 3) for a, b in rtt_rounds]
    throughput_ratio_rounds = [
        round(a / b, 3) for a, b in zip(tmw["msgs_per_s_rounds"], raw["msgs_per_s_rounds"], strict=False) if b
    ]
    rtt_ratio = _ratio(tmw["rtt_median_us"], raw["rtt_median_us"])
    p99_ratio = _ratio(tmw["rtt_p99_us"], raw["rtt_p99_us"])
    throughput_ratio = _ratio(tmw["msgs_per_s"], raw["msgs_per_s"])
    codec_us = codec["roundtrip_us"]
    met = {
        "rtt_ratio": None if rtt_ratio is None else rtt_ratio <= TARGET_RTT_RATIO,
        "throughput_ratio": None if throughput_ratio is None else throughput_ratio >= TARGET_THROUGHPUT_RATIO,
        "codec_roundtrip_us": codec_us <= TARGET_CODEC_US,
    }

    rows = [
        ("rtt median (us)", tmw["rtt_median_us"], raw["rtt_median_us"], rtt_ratio, 1,
         f"<= {TARGET_RTT_RATIO}", met["rtt_ratio"]),
        ("rtt p99 (us)", tmw["rtt_p99_us"], raw["rtt_p99_us"], p99_ratio, 1, "", None),
        ("one-way (msgs/s)", tmw["msgs_per_s"], raw["msgs_per_s"], throughput_ratio, 0,
         f">= {TARGET_THROUGHPUT_RATIO}", met["throughput_ratio"]),
    ]  # fmt: skip
    print()
    print(f"{'':22}{'tmw':>12}{'zenoh':>12}{'tmw/zenoh':>11}  target")
    for label, a, b, ratio, digits, target, ok in rows:
        verdict = f"{target:8} {_verdict(ok)}" if target else ""
        print(f"{label:22}{_cell(a, digits):>12}{_cell(b, digits):>12}{_cell(ratio, 2):>11}  {verdict}")
    print(
        f"{'codec enc+dec (us)':22}{_cell(codec_us, 1):>12}{'':12}{'':11}  "
        f"{'<= ' + str(TARGET_CODEC_US):8} {_verdict(met['codec_roundtrip_us'])}"
    )
    path = "compiled" if COMPILED is not None else "pure Python: tactile_mw._fast is not built"
    print(
        f"  codec parts (us, {path}): encode {codec['encode_us']:.2f}, decode {codec['decode_us']:.2f} "
        f"(a header seen before; a new one: parse {codec['decode_frame_us']:.1f} + validate "
        f"{codec['bind_us']:.1f}); pure Python: enc+dec {codec['python_roundtrip_us']:.1f} "
        f"(encode {codec['python_encode_us']:.1f}, decode {codec['python_decode_us']:.1f}); "
        f"construct {codec['construct_us']:.1f}; numpy tobytes+frombuffer "
        f"{codec['raw_numpy_roundtrip_us']:.2f}"
    )
    print(f"  codec enc+dec one at a time, 1 ms apart (us): {codec['roundtrip_spaced_1ms_us']:.1f}")
    others = {"tmw-buffered": buffered, "tmw-python": pure, "floor": floor}
    for name, other in others.items():
        rtt_x = _ratio(other["rtt_median_us"], raw["rtt_median_us"])
        rate_x = _ratio(other["msgs_per_s"], raw["msgs_per_s"])
        print(
            f"  {name}: rtt {_cell(other['rtt_median_us'])} us (x{_cell(rtt_x, 2)}), "
            f"{_cell(other['msgs_per_s'], 0)} msgs/s (x{_cell(rate_x, 2)})"
        )
    if rtt_ratio_rounds and throughput_ratio_rounds:
        print(
            f"  round by round: rtt ratio {min(rtt_ratio_rounds):.2f}-{max(rtt_ratio_rounds):.2f}, "
            f"throughput ratio {min(throughput_ratio_rounds):.2f}-{max(throughput_ratio_rounds):.2f}"
        )
    print(
        f"  frame {codec['frame_bytes']:.0f} bytes; {rounds_done} rounds in {elapsed:.1f} s; "
        f"lost round trips tmw {tmw['rtt_lost']}, zenoh {raw['rtt_lost']}; "
        f"stream messages missing tmw {tmw['stream_missing']}, zenoh {raw['stream_missing']}"
    )

    result = {
        "tmw": tmw,
        "zenoh": raw,
        "tmw_buffered": buffered,
        "tmw_python": pure,
        "floor": floor,
        "floor_rtt_ratio": _ratio(floor["rtt_median_us"], raw["rtt_median_us"]),
        "floor_throughput_ratio": _ratio(floor["msgs_per_s"], raw["msgs_per_s"]),
        "buffered_rtt_ratio": _ratio(buffered["rtt_median_us"], raw["rtt_median_us"]),
        "buffered_throughput_ratio": _ratio(buffered["msgs_per_s"], raw["msgs_per_s"]),
        "python_rtt_ratio": _ratio(pure["rtt_median_us"], raw["rtt_median_us"]),
        "python_throughput_ratio": _ratio(pure["msgs_per_s"], raw["msgs_per_s"]),
        "rtt_ratio": rtt_ratio,
        "rtt_p99_ratio": p99_ratio,
        "throughput_ratio": throughput_ratio,
        "rtt_ratio_rounds": rtt_ratio_rounds,
        "throughput_ratio_rounds": throughput_ratio_rounds,
        "codec_roundtrip_us": codec_us,
        "codec": codec,
        "targets": {
            "rtt_ratio_max": TARGET_RTT_RATIO,
            "throughput_ratio_min": TARGET_THROUGHPUT_RATIO,
            "codec_roundtrip_us_max": TARGET_CODEC_US,
            "met": met,
        },
        "config": {
            "rounds": rounds_done,
            "rounds_planned": ROUNDS,
            "rtt_per_round": RTT_PER_ROUND,
            "rtt_warmup": RTT_WARMUP,
            "rtt_slices": RTT_SLICES,
            "rtt_slice_warmup": RTT_SLICE_WARMUP,
            "stream_per_round": STREAM_PER_ROUND,
            "stream_warmup": STREAM_WARMUP,
            "rtt_qos": RTT_QOS.__dict__,
            "stream_qos": STREAM_QOS.__dict__,
            "stream_buffering": {"depth": STREAM_BUFFERING.depth, "block_s": STREAM_BUFFERING.block_s},
            "topology": "router in the benchmark process; ping and pong are client processes",
        },
        "env": {
            "when": datetime.now(UTC).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "eclipse_zenoh": version("eclipse-zenoh"),
            "numpy": np.__version__,
            "pydantic": version("pydantic"),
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
