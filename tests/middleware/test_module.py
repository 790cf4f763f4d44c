"""The module runtime in-process: handlers on one thread, errors counted, built-in RPC."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest

from tactile_mw.errors import ConfigError, ModuleError, RpcNoServer
from tactile_mw.examples import Tick
from tactile_mw.module import (
    Client,
    Command,
    CommandReply,
    Input,
    Module,
    ModuleConfig,
    Output,
    Service,
    build_module,
)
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
    default_connections = {"ticks": "src/ticks"}
    ticks = Input(Tick, buffering=Fifo(64), handler="on_tick")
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
        default_connections = {"ticks": "x/ticks"}
        ticks = Input(Tick, handler="nope")

    with pytest.raises(ModuleError, match="input ticks names no method nope"):
        build_module(Broken).run(network)


def test_only_module_classes_can_be_built() -> None:
    with pytest.raises(ConfigError, match="not a Module subclass"):
        build_module("tactile_mw.examples:Tick")


# -- connections: what a module reads is given from outside ---------------------------------------------
class Reader(Module[ModuleConfig]):
    """Reads ticks from whatever it is connected to, and can ask a peer over RPC."""

    default_name = "reader"
    default_connections = {"ticks": "ticker/ticks"}
    ticks = Input(Tick, buffering=Fifo(64), handler="on_tick")
    other = Input(Tick, handler="on_tick")
    peer = Client(Command, CommandReply, timeout=1.0)
    echo = Service(Command, CommandReply, handler="on_echo")

    def on_start(self) -> None:
        self.counts: list[int] = []

    def on_tick(self, tick: Tick) -> None:
        self.counts.append(tick.count)

    def on_echo(self, request: Command) -> CommandReply:
        return CommandReply(ok=True, text=" ".join(request.args))


def test_an_input_connected_by_nothing_fails_naming_the_setting() -> None:
    with pytest.raises(ConfigError, match=r"reader: input other is not connected: set inputs.other"):
        build_module(Reader, {"clients": {"peer": None}})


def test_a_connection_to_an_unknown_input_names_the_close_ones() -> None:
    with pytest.raises(
        ConfigError, match=r"reader.inputs.tiks: Reader has no such input; did you mean 'ticks'"
    ):
        build_module(Reader, {"inputs": {"tiks": "a/b", "other": None}, "clients": {"peer": None}})
    with pytest.raises(ConfigError, match=r"reader.clients.peer: 'x' is not a connection"):
        build_module(Reader, {"inputs": {"other": None}, "clients": {"peer": "x"}})


def test_an_output_may_not_publish_into_another_module() -> None:
    with pytest.raises(ModuleError, match="publishes under its own name only"):
        Output(Tick, "/motor_command/commands")


def test_connections_from_the_config_override_the_defaults(network: NetworkConfig) -> None:
    """ticks reads /left/ticks as configured (not its default /ticker/ticks); other is left open; the
    client calls the peer it is connected to; the service answers under the module's configured name."""
    module = build_module(
        Reader,
        {
            "name": "reader2",
            "inputs": {"ticks": "left/ticks", "other": None},
            "clients": {"peer": "reader2/rpc"},
        },
    )
    runner = threading.Thread(target=module.run, args=(network,))
    with Node("driver", network) as node:
        left = node.publisher("/left/ticks", Tick)
        default = node.publisher("/ticker/ticks", Tick)
        runner.start()
        try:
            assert wait_until(lambda: left.has_subscribers, 10.0)
            assert not default.has_subscribers
            for i in (1, 2, 3):
                left.publish(Tick(count=i, values=np.zeros(1)))
                default.publish(Tick(count=100 + i, values=np.zeros(1)))
            assert wait_until(lambda: len(module.counts) >= 3, 10.0)
            echo = node.rpc_client("/reader2/echo", Command, CommandReply)
            assert echo.call(Command(command="echo", args=["a", "b"])).text == "a b"
            described = node.rpc_client("/reader2/rpc", Command, CommandReply).call(
                Command(command="describe")
            )
            ports = {p["attr"]: p["port"] for p in described.data["ports"]}
            assert ports == {"ticks": "/left/ticks", "other": None}
            assert module.peer.call(Command(command="status")).data["name"] == "reader2"
            with pytest.raises(ModuleError, match="input 'other' is not connected"):
                module.other.try_read()
        finally:
            module.request_stop("test over")
            runner.join(timeout=10)
    assert module.counts[:3] == [1, 2, 3] and all(c < 100 for c in module.counts)


def test_an_unconnected_client_answers_like_a_missing_peer(network: NetworkConfig) -> None:
    module = build_module(Reader, {"inputs": {"other": None}, "clients": {"peer": None}})
    runner = threading.Thread(target=module.run, args=(network,))
    runner.start()
    try:
        assert wait_until(lambda: module.lifecycle == "running", 10.0)
        with pytest.raises(RpcNoServer, match="reader: client peer is not connected"):
            module.peer.call(Command(command="status"))
    finally:
        module.request_stop("test over")
        runner.join(timeout=10)
