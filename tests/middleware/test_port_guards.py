"""What a subscriber refuses besides damaged frames: duplicates, and samples put on another key expression.

Each test runs on both hot paths (compiled and pure Python), inline and buffered where it matters, and
the decisions, counts and logs must be the same.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import zenoh

from tactile_mw import messages
from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import COMMAND, SEEN_DEPTH, SEEN_SOURCES, Fifo, Publisher, SeenWindow, Subscriber
from tests.conftest import REPO, wait_until


def tick(i: int) -> Tick:
    return Tick(count=i, values=np.arange(2, dtype=np.float64) * i)


class Received:
    """A port under test and what reached its handler (inline) or its reader (buffered)."""

    def __init__(self, inline: bool, key: str = "ns/x/commands") -> None:
        self.inline = inline
        self.counts: list[int] = []
        self.port = Subscriber(
            None,
            key,
            "/x/commands",
            Tick,
            Fifo(64),
            callback=(lambda msg: self.counts.append(msg.count)) if inline else None,
            inline=inline,
        )

    def read_all(self) -> list[int]:
        if not self.inline:
            while (msg := self.port.try_read()) is not None:
                self.counts.append(msg.count)
        return self.counts


@pytest.fixture(params=["inline", "buffered"])
def received(request: pytest.FixtureRequest, hot_path: str) -> Iterator[Received]:
    port = Received(inline=request.param == "inline")
    try:
        yield port
    finally:
        port.port.close()


def sink_publisher(frames: list[bytes]) -> Publisher[Tick]:
    return Publisher(None, "ns/x/commands", "/x/commands", Tick, COMMAND, sink=frames.append)


def published(n: int, first: int = 0) -> tuple[Publisher[Tick], list[bytes]]:
    """A publisher of its own, and the frames of ticks ``first`` .. ``first + n - 1`` it sent."""
    frames: list[bytes] = []
    pub = sink_publisher(frames)
    for i in range(first, first + n):
        pub.publish(tick(i))
    return pub, frames


# ------------------------------------------------------------------------------------------ duplicates


@pytest.fixture(params=["compiled", "python"])
def window(request: pytest.FixtureRequest) -> Any:
    if request.param == "compiled":
        if messages.COMPILED is None:
            pytest.skip("tactile_mw._fast is not built")
        return messages.COMPILED.SeenWindow()
    return SeenWindow()


def frame_of(seq: int, source: int) -> bytes:
    return encode(tick(seq), seq=seq, stamp=1.0, source=source)


def test_a_window_refuses_what_it_delivered_and_what_is_too_old_to_tell(window: Any) -> None:
    assert window.admit(frame_of(5, 11)) is None
    assert (
        window.peek(frame_of(5, 11))
        == window.admit(frame_of(5, 11))
        == ("seq 5 of publisher 000000000000000b was delivered before")
    )
    # Out of order within the window: each seq once.
    assert [window.admit(frame_of(seq, 11)) for seq in (7, 6, 4)] == [None, None, None]
    assert window.admit(frame_of(6, 11)) is not None
    assert window.admit(frame_of(7 + SEEN_DEPTH, 11)) is None
    assert window.admit(frame_of(8, 11)) is None  # 63 behind: still within the window
    assert (
        window.admit(frame_of(7, 11))
        == f"seq 7 of publisher 000000000000000b is 64 or more behind its newest, {7 + SEEN_DEPTH}"
    )
    # A restarted publisher has another id: its seq 1 is new.
    assert window.admit(frame_of(1, 12)) is None
    # Source 0 names no publisher (a frame encoded outside a port): never checked.
    assert [window.admit(frame_of(1, 0)) for _ in range(3)] == [None, None, None]
    # peek remembers nothing.
    assert window.peek(frame_of(1, 13)) is None and window.admit(frame_of(1, 13)) is None


def test_a_window_keeps_the_publishers_that_delivered_most_recently(window: Any) -> None:
    assert window.admit(frame_of(1, 1)) is None
    for source in range(2, SEEN_SOURCES + 1):
        assert window.admit(frame_of(1, source)) is None
    assert window.admit(frame_of(2, 1)) is None  # publisher 1 delivers again: now the most recent
    assert window.admit(frame_of(1, 1000)) is None  # a new one takes publisher 2's place
    assert window.admit(frame_of(1, 1)) is not None and window.admit(frame_of(1, 3)) is not None
    assert window.admit(frame_of(1, 2)) is None  # forgotten: the bound of what a window can tell


def test_a_port_delivers_each_frame_of_a_publisher_once(
    received: Received, caplog: pytest.LogCaptureFixture
) -> None:
    _, frames = published(3)
    with caplog.at_level(logging.WARNING, logger="tactile_mw.ports"):
        for frame in [frames[0], frames[0], frames[2], frames[1], frames[2], frames[0]]:
            received.port.inject(frame)
    assert received.read_all() == [0, 2, 1]
    assert received.port.stats.rejected == {"duplicate": 3}
    assert received.port.stats.received == 6 and received.port.stats.delivered == 3
    assert caplog.text.count("rejected a sample (duplicate") == 1


def test_a_restarted_publisher_is_heard_from_its_first_frame(received: Received) -> None:
    _, before = published(3)
    _, after = published(3, first=10)  # seq 1, 2, 3 again, from another publisher id
    for frame in before + after:
        received.port.inject(frame)
    assert received.read_all() == [0, 1, 2, 10, 11, 12]
    assert not received.port.stats.rejected


def test_frames_encoded_outside_a_port_are_never_taken_for_duplicates(received: Received) -> None:
    frame = encode(tick(4))  # source 0: tactile_mw.testing, tmw play and tests inject such frames
    for _ in range(3):
        received.port.inject(frame)
    assert received.read_all() == [4, 4, 4]


def test_a_broken_frame_cannot_shut_a_publisher_out(received: Received) -> None:
    frames: list[bytes] = []
    pub = sink_publisher(frames)
    pub.publish(tick(0))
    # Its source and a seq far ahead, but padded: refused for that, and the window does not move.
    ahead = encode(tick(9), seq=10_000, stamp=1.0, source=pub.source) + b"pad"
    received.port.inject(ahead)
    pub.publish(tick(1))
    for frame in frames:
        received.port.inject(frame)
    assert received.read_all() == [0, 1]
    assert received.port.stats.rejected == {"trailing-bytes": 1}


# ------------------------------------------------------------------------------------------ exact keys


class Sample:
    """What Zenoh hands a subscriber's callback, as far as a port reads it."""

    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self.payload = type("Payload", (), {"to_bytes": staticmethod(lambda: data)})()


