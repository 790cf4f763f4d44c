"""The module runtime in-process: handlers on one thread, errors counted, built-in RPC."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest

from tactile_mw.errors import ConfigError, ModuleError
from tactile_mw.examples import Tick
from tactile_mw.module import Command, CommandReply, Input, Module, ModuleConfig, Output, build_module
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo
from tests.conftest import wait_until


class FragileConfig(ModuleConfig):
    period_s: float | None = 0.01


class Fragile(Module[FragileConfig]):
    """Fails on odd counts; doubles even ones."""

    config_model = FragileConfig
    default_name = "fragile"
    ticks = Input(Tick, "/src/ticks", buffering=Fifo(64), handler="on_tick")
    doubled = Output(Tick, "doubled")

    def on_start(self) -> None:
        self.threads: set[int] = set()
        self.seen: list[int] = []

    def on_tick(self, tick: Tick) -> None:
        self.threads.add(threading.get_ident())
        if tick.count % 2:
            raise ValueError(f"odd {tick.count}")
        self.seen.append(tick.count)
        self.doubled.publish(Tick(count=tick.count * 2, values=tick.values))

    def update(self) -> None:
        self.threads.add(threading.get_ident())

    def status(self) -> dict[str, Any]:
        return {"seen": list(self.seen)}


def test_handler_errors_are_counted_and_the_module_keeps_running(network: NetworkConfig) -> None:
    module = build_module(Fragile, {})
    runner = threading.Thread(target=module.run, args=(network,))
    with Node("driver", network) as node:
        pub = node.publisher("/src/ticks", Tick)
        out = node.subscriber("/fragile/doubled", Tick, Fifo(64))
        runner.start()
        try:
            assert wait_until(lambda: pub.has_subscribers, 10.0)
            for i in range(6):
                pub.publish(Tick(count=i, values=np.zeros(1)))
            assert [out.read(timeout=5.0).count for _ in range(3)] == [0, 4, 8]
            client = node.rpc_client("/fragile/rpc", Command, CommandReply)
            report = client.call(Command(command="status")).data
            assert report["handler_errors"] == 3 and report["seen"] == [0, 2, 4]
            assert report["updates"] > 0
            assert module.threads == {runner.ident}, "handlers and update share the module's thread"
            helped = client.call(Command(command="help"))
            assert "status" in helped.text and "quit" in helped.text
        finally:
            module.request_stop("test over")
            runner.join(timeout=10)
    assert not runner.is_alive() and module.lifecycle == "stopped"


def test_an_input_naming_a_missing_handler_fails_clearly(network: NetworkConfig) -> None:
    class Broken(Module[ModuleConfig]):
        default_name = "broken"
        ticks = Input(Tick, "/x/ticks", handler="nope")

    with pytest.raises(ModuleError, match="input ticks names no method nope"):
        build_module(Broken).run(network)


def test_only_module_classes_can_be_built() -> None:
    with pytest.raises(ConfigError, match="not a Module subclass"):
        build_module("tactile_mw.examples:Tick")
