"""Connections in the application file: checked at load, shown by `tmw graph`, from the file or live."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from tactile_mw.acl import access_control, permissions
from tactile_mw.application import module_config
from tactile_mw.cli.main import app as cli
from tactile_mw.config import read_yaml
from tactile_mw.discovery import NodeInfo, NodeWatcher, list_alive
from tactile_mw.errors import ConfigError
from tactile_mw.launcher import load_application
from tactile_mw.module import Command, CommandReply
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.wiring import app_graph, draw_graph, graph_text, live_graph
from tests.conftest import REPO, Processes, wait_until
from tests.network.apps import split_app

runner = CliRunner()
APPS = sorted((REPO / "configs").glob("*.yaml")) + sorted((REPO / "configs" / "examples").glob("*.yaml"))


def write_app(tmp_path: Path, relay: dict[str, object], ticker: dict[str, object] | None = None) -> Path:
    path = tmp_path / "app.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "wired",
                "modules": {
                    "ticker": {"module": "ticker", **(ticker or {})},
                    "relay": {"module": "relay", **relay},
                },
            }
        )
    )
    return path


@pytest.mark.parametrize("path", APPS, ids=lambda p: p.name)
def test_every_shipped_application_names_all_its_connections(path: Path) -> None:
    """The file shows the whole graph: nothing comes from a module's defaults, and the motor commands
    have one owner."""
    graph = app_graph(load_application(path))
    assert graph.links and not [link for link in graph.links if link.default]
    commands = [link for link in graph.links if (link.reader, link.attr) == ("motor_command", "commands")]
    assert len(commands) == (1 if "motor_command" in graph.modules else 0)


def test_the_application_connections_reach_the_module_config(tmp_path: Path) -> None:
    app = load_application(write_app(tmp_path, {"inputs": {"ticks_in": "ticker/ticks"}}))
    assert module_config("relay", app.modules["relay"])["inputs"] == {"ticks_in": "ticker/ticks"}
    graph = app_graph(app)
    assert [(link.writer, link.port, link.reader, link.attr, link.default) for link in graph.links] == [
        ("ticker", "/ticker/ticks", "relay", "ticks_in", False)
    ]
    assert graph.unread == ["relay/ticks"]


@pytest.mark.parametrize(
    ("relay", "message"),
    [
        (
            {"inputs": {"ticks_in": "ticker/tick"}},
            r"^modules.relay.inputs.ticks_in: ticker has no output 'ticker/tick'; did you mean 'ticker/ticks'\?$",
        ),
        (
            {"inputs": {"tick_in": "ticker/ticks"}},
            r"^modules.relay.inputs.tick_in: Relay has no such input; did you mean 'ticks_in'\?$",
        ),
        (
            {"inputs": {"ticks_in": "clock/ticks"}},
            r"^modules.relay.inputs.ticks_in: clock/ticks: the application has no module 'clock'; "
            r"connect it to one of relay/ticks, ticker/ticks \(or null to leave it unconnected\)$",
        ),
        (
            {"inputs": {"ticks_in": "ticker/rpc"}},
            r"^modules.relay.inputs.ticks_in: ticker has no output 'ticker/rpc' \(outputs of ticker: ticker/ticks\)$",
        ),
    ],
)
def test_a_bad_connection_is_one_line_naming_module_input_and_outputs(
    tmp_path: Path, relay: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        load_application(write_app(tmp_path, relay))


def test_a_default_connection_to_a_module_not_in_the_application_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "app.yaml"
    path.write_text(yaml.safe_dump({"name": "alone", "modules": {"relay": {"module": "relay"}}}))
    with pytest.raises(ConfigError, match=r"ticks_in: ticker/ticks \(the module's default connection\)"):
        load_application(path)


def test_a_connection_of_another_message_type_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "app.yaml"
    modules = {
        "sim_world": {"module": "sim_world"},
        "motor_command": {
            "module": "motor_command",
            "inputs": {"commands": "sim_world/state", "reflexes": None},
        },
    }
    path.write_text(yaml.safe_dump({"name": "typed", "modules": modules}))
    with pytest.raises(
        ConfigError, match=r"commands: sim_world/state carries world.State/1 but commands reads motor.Move/1"
    ):
        load_application(path)


def test_launch_check_reports_a_bad_connection_in_one_line(tmp_path: Path) -> None:
    result = runner.invoke(
        cli, ["launch", "--check", str(write_app(tmp_path, {"inputs": {"ticks_in": "ticker/tock"}}))]
    )
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "modules.relay.inputs.ticks_in" in lines[0] and "'ticker/ticks'" in lines[0]


def test_graph_of_an_application_file_as_text_png_and_svg(tmp_path: Path) -> None:
    result = runner.invoke(cli, ["graph", str(REPO / "configs" / "contour_following.yaml")])
    assert result.exit_code == 0, result.output
    assert "  tactile_sensor/taps        --tactile.Tap--> active_perception.taps" in result.output
    assert "  sim_world/robot            <==rpc== motor_command.world" in result.output
    assert "action_generation/moves    --motor.Move--> motor_command.commands" in result.output
    assert "controller/moves" in result.output.split("read by nobody:")[1]
    for suffix, magic in ((".png", b"\x89PNG"), (".svg", b"<svg")):
        out = tmp_path / f"graph{suffix}"
        drawn = runner.invoke(cli, ["graph", str(REPO / "configs" / "replay.yaml"), "--out", str(out)])
        assert drawn.exit_code == 0, drawn.output
        assert magic in out.read_bytes()[:400]
    with pytest.raises(ConfigError, match="a .png or .svg"):
        draw_graph(app_graph(load_application(REPO / "configs" / "replay.yaml")), tmp_path / "graph.gif")


def test_graph_text_marks_default_and_open_connections(tmp_path: Path) -> None:
    lines = graph_text(app_graph(load_application(write_app(tmp_path, {}))))
    assert "  ticker/ticks --tmw.Tick--> relay.ticks_in  (default)" in lines
    lines = graph_text(app_graph(load_application(write_app(tmp_path, {"inputs": {"ticks_in": None}}))))
    assert "unconnected: relay.ticks_in" in lines


def test_live_graph_from_discovery_of_real_processes(processes: Processes, network: NetworkConfig) -> None:
    """A ticker and a relay run as processes, the relay connected to the ticker on the command line;
    `tmw graph --live` finds the connection from their announcements."""
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        try:
            procs = [
                processes.tmw("run", "ticker", "--set", "name=source", "--set", "period_s=0.5"),
                processes.tmw("run", "relay", "--set", "inputs.ticks_in=source/ticks"),
            ]
            assert watcher.wait_for(lambda alive: {"source", "relay"} <= alive, timeout=30.0), [
                p.poll() for p in procs
            ]
        finally:
            watcher.close()
    result = processes.run_tool("graph", "--live", "--timeout", "3")
    assert result.returncode == 0, result.stderr
    assert f"namespace {network.namespace}: 2 modules, 1 connections" in result.stdout
    assert "  source/ticks --tmw.Tick--> relay.ticks" in result.stdout
    assert "read by nobody: relay/ticks" in result.stdout
    empty = processes.run_tool("graph", "--live", "--namespace", "nobody_here", "--timeout", "1")
    assert empty.returncode == 1 and "no module is alive in namespace 'nobody_here'" in empty.stderr


def test_rpc_clients_are_announced_and_the_live_graph_shows_their_calls(network: NetworkConfig) -> None:
    # A client announces itself as "call" on its port; the live graph joins it to the service there, and
    # a client whose service is not running is left open.
    with (
        Node("server", network) as server,
        Node("caller", network) as caller,
        Node("observer", network) as me,
    ):
        server.rpc_server("/server/rpc", Command, CommandReply, lambda command: CommandReply(ok=True))
        caller.rpc_client("/server/rpc", Command, CommandReply)
        caller.rpc_client("/gone/rpc", Command, CommandReply)

        def both() -> dict[str, NodeInfo]:
            alive = list_alive(me.session, network.namespace, timeout=1.0)
            return {name: info for name, info in alive.items() if name in ("server", "caller")}

        def announced(found: dict[str, NodeInfo]) -> bool:
            # Each port is a token of its own, declared after its node's: wait for the service's too.
            return (
                len(found.get("caller", NodeInfo("caller")).ports) == 2
                and len(found.get("server", NodeInfo("server")).ports) == 1
            )

        seen: list[dict[str, NodeInfo]] = [{}]

        def all_announced() -> bool:
            seen[0] = both()
            return announced(seen[0])

        assert wait_until(all_announced, 30.0), seen[0]
        alive = seen[0]
    calls = sorted((p.direction, p.port) for p in alive["caller"].ports)
    assert calls == [("call", "/gone/rpc"), ("call", "/server/rpc")]
    graph = live_graph(alive)
    assert [(link.reader, link.kind, link.writer, link.port) for link in graph.links] == [
        ("caller", "rpc", "server", "/server/rpc")
    ]
    assert graph.open == [("caller", "gone/rpc")]


def test_acl_made_from_the_split_application_allows_what_the_hand_written_list_allows(tmp_path: Path) -> None:
    """configs/network/secure-router.yaml, written by hand, and `tmw acl` on the application split over
    the controller (A) and robot (B) machines give each login the same permissions, key for key."""
    split = split_app(tmp_path, {"A": {}, "B": {}}, {"host": "A"})
    out = tmp_path / "acl.yaml"
    result = runner.invoke(
        cli, ["acl", str(split), "--login", "A=controller", "--login", "B=robot", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    made = yaml.safe_load(out.read_text())["access_control"]
    by_hand = read_yaml(REPO / "configs" / "network" / "secure-router.yaml")["access_control"]
    # The hand-written list names its hosts after their logins (daemon_robot runs on host robot).
    host_of_login = {"daemon_A": "daemon_controller", "daemon_B": "daemon_robot"}

    def renamed(key: str) -> str:
        for daemon, named in host_of_login.items():
            key = key.replace(f"/{daemon}", f"/{named}")
        return key

    assert {(*rest, renamed(key)) for *rest, key in permissions(made)} == permissions(by_hand)
    assert made["default_permission"] == "deny" and yaml.safe_load(result.output) == {"access_control": made}
    # What the robot's login may do follows the application: a module moved to A takes its ports along.
    moved = access_control(load_application(split, ["modules.tactile_sensor.host=A"]), {"A": "c", "B": "r"})
    robot = {key for user, _, message, _, key in permissions(moved) if user == "r" and message == "put"}
    assert "**/tactile_sensor/taps" not in robot and "**/motor_command/state" in robot
    bad = runner.invoke(cli, ["acl", str(split), "--login", "C=x"])
    assert bad.exit_code == 1 and "the application has no host 'C'" in bad.output


def test_a_node_outside_the_application_is_read_when_listed_as_external(tmp_path: Path) -> None:
    path = write_app(tmp_path, {"inputs": {"ticks_in": "bench/ticks"}})
    with pytest.raises(ConfigError, match="the application has no module 'bench'"):
        load_application(path)
    data = yaml.safe_load(path.read_text())
    path.write_text(yaml.safe_dump({**data, "external": ["bench"]}))
    graph = app_graph(load_application(path))
    assert [(link.writer, link.reader) for link in graph.links] == [("bench", "relay")]
    assert graph.modules["bench"] == "outside the application"