def test_a_port_takes_samples_put_on_its_own_key_only(
    received: Received, caplog: pytest.LogCaptureFixture
) -> None:
    pub, frames = published(7)
    deliver = received.port._sample_handler  # what Zenoh calls for each sample
    keys = ["ns/x/*", "ns/**", "**", "ns/x/$*", "ns/x/comm$*", "ns/x/other", "ns/x/commands"]
    with caplog.at_level(logging.WARNING, logger="tactile_mw.ports"):
        for key, frame in zip(keys, frames, strict=True):
            deliver(Sample(key, frame))
    assert received.read_all() == [6]
    assert received.port.stats.rejected == {"wildcard-key": 5, "foreign-key": 1}
    assert received.port.stats.received == 7 and received.port.stats.delivered == 1
    assert caplog.text.count("wildcard-key: put on key expression 'ns/x/*'") == 1
    assert caplog.text.count("rejected a sample (wildcard-key") == 1
    # In memory (tests, tactile_mw.testing) there is no key: inject() takes a frame as the port's own.
    pub.publish(tick(7))
    received.port.inject(frames[-1])
    assert received.read_all() == [6, 7]


# ------------------------------------------------------------------------------------- across processes


class Peer:
    """A ``tests.middleware._guard_peer`` process, ended by its PID."""

    def __init__(self, network: NetworkConfig, *args: str) -> None:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.middleware._guard_peer",
                args[0],
                network.connect[0],
                network.namespace,
                *args[1:],
            ],
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    def wait_sent(self, timeout: float = 60.0) -> None:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # the peer's own waits are bounded: this returns
        if line.strip() != "sent":
            self.end()
            raise AssertionError(
                f"peer did not send: {line!r} {self.proc.stderr.read() if self.proc.stderr else ''}"
            )

    def end(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.communicate(input="\n", timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate(timeout=5)


@pytest.mark.parametrize("inline", [True, False], ids=["inline", "buffered"])
def test_puts_on_wildcard_key_expressions_are_refused_across_processes(
    network: NetworkConfig, hot_path: str, inline: bool
) -> None:
    ns = network.namespace
    with Node("listener", network) as node:
        got: list[int] = []
        port = node.subscriber(
            "/x/commands", Tick, Fifo(16), callback=(lambda msg: got.append(msg.count)), inline=inline
        )
        peer = Peer(network, "keys", f"{ns}/x/*", f"{ns}/**", "**", f"{ns}/x/commands")
        try:
            peer.wait_sent()
            assert wait_until(lambda: port.stats.received == 4 and got, 20.0), port.stats
        finally:
            peer.end()
        assert got == [3]  # only the put on the port's own key
        assert port.stats.rejected == {"wildcard-key": 3} and port.stats.delivered == 1


def test_a_replayed_frame_is_refused_and_a_restarted_publisher_is_heard(
    network: NetworkConfig, hot_path: str
) -> None:
    with Node("listener", network) as node:
        port = node.subscriber("/x/ticks", Tick, Fifo(64))
        captured: list[bytes] = []
        raw = zenoh.open(network.to_zenoh())
        try:
            spy = raw.declare_subscriber(
                node.key("/x/ticks"), lambda s: captured.append(s.payload.to_bytes())
            )
            for run in range(2):  # the same module twice: a restart, seq from 1 again
                peer = Peer(network, "publish", "/x/ticks", "3")
                try:
                    peer.wait_sent()
                    assert wait_until(lambda run=run: port.stats.received == 3 * (run + 1), 20.0), port.stats
                finally:
                    peer.end()
            counts = [port.read(timeout=5.0).count for _ in range(6)]
            assert counts == [0, 1, 2, 0, 1, 2] and not port.stats.rejected
            assert wait_until(lambda: len(captured) == 6, 10.0)
            replay = raw.declare_publisher(node.key("/x/ticks"), **COMMAND.publisher_options())
            assert wait_until(lambda: bool(replay.matching_status.matching), 10.0)
            replay.put(captured[1])  # a captured frame, put again verbatim
            assert wait_until(lambda: port.stats.received == 7, 20.0), port.stats
            spy.undeclare()
        finally:
            raw.close()
        assert port.pending() == 0
        assert port.stats.rejected == {"duplicate": 1} and port.stats.delivered == 6
