"""The CLI through typer's CliRunner: help, one-line errors with exit code 1, describe from the type."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from tactile_mw.cli.main import app
from tactile_mw.network import NetworkConfig

runner = CliRunner()


def test_every_command_explains_itself() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    commands = (
        "run",
        "router",
        "list",
        "echo",
        "hz",
        "bw",
        "delay",
        "info",
        "pub",
        "rpc",
        "describe",
        "modules",
    )
    for command in commands:
        assert command in result.output
        sub = runner.invoke(app, [command, "--help"])
        assert sub.exit_code == 0 and "Usage" in sub.output


def test_unreachable_router_is_a_one_line_error() -> None:
    result = runner.invoke(app, ["list", "--connect", "tcp/127.0.0.1:1"])
    assert result.exit_code == 1
    assert "could not reach a router" in result.output and "tmw router" in result.output
    assert "Traceback" not in result.output


def test_describe_a_module_type_without_running_it() -> None:
    result = runner.invoke(app, ["describe", "relay", "--connect", "tcp/127.0.0.1:1", "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["module"] == "Relay" and info["runtime_params"] == ["gain"]
    assert {p["declared"] for p in info["ports"]} == {"/ticker/ticks", "ticks"}
    assert info["parameters"]["properties"]["gain"]["default"] == 1.0


def test_describe_human_output_lists_ports_and_parameters() -> None:
    result = runner.invoke(app, ["describe", "ticker", "--connect", "tcp/127.0.0.1:1"])
    assert result.exit_code == 0
    assert "out  ticks" in result.output and "limit" in result.output and "reset" in result.output


def test_unknown_module_suggests_close_names() -> None:
    result = runner.invoke(app, ["run", "tickr"])
    assert result.exit_code == 1
    assert "doesn't exist" in result.output and "Did you mean: ticker" in result.output


def test_bad_config_fails_at_load_with_the_field_name() -> None:
    result = runner.invoke(app, ["run", "ticker", "--set", "size=-1"])
    assert result.exit_code == 1 and "ticker.size" in result.output
    result = runner.invoke(app, ["run", "ticker", "--set", "colour=red"])
    assert result.exit_code == 1 and "ticker.colour: unknown setting" in result.output


def test_rpc_to_nobody_says_so(network: NetworkConfig) -> None:
    result = runner.invoke(
        app, ["rpc", "ghost", "status", "--connect", network.connect[0], "--namespace", network.namespace]
    )
    assert result.exit_code == 1
    assert f"no module ghost is alive in namespace {network.namespace}" in result.output


def test_list_with_nothing_alive(network: NetworkConfig) -> None:
    result = runner.invoke(app, ["list", "--connect", network.connect[0], "--namespace", network.namespace])
    assert result.exit_code == 0 and "no modules alive" in result.output


def test_echo_gives_up_after_its_timeout(network: NetworkConfig) -> None:
    args = ["echo", "/none/here", "--timeout", "0.3", "--connect", network.connect[0]]
    result = runner.invoke(app, [*args, "--namespace", network.namespace])
    assert result.exit_code == 1 and "no such port /none/here" in result.output
