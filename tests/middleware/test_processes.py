"""Modules and tools as real processes on loopback: data, RPC, discovery, signals, bad input."""

from __future__ import annotations

import json
import signal
import struct
import time

import zenoh

from tactile_mw.discovery import NodeWatcher, list_alive
from tactile_mw.examples import Tick
from tactile_mw.messages import MAGIC, encode
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo
from tests.conftest import Processes, wait_until


def start(processes: Processes, module: str, *args: str, wait_alive: NodeWatcher, name: str | None = None):  # type: ignore[no-untyped-def]
    proc = processes.tmw("run", module, *args)
    expected = name or module
    if not wait_alive.wait_for(lambda alive: expected in alive, timeout=20.0):
        proc.kill()
        _out, err = proc.communicate(timeout=5)
        raise AssertionError(f"{module} never became alive:\n{err}")
    return proc


def test_ticks_cross_processes_and_reach_a_relay_and_echo(
    processes: Processes, network: NetworkConfig
) -> None:
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        relayed = node.subscriber("/relay/ticks", Tick, Fifo(64))
        start(processes, "relay", "--set", "gain=10", wait_alive=watcher)
        start(processes, "ticker", "--set", "period_s=0.02", wait_alive=watcher)
        first = relayed.read(timeout=10.0)
        second = relayed.read(timeout=10.0)
        assert second.count == first.count + 1
        assert second.values.tolist() == [10.0 * (second.count + i) for i in range(3)]
        echo = processes.run_tool("echo", "/ticker/ticks", "--count", "2", "--json", "--timeout", "10")
        assert echo.returncode == 0, echo.stderr
        lines = [json.loads(line) for line in echo.stdout.splitlines()]
        assert len(lines) == 2 and lines[0]["schema"] == "tmw.Tick" and len(lines[0]["values"]) == 3
        assert lines[1]["count"] == lines[0]["count"] + 1
        watcher.close()


def test_module_answers_rpc_and_changes_parameters_at_run_time(
    processes: Processes, network: NetworkConfig
) -> None:
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        start(processes, "relay", wait_alive=watcher)
        status = processes.run_tool("rpc", "relay", "status", "--json")
        assert status.returncode == 0, status.stderr
        report = json.loads(status.stdout)["data"]
        assert report["state"] == "running" and report["ports"]["ticks_in"]["port"] == "/ticker/ticks"
        changed = processes.run_tool("rpc", "relay", "set", "gain", "2.5")
        assert changed.returncode == 0 and "gain = 2.5" in changed.stdout
        got = processes.run_tool("rpc", "relay", "get", "gain", "--json")
        assert json.loads(got.stdout)["data"] == {"gain": 2.5}
        refused = processes.run_tool("rpc", "relay", "set", "name", "other")
        assert refused.returncode == 1 and "cannot change at run time" in refused.stderr
        unknown = processes.run_tool("rpc", "relay", "dance")
        assert unknown.returncode == 1 and "unknown command" in unknown.stderr
        watcher.close()


def test_bad_samples_sent_to_a_module_are_counted_and_it_keeps_working(
    processes: Processes, network: NetworkConfig
) -> None:
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        start(processes, "relay", wait_alive=watcher)
        relayed = node.subscriber("/relay/ticks", Tick, Fifo(8))
        raw = zenoh.open(network.to_zenoh())
        try:
            pub = raw.declare_publisher(node.key("/ticker/ticks"))
            assert wait_until(lambda: bool(pub.matching_status.matching), 10.0)
            for bad in (
                b"not a frame at all",
                encode(Tick(count=1, values=[1.0]))[:-3],
                MAGIC + struct.pack("<IQdQ", 5, 1, 1.0, 0) + b"{nope",
            ):
                pub.put(bad)
            pub.put(encode(Tick(count=5, values=[1.0, 2.0])))
            assert relayed.read(timeout=10.0).count == 5
        finally:
            raw.close()
        status = json.loads(processes.run_tool("rpc", "relay", "status", "--json").stdout)["data"]
        assert status["ports"]["ticks_in"]["rejected"] == {"not-a-frame": 1, "truncated": 1, "bad-header": 1}
        assert status["rejected_total"] == 3 and status["state"] == "running"
        watcher.close()


def test_discovery_sees_modules_come_and_go_even_after_kill_9(
    processes: Processes, network: NetworkConfig
) -> None:
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        ticker = start(processes, "ticker", wait_alive=watcher)
        relay = start(processes, "relay", "--name", "relay2", name="relay2", wait_alive=watcher)
        listing = processes.run_tool("list", "--json")
        assert listing.returncode == 0, listing.stderr
        alive = json.loads(listing.stdout)
        assert set(alive) == {"ticker", "relay2", "observer"}
        assert {"direction": "out", "port": "/relay2/ticks", "schema": "tmw.Tick/1"} in alive["relay2"]
        ticker.send_signal(signal.SIGKILL)
        assert watcher.wait_for(lambda names: "ticker" not in names, timeout=10.0)
        assert "ticker" not in list_alive(node.session, network.namespace)
        relay.send_signal(signal.SIGTERM)
        assert relay.wait(timeout=5) == 0
        assert watcher.wait_for(lambda names: "relay2" not in names, timeout=10.0)
        watcher.close()


def test_sigint_stops_a_module_within_two_seconds(processes: Processes, network: NetworkConfig) -> None:
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        relay = start(processes, "relay", wait_alive=watcher)
        ticker = start(processes, "ticker", wait_alive=watcher)
        for proc in (relay, ticker):
            sent = time.monotonic()
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=10)
            assert code == 0
            assert time.monotonic() - sent < 2.0
        _, err = relay.communicate(timeout=5)
        assert "stopped: signal SIGINT" in err
        watcher.close()


def test_a_module_that_finishes_exits_with_its_code(processes: Processes) -> None:
    proc = processes.tmw("run", "ticker", "--set", "limit=3", "--set", "period_s=0.01")
    assert proc.wait(timeout=30) == 0
    _, err = proc.communicate(timeout=5)
    assert "published 3 ticks" in err


def test_quit_over_rpc_stops_the_module(processes: Processes, network: NetworkConfig) -> None:
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        proc = start(processes, "ticker", wait_alive=watcher)
        assert processes.run_tool("rpc", "ticker", "quit").returncode == 0
        assert proc.wait(timeout=10) == 0
        watcher.close()


def test_pub_tool_sends_a_typed_message_from_json(processes: Processes, network: NetworkConfig) -> None:
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        start(processes, "relay", "--set", "gain=2", wait_alive=watcher)
        relayed = node.subscriber("/relay/ticks", Tick, Fifo(8))
        sent = processes.run_tool("pub", "/ticker/ticks", "--json", '{"count": 4, "values": [1.5]}')
        assert sent.returncode == 0, sent.stderr
        got = relayed.read(timeout=10.0)
        assert got.count == 4 and got.values.tolist() == [3.0]
        bad = processes.run_tool("pub", "/ticker/ticks", "--json", '{"count": "four", "values": [1]}')
        assert bad.returncode == 1 and "count" in bad.stderr
        watcher.close()


def test_router_listens_where_its_profile_says(processes: Processes, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from tests.conftest import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    profile = tmp_path / "router.yaml"
    profile.write_text(f"mode: router\nlisten: [{endpoint}]\n")
    router = processes.tmw("router", "--network", str(profile))
    assert wait_until(lambda: processes.run_tool("list", "--connect", endpoint).returncode == 0, 20.0)
    router.send_signal(signal.SIGINT)
    assert router.wait(timeout=10) == 0
