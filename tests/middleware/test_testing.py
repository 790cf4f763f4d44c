"""The in-memory harness behaves like the runtime: codec, rejections, handlers, RPC, wiring by name."""

from __future__ import annotations

import numpy as np
import pytest

from tactile_mw.errors import ModuleError
from tactile_mw.examples import Relay, RelayConfig, Tick, Ticker, TickerConfig
from tactile_mw.messages import encode
from tactile_mw.testing import MockBus, MockNode, MockRuntime


def test_feed_runs_the_handler_and_records_outputs() -> None:
    runtime = MockRuntime(Relay(RelayConfig(gain=3.0)))
    runtime.feed("ticks_in", Tick(count=2, values=np.array([1.0, 2.0])))
    (out,) = runtime.outputs("ticks_out")
    assert out.count == 2 and out.values.tolist() == [3.0, 6.0]
    assert runtime.command("set", "gain", "0.5").ok
    runtime.feed("ticks_in", Tick(count=3, values=np.array([4.0])))
    assert runtime.outputs("ticks_out")[-1].values.tolist() == [2.0]


def test_bad_frames_are_rejected_as_on_the_network() -> None:
    runtime = MockRuntime(Relay(RelayConfig()))
    runtime.feed_raw("ticks_in", b"definitely not a frame")
    runtime.feed_raw("ticks_in", encode(Tick(count=1, values=[1.0]))[:-2])
    status = runtime.command("status").data
    assert status["ports"]["ticks_in"]["rejected"] == {"not-a-frame": 1, "truncated": 1}
    assert runtime.outputs("ticks_out") == []


def test_runtimes_on_one_bus_are_wired_by_port_name() -> None:
    bus = MockBus()
    ticker = MockRuntime(Ticker(TickerConfig(limit=2)), bus)
    relay = MockRuntime(Relay(RelayConfig(gain=10.0)), bus)
    ticker.tick(2)
    assert [t.values.tolist() for t in relay.outputs("ticks_out")] == [[10.0, 20.0, 30.0], [20.0, 30.0, 40.0]]
    assert ticker.stop_requested


def test_the_harness_drives_the_modules_own_lifecycle_and_stop_closes_its_ports() -> None:
    bus = MockBus()
    relay = MockRuntime(Relay(RelayConfig()), bus)
    assert relay.module.lifecycle == "running"
    assert bus.subscribers["/ticker/ticks"] and "/relay/rpc" in bus.rpc
    with pytest.raises(ModuleError, match="a module starts once"):
        relay.module.start_runtime(MockNode("again", bus))
    relay.stop()
    assert relay.module.lifecycle == "stopped"
    assert bus.subscribers["/ticker/ticks"] == [] and "/relay/rpc" not in bus.rpc
    bus.deliver("/ticker/ticks", encode(Tick(count=1, values=[1.0])))
    assert relay.outputs("ticks_out") == [], "a stopped module hears nothing more"
