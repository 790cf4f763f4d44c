"""Introspection in the CLI: info, bw, delay, hz --json, list across namespaces, did-you-mean for ports and
modules (with bounded waits), rpc errors printed once, --version, `tmw modules`, shell completion."""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
import typer.completion
import yaml
from typer.testing import CliRunner, Result

from tactile_mw.cli import introspection
from tactile_mw.cli.introspection import missing_module_message, missing_port_message
from tactile_mw.cli.main import app
from tactile_mw.discovery import (
    AliveTokens,
    NodeInfo,
    NodeWatcher,
    PortInfo,
    list_alive,
    list_all_alive,
    merge_alive,
    port_names,
    token_namespace,
)
from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.module import Command, CommandReply
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tests.conftest import REPO, LaunchedApp, Processes, free_port, wait_until

runner = CliRunner()
PERIOD_S = 0.02  # the in-process ticker's period: 50 Hz, like a fingertip


def tmw(network: NetworkConfig, *args: str, env: dict[str, str | None] | None = None) -> Result:
    """Run a tmw command in this process against the test's router and namespace."""
    return runner.invoke(
        app, [*args, "--connect", network.connect[0], "--namespace", network.namespace], env=env
    )


def json_lines(text: str) -> list[dict[str, object]]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def the_tick(stamp: float | None = None) -> Tick:
    # A fixed count keeps every frame the same size, so sizes can be checked exactly.
    values = np.array([1.0, 2.0, 3.0])
    return Tick(count=7, values=values) if stamp is None else Tick(count=7, values=values, stamp=stamp)


@contextlib.contextmanager
def in_background(work: Callable[[threading.Event], None]) -> Iterator[None]:
    """Run ``work(stop)`` on a thread for the length of the block; ``stop`` is set when it ends."""
    stop = threading.Event()
    thread = threading.Thread(target=work, args=(stop,), daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=10)


def wait_discoverable(network: NetworkConfig, ports_of: dict[str, int]) -> None:
    """Wait (bounded) until another session sees these nodes with this many ports each: tokens travel
    through the router, so a node made a moment ago may not be listed yet."""
    with Node("_look", network, announce=False) as look:

        def listed() -> bool:
            alive = list_alive(look.session, network.namespace, timeout=1.0)
            return all(name in alive and len(alive[name].ports) == n for name, n in ports_of.items())

        assert wait_until(listed, timeout=20.0), f"{sorted(ports_of)} never listed in {network.namespace}"


class Ticking:
    """In this process: a node `ticker` that publishes /ticker/ticks at 50 Hz (each tick stamped
    ``age_s`` in the past) and a node `relay` that subscribes to it and serves /relay/rpc."""

    def __init__(self, network: NetworkConfig, age_s: float = 0.0) -> None:
        self.network = network
        self.age_s = age_s
        self.published = 0
        self._stop = threading.Event()

    def __enter__(self) -> Ticking:
        self._ticker = Node("ticker", self.network)
        self._relay = Node("relay", self.network)
        self._relay.subscriber("/ticker/ticks", Tick)
        self._relay.rpc_server(
            "/relay/rpc", Command, CommandReply, lambda cmd: CommandReply(ok=True, text=cmd.command)
        )
        self._publisher = self._ticker.publisher("/ticker/ticks", Tick)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        wait_discoverable(self.network, {"ticker": 1, "relay": 2})
        return self

    def _run(self) -> None:
        while not self._stop.wait(PERIOD_S):
            self._publisher.publish(the_tick(time.time() - self.age_s if self.age_s else None))
            self.published += 1

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._ticker.close()
        self._relay.close()


@pytest.fixture
def ticking(network: NetworkConfig) -> Iterator[Ticking]:
    with Ticking(network) as running:
        yield running


