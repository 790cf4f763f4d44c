"""The CLI through typer's CliRunner: help, one-line errors with exit code 1, describe from the type."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tactile_mw.cli.main import app
from tactile_mw.network import NetworkConfig
from tests.conftest import REPO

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
    assert {p["declared"] for p in info["ports"]} == {"ticks_in", "ticks"}
    assert info["default_connections"] == {"ticks_in": "ticker/ticks"}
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


#: Every command that takes a path to an existing file, with the rest of its command line.
FILE_COMMANDS = {
    "launch": ["launch", "{path}"],
    "sweep": ["sweep", "{path}", "--vary", "params.a=1", "--out", "{tmp}/sweep"],
    "run --config": ["run", "ticker", "--config", "{path}"],
    "play": ["play", "{path}"],
    "certs show": ["certs", "show", "{path}"],
    "--network": ["list", "--network", "{path}"],
}


@pytest.mark.parametrize("command", list(FILE_COMMANDS))
@pytest.mark.parametrize("kind", ["missing", "folder"])
def test_a_file_argument_that_is_not_a_file_is_one_line_exit_1(
    command: str, kind: str, tmp_path: Path
) -> None:
    path = tmp_path / "nosuch.yaml" if kind == "missing" else tmp_path
    args = [a.format(path=path, tmp=tmp_path) for a in FILE_COMMANDS[command]]
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    assert str(path) in lines[0]
    assert ("does not exist" if kind == "missing" else "is a directory") in lines[0]
    assert f"see `tmw {args[0]}" in lines[0]


def test_a_missing_app_file_is_one_line_on_stderr_from_the_real_command(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "tactile_mw.cli.main", "launch", str(tmp_path / "nosuch.yaml")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 1 and result.stdout == ""
    assert result.stderr.splitlines() == [
        f"error: Invalid value for 'app_file': file '{tmp_path / 'nosuch.yaml'}' does not exist; "
        "see `tmw launch --help`"
    ]


def test_bad_values_and_missing_arguments_are_one_line_but_unknown_options_keep_the_usage() -> None:
    result = runner.invoke(app, ["play", "/dev/null", "--rate", "0"])
    assert result.exit_code == 1 and result.output.strip() == (
        "error: Invalid value: --rate must be positive; see `tmw play --help`"
    )
    result = runner.invoke(app, ["launch"])
    assert result.exit_code == 1 and result.output.strip().startswith("error: Missing argument")
    result = runner.invoke(app, ["list", "--count", "3"])
    assert result.exit_code == 2 and "No such option: --count" in result.output
