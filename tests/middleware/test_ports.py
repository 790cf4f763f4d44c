"""Ports and RPC between two nodes (two sessions) through a loopback router."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zenoh

from tactile_mw.errors import PortError, ReadTimeout, RpcNoServer, RpcRemoteError, RpcTimeout
from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.module import Command, CommandReply
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import COMMAND, Fifo, Latest
from tests.conftest import wait_until


def tick(i: int) -> Tick:
    return Tick(count=i, values=np.arange(3, dtype=np.float64) * i)


@pytest.fixture
def pair(network: NetworkConfig, hot_path: str):  # type: ignore[no-untyped-def]
    # Every test of ports between two nodes runs on both hot paths, compiled and pure Python.
    with Node("alpha", network) as a, Node("beta", network) as b:
        yield a, b


def connected(pub, sub=None) -> None:  # type: ignore[no-untyped-def]
    assert wait_until(lambda: pub.has_subscribers, 5.0), "subscriber never matched"


def test_publish_subscribe_typed(pair) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    sub = b.subscriber("/alpha/ticks", Tick, Fifo(16))
    pub = a.publisher("/alpha/ticks", Tick)
    connected(pub)
    for i in range(5):
        pub.publish(tick(i))
    got = [sub.read(timeout=5.0) for _ in range(5)]
    assert [m.count for m in got] == [0, 1, 2, 3, 4]
    assert [m.seq for m in got] == [1, 2, 3, 4, 5]
    assert all(m.stamp > 0 for m in got)
    assert np.array_equal(got[3].values, [0.0, 3.0, 6.0])


def test_publishing_the_wrong_type_raises_at_once(pair) -> None:  # type: ignore[no-untyped-def]
    a, _ = pair
    pub = a.publisher("/alpha/ticks", Tick)
    with pytest.raises(PortError, match="carries tmw.Tick"):
        pub.publish(Command(command="help"))  # type: ignore[arg-type]


def test_latest_keeps_only_the_newest(pair) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    sub = b.subscriber("/alpha/ticks", Tick, Latest(1))
    pub = a.publisher("/alpha/ticks", Tick, COMMAND)
    connected(pub)
    for i in range(20):
        pub.publish(tick(i))
    assert wait_until(lambda: sub.stats.received == 20, 5.0)
    assert sub.read(timeout=1.0).count == 19
    assert sub.stats.dropped == 19
    with pytest.raises(ReadTimeout):
        sub.read(timeout=0.05)


def test_fifo_keeps_order_and_everything_within_its_depth(pair) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    sub = b.subscriber("/alpha/cmds", Tick, Fifo(100))
    pub = a.publisher("/alpha/cmds", Tick, COMMAND)
    connected(pub)
    for i in range(100):
        pub.publish(tick(i))
    counts = [sub.read(timeout=5.0).count for _ in range(100)]
    assert counts == list(range(100)) and sub.stats.dropped == 0


def test_callbacks_run_off_zenoh_threads_and_a_slow_one_does_not_stall_others(pair) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    threads: set[str] = set()
    slow_seen: list[int] = []
    release = threading.Event()

    def slow(msg: Tick) -> None:
        threads.add(threading.current_thread().name)
        slow_seen.append(msg.count)
        release.wait(5.0)

    b.subscriber("/alpha/slow", Tick, Latest(1), callback=slow)
    fast = b.subscriber("/alpha/fast", Tick, Fifo(64))
    slow_pub = a.publisher("/alpha/slow", Tick)
    fast_pub = a.publisher("/alpha/fast", Tick)
    connected(slow_pub)
    connected(fast_pub)
    slow_pub.publish(tick(1))
    assert wait_until(lambda: slow_seen == [1], 5.0)
    for i in range(50):  # the slow callback is still blocked
        fast_pub.publish(tick(i))
    assert [fast.read(timeout=5.0).count for _ in range(50)] == list(range(50))
    release.set()
    assert threads == {"tmw-sub/alpha/slow"}


def test_a_full_fifo_waiting_for_room_holds_up_no_other_port(pair) -> None:  # type: ignore[no-untyped-def]
    # Samples that find a Fifo full wait for room without holding up Zenoh's receiving thread: the node's
    # other ports keep receiving meanwhile, and the waiting samples come in order once there is room.
    a, b = pair
    full = b.subscriber("/alpha/cmds", Tick, Fifo(depth=2, block_s=5.0))
    other = b.subscriber("/alpha/ticks", Tick, Latest(1))
    cmds = a.publisher("/alpha/cmds", Tick, COMMAND)
    ticks = a.publisher("/alpha/ticks", Tick)
    connected(cmds)
    connected(ticks)
    for i in range(4):  # two fill the Fifo, two wait for room
        cmds.publish(tick(i))
    assert wait_until(lambda: full.stats.received >= 3, 5.0)
    started = time.monotonic()
    ticks.publish(tick(7))
    assert other.read(timeout=2.5).count == 7
    assert time.monotonic() - started < 2.5
    assert [full.read(timeout=10.0).count for _ in range(4)] == [0, 1, 2, 3]  # room came in time for all
    assert full.stats.dropped == 0


def test_inline_callbacks_run_on_zenoh_threads_in_order_and_survive_bad_input(pair, network) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    seen: list[int] = []
    threads: set[str] = set()
    done = threading.Event()

    def on_tick(msg: Tick) -> None:
        threads.add(threading.current_thread().name)
        if msg.count == 3:
            raise RuntimeError("a handler bug")
        seen.append(msg.count)
        if msg.count == 9:
            done.set()

    sub = b.subscriber("/alpha/ticks", Tick, Fifo(4), callback=on_tick, inline=True)
    pub = a.publisher("/alpha/ticks", Tick, COMMAND)
    connected(pub)
    raw = zenoh.open(network.to_zenoh())
    try:
        garbage = raw.declare_publisher(b.key("/alpha/ticks"))
        assert wait_until(lambda: bool(garbage.matching_status.matching), 5.0)
        for i in range(10):
            pub.publish(tick(i))
            if i == 5:
                garbage.put(b"not a frame at all")
        assert done.wait(5.0)
    finally:
        raw.close()
    assert seen == [0, 1, 2, 4, 5, 6, 7, 8, 9]
    assert sub.stats.rejected == {"not-a-frame": 1} and sub.stats.delivered == 10
    assert not any(name.startswith("tmw-sub") or name == "MainThread" for name in threads)
    assert sub.pending() == 0  # nothing was buffered


def test_inline_needs_a_callback(pair) -> None:  # type: ignore[no-untyped-def]
    _, b = pair
    with pytest.raises(PortError, match="callback"):
        b.subscriber("/alpha/ticks", Tick, inline=True)


def test_malformed_samples_from_a_raw_publisher_are_counted_and_skipped(pair, network) -> None:  # type: ignore[no-untyped-def]
    _, b = pair
    sub = b.subscriber("/alpha/ticks", Tick, Fifo(16))
    key = b.key("/alpha/ticks")
    raw = zenoh.open(network.to_zenoh())
    try:
        pub = raw.declare_publisher(key)
        assert wait_until(lambda: bool(pub.matching_status.matching), 5.0)
        pub.put(b"not a frame at all")
        pub.put(encode(Command(command="x")))
        pub.put(encode(tick(7))[:-4])
        pub.put(encode(tick(8)))
        assert sub.read(timeout=5.0).count == 8
    finally:
        raw.close()
    assert sub.stats.rejected == {"not-a-frame": 1, "wrong-schema": 1, "truncated": 1}
    assert sub.stats.delivered == 1


def test_rpc_round_trip_remote_error_no_server_and_timeout(pair) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    release = threading.Event()

    def handle(req: Command) -> CommandReply:
        if req.command == "fail":
            raise PortError("asked to fail")
        if req.command == "hang":
            release.wait(5.0)
        return CommandReply(ok=True, text=" ".join(req.args).upper())

    a.rpc_server("/alpha/rpc", Command, CommandReply, handle)
    client = b.rpc_client("/alpha/rpc", Command, CommandReply, timeout=3.0)
    assert wait_until(lambda: _answers(client), 5.0)
    assert client.call(Command(command="echo", args=["a", "b"])).text == "A B"
    with pytest.raises(RpcRemoteError, match="asked to fail"):
        client.call(Command(command="fail"))
    with pytest.raises(RpcTimeout, match="did not answer"):
        client.call(Command(command="hang"), timeout=0.5)
    release.set()
    nobody = b.rpc_client("/nobody/rpc", Command, CommandReply, timeout=3.0)
    started = time.monotonic()
    with pytest.raises(RpcNoServer, match="nobody serves /nobody/rpc"):
        nobody.call(Command(command="help"))
    assert time.monotonic() - started < 2.5, "'nobody' should not wait for the whole timeout"


def _answers(client) -> bool:  # type: ignore[no-untyped-def]
    try:
        client.call(Command(command="ping"), timeout=0.5)
    except (RpcNoServer, RpcTimeout):
        return False
    return True


def test_a_second_node_with_the_same_name_is_refused(network) -> None:  # type: ignore[no-untyped-def]
    from tactile_mw.errors import ModuleError

    with Node("same", network), pytest.raises(ModuleError, match="already running"):
        Node("same", network)


def test_a_closed_port_refuses_to_publish(pair) -> None:  # type: ignore[no-untyped-def]
    a, _ = pair
    pub = a.publisher("/alpha/ticks", Tick)
    pub.close()
    with pytest.raises(PortError, match="closed"):
        pub.publish(tick(1))