# -- tmw info -------------------------------------------------------------------------------------------
def test_info_gives_type_publishers_subscribers_and_rate(network: NetworkConfig, ticking: Ticking) -> None:
    result = tmw(network, "info", "/ticker/ticks", "--duration", "1.5", "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert info["types"] == ["tmw.Tick/1"]
    assert info["publishers"] == ["ticker"] and info["subscribers"] == ["relay"]
    assert info["samples"] >= 10, info
    assert 10.0 < info["rate_hz"] < 1.5 / PERIOD_S, info  # 50 Hz at most, slower under load
    human = tmw(network, "info", "/ticker/ticks", "--duration", "0.5")
    assert human.exit_code == 0, human.output
    assert re.search(r"type\s+tmw\.Tick/1", human.stdout)
    assert re.search(r"publishers\s+ticker", human.stdout) and re.search(r"subscribers\s+relay", human.stdout)
    assert re.search(r"rate\s+[\d.]+ Hz", human.stdout)


def test_info_lists_the_nodes_whose_discovery_replies_came_too_late(
    network: NetworkConfig, ticking: Ticking, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The one-off discovery query answered nothing in time (a loaded machine): what the open watch saw
    over the window still names the publisher and the subscriber."""
    from tactile_mw.cli import measure

    monkeypatch.setattr(measure, "list_alive", lambda session, namespace, timeout=2.0: {})
    result = tmw(network, "info", "/ticker/ticks", "--duration", "1.0", "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert info["publishers"] == ["ticker"] and info["subscribers"] == ["relay"], info


def test_info_on_an_rpc_port_names_its_server(network: NetworkConfig, ticking: Ticking) -> None:
    result = tmw(network, "info", "/relay/rpc", "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert info["servers"] == ["relay"] and info["publishers"] == [] and info["samples"] == 0


def test_info_on_an_rpc_port_whose_discovery_reply_came_too_late(
    network: NetworkConfig, ticking: Ticking, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The query missed the server's token: an RPC port has no publisher to wait for, so the wait ends
    when the open watch sees the server, instead of failing with "not a stream"."""
    from tactile_mw.cli import measure

    monkeypatch.setattr(measure, "list_alive", lambda session, namespace, timeout=2.0: {})
    result = tmw(network, "info", "/relay/rpc", "--json", "--timeout", "10")
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert info["servers"] == ["relay"] and info["publishers"] == [] and info["samples"] == 0


def test_info_sees_samples_from_a_publisher_that_announces_nothing(network: NetworkConfig) -> None:
    with Node("_quiet", network, announce=False) as quiet:
        publisher = quiet.publisher("/quiet/ticks", Tick)

        def publish(stop: threading.Event) -> None:
            while not stop.wait(PERIOD_S):
                publisher.publish(the_tick())

        with in_background(publish):
            result = tmw(network, "info", "/quiet/ticks", "--duration", "1", "--timeout", "10", "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert info["publishers"] == [] and info["types"] == ["tmw.Tick/1"] and info["samples"] >= 5


# -- tmw bw, tmw delay, tmw hz --json ---------------------------------------------------------------------
def test_bw_gives_bytes_per_second_and_message_sizes(network: NetworkConfig, ticking: Ticking) -> None:
    result = tmw(network, "bw", "/ticker/ticks", "--count", "20", "--json")
    assert result.exit_code == 0, result.output
    last = json_lines(result.stdout)[-1]
    size = len(encode(the_tick()))
    assert last["window"] == 20
    assert last["mean_bytes"] == last["min_bytes"] == last["max_bytes"] == size
    rate = float(last["bytes_per_s"]) / size  # type: ignore[arg-type]
    assert 10.0 < rate < 1.5 / PERIOD_S, last
    human = tmw(network, "bw", "/ticker/ticks", "--count", "5")
    assert human.exit_code == 0 and re.search(rf"B/s\s+mean {size} B", human.stdout), human.output


def test_delay_is_now_minus_the_stamp(network: NetworkConfig) -> None:
    with Ticking(network, age_s=0.5):
        result = tmw(network, "delay", "/ticker/ticks", "--count", "10", "--json")
    assert result.exit_code == 0, result.output
    last = json_lines(result.stdout)[-1]
    assert last["window"] == 10 and last["unstamped"] == 0
    # Stamped half a second in the past: that, plus the trip (slow under load, never negative).
    assert 500.0 <= float(last["min_ms"]) <= float(last["median_ms"]) < 2500.0, last  # type: ignore[arg-type]


def test_hz_reports_as_json_and_stops_at_its_count(network: NetworkConfig, ticking: Ticking) -> None:
    result = tmw(network, "hz", "/ticker/ticks", "--count", "15", "--json")
    assert result.exit_code == 0, result.output
    last = json_lines(result.stdout)[-1]
    assert last["port"] == "/ticker/ticks" and last["window"] == 15
    assert 10.0 < float(last["rate_hz"]) < 1.5 / PERIOD_S, last  # type: ignore[arg-type]


def test_duration_bounds_a_measure_on_a_silent_port(network: NetworkConfig) -> None:
    with Node("sleeper", network) as sleeper:
        sleeper.publisher("/sleeper/ticks", Tick)  # declared, never published
        wait_discoverable(network, {"sleeper": 1})
        started = time.monotonic()
        result = tmw(network, "bw", "/sleeper/ticks", "--duration", "1.5", "--json")
    assert result.exit_code == 0, result.output
    assert time.monotonic() - started < 15.0
    assert json_lines(result.stdout)[-1]["mean_bytes"] is None


def test_echo_on_a_declared_but_silent_port_gives_up_after_an_explicit_timeout(
    network: NetworkConfig,
) -> None:
    with Node("sleeper", network) as sleeper:
        sleeper.publisher("/sleeper/ticks", Tick)
        wait_discoverable(network, {"sleeper": 1})
        result = tmw(network, "echo", "/sleeper/ticks", "--timeout", "1")
    assert result.exit_code == 1 and "no sample on /sleeper/ticks within 1 s" in result.output


# -- typos in port and module names ---------------------------------------------------------------------
@pytest.mark.parametrize("command", ["echo", "hz", "info", "bw", "delay"])
def test_a_misspelt_port_is_named_with_what_was_meant(
    network: NetworkConfig, ticking: Ticking, command: str
) -> None:
    started = time.monotonic()
    result = tmw(network, command, "/ticker/tick", "--timeout", "0.5")
    assert result.exit_code == 1, result.output
    assert "error: no such port /ticker/tick; did you mean /ticker/ticks?" in result.output
    assert result.output.count("\n") == 1 and "Traceback" not in result.output
    assert time.monotonic() - started < 15.0


def test_without_timeout_a_missing_port_is_reported_after_a_bounded_wait(
    network: NetworkConfig, ticking: Ticking, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(introspection, "PORT_WAIT_S", 0.5)
    started = time.monotonic()
    result = tmw(network, "echo", "/ticker/tick")
    assert result.exit_code == 1 and "did you mean /ticker/ticks?" in result.output, result.output
    assert time.monotonic() - started < 15.0


def test_a_port_of_another_namespace_says_which(router: str, network: NetworkConfig) -> None:
    other = NetworkConfig(connect=[router], namespace=f"o{uuid.uuid4().hex[:8]}")
    with Ticking(other):
        result = tmw(network, "hz", "/ticker/ticks", "--timeout", "0.5")
    assert result.exit_code == 1
    assert f"it is in namespace {other.namespace}: pass --namespace {other.namespace}" in result.output


def test_an_input_nobody_publishes_says_who_waits_for_it(network: NetworkConfig) -> None:
    with Node("relay", network) as relay:
        relay.subscriber("/ticker/ticks", Tick)
        wait_discoverable(network, {"relay": 1})
        result = tmw(network, "echo", "/ticker/ticks", "--timeout", "0.5")
    assert result.exit_code == 1
    assert "nobody publishes /ticker/ticks (it is an input of relay)" in result.output


def test_a_port_that_appears_while_waiting_is_echoed(network: NetworkConfig) -> None:
    def start_late(stop: threading.Event) -> None:
        time.sleep(0.5)  # the echo is already waiting: a late publisher, on purpose
        with Ticking(network):
            stop.wait(20)

    with in_background(start_late):
        result = tmw(network, "echo", "/ticker/ticks", "--count", "2", "--json", "--timeout", "20")
    assert result.exit_code == 0, result.output
    assert [line["count"] for line in json_lines(result.stdout)] == [7, 7]


def test_a_misspelt_module_is_named_with_what_was_meant(network: NetworkConfig, ticking: Ticking) -> None:
    result = tmw(network, "rpc", "relya", "status")
    assert result.exit_code == 1
    assert "error: no module relya is alive; did you mean relay?" in result.output
    assert result.output.count("\n") == 1


def test_a_module_of_another_namespace_says_which(router: str, network: NetworkConfig) -> None:
    other = NetworkConfig(connect=[router], namespace=f"o{uuid.uuid4().hex[:8]}")
    with Ticking(other):
        result = tmw(network, "rpc", "relay", "status")
    assert result.exit_code == 1
    assert f"it runs in namespace {other.namespace}: pass --namespace {other.namespace}" in result.output


def test_a_node_that_serves_no_commands_is_told_apart(network: NetworkConfig, ticking: Ticking) -> None:
    result = tmw(network, "rpc", "ticker", "status", "--timeout", "2")
    assert result.exit_code == 1 and "ticker is alive but serves no commands" in result.output


def test_missing_names_messages_from_what_discovery_saw() -> None:
    def node(name: str, *ports: tuple[str, str]) -> NodeInfo:
        return NodeInfo(name, [PortInfo(name, d, "tmw.Tick/1", p) for d, p in ports])

    everywhere = {
        "demo": {
            "ticker": node("ticker", ("out", "/ticker/ticks"), ("rpc", "/ticker/rpc")),
            "relay": node("relay", ("in", "/ticker/ticks"), ("out", "/relay/ticks")),
        }
    }
    assert missing_port_message(everywhere, "demo", "/ticker/tick") == (
        "no such port /ticker/tick; did you mean /ticker/ticks?"
    )
    assert "did you mean /relay/ticks or /ticker/ticks?" in missing_port_message(
        everywhere, "demo", "/relai/ticks"
    )
    assert "pass --namespace demo" in missing_port_message(everywhere, "tmw", "/relay/ticks")
    assert "`tmw rpc ticker help`" in missing_port_message(everywhere, "demo", "/ticker/rpc")
    assert "no module declares it" in missing_port_message(everywhere, "demo", "/camera/image")
    assert missing_module_message(everywhere, "demo", "tikcer") == (
        "no module tikcer is alive; did you mean ticker?"
    )
    assert "pass --namespace demo" in missing_module_message(everywhere, "tmw", "relay")
    assert "`tmw list` shows what is alive" in missing_module_message(everywhere, "demo", "camera")


# -- discovery kept open for a while ---------------------------------------------------------------------
def test_alive_tokens_see_nodes_there_before_and_after_they_open_and_forget_the_gone(
    network: NetworkConfig,
) -> None:
    """What ``tmw info`` keeps open over its window: a node alive before it opened (history), one that
    starts later, a port undeclared with its node; and merged with a query's answer, nothing twice."""
    with Node("observer", network, announce=False) as observer, Node("early", network) as early:
        early.publisher("/early/ticks", Tick)
        watched = AliveTokens(observer.session, network.namespace)
        try:
            assert wait_until(lambda: "/early/ticks" in port_names(watched.nodes()), 10.0)
            with Node("late", network) as late:
                late.subscriber("/early/ticks", Tick)

                def late_ports() -> list[tuple[str, str]]:
                    node = watched.nodes().get("late")
                    return [] if node is None else [(p.direction, p.port) for p in node.ports]

                # The node's token and its port's are declared one after the other: wait for both.
                assert wait_until(lambda: late_ports() == [("in", "/early/ticks")], 10.0)
                queried = list_alive(observer.session, network.namespace)
                merged = merge_alive(queried, watched.nodes())
                assert sorted(merged) == ["early", "late"]
                assert [(p.direction, p.port) for p in merged["late"].ports] == [("in", "/early/ticks")]
                assert merged["early"].ports == queried["early"].ports  # each port once
            assert wait_until(lambda: "late" not in watched.nodes(), 10.0)
        finally:
            watched.close()
    # A node only one view saw is kept, with its ports.
    only = {"x": NodeInfo("x", [PortInfo("x", "out", "demo.Tick/1", "/x/ticks")])}
    assert merge_alive({}, only) == only


# -- rpc errors once ------------------------------------------------------------------------------------
def test_a_refused_rpc_command_is_printed_once_on_stderr(processes: Processes) -> None:
    with Node("observer", processes.network) as observer:
        watcher = NodeWatcher(observer.session, processes.network.namespace)
        processes.tmw("run", "relay")
        try:
            assert watcher.wait_for(lambda alive: "relay" in alive, timeout=20.0)
        finally:
            watcher.close()
        refused = processes.run_tool("rpc", "relay", "set", "name", "other")
        good = processes.run_tool("rpc", "relay", "set", "gain", "3")
    assert refused.returncode == 1
    assert refused.stdout == ""
    assert refused.stderr.count("cannot change at run time") == 1
    assert refused.stderr.startswith("error: ") and refused.stderr.count("\n") == 1
    assert good.returncode == 0 and good.stdout.strip() == "gain = 3.0" and good.stderr == ""


# -- tmw list across namespaces -------------------------------------------------------------------------
def test_list_without_namespace_shows_every_namespace(router: str, network: NetworkConfig) -> None:
    other = NetworkConfig(connect=[router], namespace=f"o{uuid.uuid4().hex[:8]}/deep")
    no_env = {"TMW_NAMESPACE": None}
    with Node("camera", network), Ticking(other):
        wait_discoverable(network, {"camera": 0})
        everything = runner.invoke(app, ["list", "--connect", router], env=no_env)
        as_json = runner.invoke(app, ["list", "--connect", router, "--json"], env=no_env)
        one = tmw(network, "list", "--json")
    assert everything.exit_code == 0, everything.output
    assert f"camera  (namespace {network.namespace})" in everything.stdout
    assert f"ticker  (namespace {other.namespace})" in everything.stdout
    assert f"relay  (namespace {other.namespace})" in everything.stdout
    grouped = json.loads(as_json.stdout)
    assert set(grouped) == {network.namespace, other.namespace}
    assert set(grouped[other.namespace]) == {"ticker", "relay"}
    assert {"direction": "out", "port": "/ticker/ticks", "schema": "tmw.Tick/1"} in grouped[other.namespace][
        "ticker"
    ]
    assert json.loads(one.stdout) == {"camera": []}


def test_list_in_an_empty_namespace_points_at_the_others(router: str, network: NetworkConfig) -> None:
    other = NetworkConfig(connect=[router], namespace=f"o{uuid.uuid4().hex[:8]}")
    with Ticking(other):
        result = tmw(network, "list")
    assert result.exit_code == 0 and "no modules alive" in result.stdout
    assert f"modules are alive in namespace {other.namespace}" in result.stdout


def test_namespaces_of_tokens_may_have_several_segments(router: str) -> None:
    assert token_namespace("a/b/_alive/ticker/out/tmw.Tick~1/x/_alive") == "a/b"
    assert token_namespace("_alive/ticker") is None and token_namespace("a/b/c") is None
    deep = NetworkConfig(connect=[router], namespace="lab/bench_2")
    with Node("ticker", deep) as ticker, Node("_look", deep, announce=False) as look:
        ticker.publisher("/ticker/ticks", Tick)
        assert wait_until(lambda: "lab/bench_2" in list_all_alive(look.session, timeout=1.0), 20.0)
        assert wait_until(lambda: list_all_alive(look.session)["lab/bench_2"]["ticker"].ports, 20.0)
        seen = list_all_alive(look.session)
    assert set(seen) == {"lab/bench_2"}
    assert [p.port for p in seen["lab/bench_2"]["ticker"].ports] == ["/ticker/ticks"]


def test_list_sees_a_launched_application_without_flags(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"app{uuid.uuid4().hex[:8]}"
    app_file = tmp_path / "app.yaml"
    app_file.write_text(
        yaml.safe_dump(
            {
                "name": "t",
                "network": {"namespace": namespace},
                "router": {"listen": [endpoint]},
                "modules": {
                    "ticker": {"module": "ticker", "config": {"period_s": 0.1}},
                    "relay": {"module": "relay"},
                },
            }
        )
    )
    launched = LaunchedApp(str(app_file))
    try:
        launched.wait_line(r"ticker alive", timeout=60)
        launched.wait_line(r"relay alive", timeout=60)
        env = {k: v for k, v in os.environ.items() if k not in ("TMW_NAMESPACE", "TMW_CONNECT")}
        listing = subprocess.run(
            [sys.executable, "-m", "tactile_mw.cli.main", "list", "--connect", endpoint, "--json"],
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
    finally:
        launched.end()
    assert listing.returncode == 0, listing.stderr
    assert set(json.loads(listing.stdout)[namespace]) == {"ticker", "relay"}


# -- --version, tmw modules, run --help -----------------------------------------------------------------
def test_version_gives_the_package_version_and_the_git_revision() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout.startswith(f"tmw {version('tactile-mw')}")
    if (REPO / ".git").exists():
        head = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short=10", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        assert "(git " in result.stdout and head[:7] in result.stdout


def test_run_help_points_at_a_command_that_lists_module_types() -> None:
    help_text = runner.invoke(app, ["run", "--help"]).output
    assert "tmw run --list" not in help_text and "tmw modules" in help_text
    listed = runner.invoke(app, ["modules", "--json"])
    assert listed.exit_code == 0, listed.output
    rows = {row["name"]: row for row in json.loads(listed.stdout)}
    assert {"ticker", "relay"} <= set(rows)
    assert rows["ticker"]["class"] == "Ticker" and rows["ticker"]["description"]
    assert re.search(r"^relay\s+Scales", runner.invoke(app, ["modules"]).stdout, re.MULTILINE)


@pytest.mark.parametrize(
    "command", ["list", "echo", "hz", "info", "bw", "delay", "describe", "rpc", "modules"]
)
def test_every_command_that_prints_data_has_json(command: str) -> None:
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0 and "--json" in result.output


# -- shell completion -----------------------------------------------------------------------------------
def complete(network: NetworkConfig, words: str) -> list[str]:
    """What `tmw` offers for the last word of ``words``, as bash asks for it."""
    tmw_script = Path(sys.executable).with_name("tmw")
    cwords = words.split(" ")
    env = dict(
        os.environ,
        _TMW_COMPLETE="complete_bash",
        COMP_WORDS=words,
        COMP_CWORD=str(len(cwords) - 1),
        TMW_CONNECT=network.connect[0],
        TMW_NAMESPACE=network.namespace,
    )
    done = subprocess.run([str(tmw_script)], env=env, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_completion_offers_live_ports_and_modules(network: NetworkConfig, ticking: Ticking) -> None:
    assert complete(network, "tmw echo /tic") == ["/ticker/ticks"]
    assert complete(network, "tmw hz /") == ["/ticker/ticks"]
    assert complete(network, "tmw rpc re") == ["relay"]
    assert complete(network, "tmw rpc relay st") == ["status"]
    assert complete(network, "tmw run tick") == ["ticker"]
    assert "relay" in complete(network, "tmw describe rel")


def test_completion_without_a_router_offers_nothing_quickly() -> None:
    nobody = NetworkConfig(connect=[f"tcp/127.0.0.1:{free_port()}"], namespace="t")
    started = time.monotonic()
    assert complete(nobody, "tmw echo /tic") == []
    assert time.monotonic() - started < 30.0


def test_the_completion_script_typer_installs_completes_in_bash(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # typer finds the user's shell from the process tree, which a CI runner may not have: say it is bash.
    monkeypatch.setattr(typer.completion, "_get_shell_name", lambda: "bash")
    shown = runner.invoke(app, ["--show-completion"])
    assert shown.exit_code == 0 and "_TMW_COMPLETE" in shown.stdout, shown.output
    script = tmp_path / "tmw.sh"
    script.write_text(shown.stdout)
    # What bash does on `tmw run tick<TAB>`: call the function the script registered for tmw.
    asked = f'source {script}; COMP_WORDS=(tmw run tick); COMP_CWORD=2; _tmw_completion tmw; echo "${{COMPREPLY[@]}}"'
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    done = subprocess.run(
        ["bash", "--norc", "-c", asked], env=env, capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0 and done.stdout.split() == ["ticker"], done.stdout + done.stderr
