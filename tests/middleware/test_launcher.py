"""The launcher as a real process: start order, logs, ends, restarts, failures, Ctrl-C, hosts; its router,
recorder and temporary folders."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader

from tactile_mw.cli.run import PARENT_EXIT_GRACE_S
from tactile_mw.errors import ConfigError, LaunchError
from tactile_mw.examples import Tick
from tactile_mw.launcher import (
    Launcher,
    claim_router_endpoints,
    load_application,
    record_part,
    release_router_claim,
    remove_stale_workdirs,
)
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo
from tactile_mw.recording import read_messages
from tests.conftest import REPO, LaunchedApp, alive, all_gone, free_port, wait_until


def write_app(tmp_path: Path, **changes: object) -> tuple[Path, str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    app = {
        "name": "t",
        "params": {"ticks": 10, "period_s": 0.05},
        "network": {"namespace": f"t{uuid.uuid4().hex[:8]}"},
        "router": {"listen": [endpoint]},
        "modules": {
            "relay": {"module": "relay", "config": {"gain": 2.0}, "restart": "on-failure", "max_restarts": 2},
            "ticker": {
                "module": "ticker",
                "config": {"limit": "${ticks}", "period_s": "${period_s}"},
                "ends_application": True,
            },
        },
    }
    app.update(changes)
    path = tmp_path / "app.yaml"
    path.write_text(yaml.safe_dump(app))
    return path, endpoint


def test_application_runs_to_its_end_with_prefixed_logs(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=5")
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(r"ticker \| .*stopped: published 5 ticks")
    app.wait_line(r"relay \| .*relay running")
    app.wait_line(r"ticker ends the application")
    order = [line for line in app.lines if " alive (pid" in line]
    assert "relay" in order[0] and "ticker" in order[1], "modules start in the order listed"
    assert not any(alive(pid) for pid in app.pids().values())


def test_ctrl_c_stops_everything_within_five_seconds(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0")
    app.wait_line("all modules alive")
    pids = app.pids()
    assert set(pids) == {"relay", "ticker", "router"}
    sent = time.monotonic()
    app.proc.send_signal(signal.SIGINT)
    assert app.proc.wait(timeout=10) == 0
    assert time.monotonic() - sent < 5.0
    assert not any(alive(pid) for pid in pids.values())
    app.wait_line(r"relay +stopped")


def test_killing_the_launcher_with_kill_9_leaves_no_orphans(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    record = tmp_path / "run.mcap"
    app = launched(str(path), "--set", "params.ticks=0", "--record", str(record))
    pids = {**app.pids(), "recorder": recorder_pid(app, record)}
    app.wait_line("all modules alive")
    assert wait_until(lambda: len(list(read_messages(record))) > 5, 30.0), (
        "the recorder never flushed a chunk"
    )
    app.proc.send_signal(signal.SIGKILL)
    app.proc.wait(timeout=10)
    # Each stops at once on the SIGTERM of its parent's death; one that hangs is ended after the grace.
    assert all_gone(pids.values(), timeout=PARENT_EXIT_GRACE_S + 5), "modules outlived their launcher"
    # The recorder is stopped by a signal it handles, so it writes the summary before it goes.
    assert official_count(record) > 5


def kill_and_wait_for_restart(app: LaunchedApp, name: str, restarting: str, started: str) -> tuple[int, int]:
    """``kill -9`` the process ``name`` of a launched application; wait until it is reported, restarted
    (the line ``restarting``) and running again (``started (pid N)`` with a new N); both PIDs."""
    first = app.pids()[name]
    os.kill(first, signal.SIGKILL)
    app.wait_line(rf"tmw \| {name} failed \(killed by SIGKILL\)")
    app.wait_line(restarting)
    app.wait_line(rf"{started} \(pid (?!{first}\))\d+\)")
    second = app.pids()[name]
    assert second != first and alive(second)
    return first, second


def test_on_failure_restarts_a_killed_module(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0")
    app.wait_line("all modules alive")
    kill_and_wait_for_restart(app, "relay", r"restarting relay \(1/2\)", "relay alive")
    app.proc.send_signal(signal.SIGINT)
    assert app.proc.wait(timeout=10) == 0
    app.wait_line(r"relay +stopped .*1 restart")


@pytest.mark.parametrize(
    ("name", "setting", "failure"),
    [
        ("relay", "modules.relay.restart=never", r"module relay \(relay\) failed: killed by SIGKILL"),
        (
            "router",
            "router.restart=never",
            r"router failed: killed by SIGKILL \(its restart policy is never\)",
        ),
    ],
)
def test_never_policy_stops_the_application_with_a_report(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched, name: str, setting: str, failure: str
) -> None:
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0", "--set", setting)
    app.wait_line("all modules alive")
    pids = app.pids()
    os.kill(pids[name], signal.SIGKILL)
    assert app.proc.wait(timeout=45) == 1  # generous: a loaded machine stops processes slowly
    app.wait_line(rf"application failed: {failure}")
    assert not any("restarting" in line for line in app.lines)
    assert all_gone(pids.values())


def test_a_module_that_cannot_start_is_reported(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    # A valid config, but a dataset file the module finds missing when it starts.
    missing = tmp_path / "missing.npz"
    path, _ = write_app(
        tmp_path, modules={"world": {"module": "sim_world", "config": {"test": str(missing)}}}
    )
    app = launched(str(path))
    assert app.proc.wait(timeout=60) == 1
    app.wait_line(r"module world \(sim_world\) exited while starting \(exit code 1\)")


def run_tmw(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tactile_mw.cli.main", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def listening(endpoint: str) -> bool:
    host, _, port = endpoint.removeprefix("tcp/").rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=0.5):
            return True
    except OSError:
        return False


def test_mistyped_overrides_are_refused_with_the_closest_name(tmp_path: Path) -> None:
    path, _ = write_app(tmp_path)
    with pytest.raises(
        ConfigError,
        match=r"^--set params.tick=3: the application has no parameter 'tick'; did you mean 'ticks'\?$",
    ):
        load_application(path, ["params.tick=3"])
    with pytest.raises(ConfigError, match=r"no module 'rely'; did you mean 'relay'\?$"):
        load_application(path, ["modules.rely.config.gain=3"])
    with pytest.raises(ConfigError, match=r"no section 'ticks'; did you mean 'params.ticks'\?$"):
        load_application(path, ["ticks=3"])
    # Parameters the launcher adds (``--out`` gives ``out``) are known ones too.
    assert load_application(path, ["params.out=x"], {"out": "y"}).params["out"] == "y"


def test_every_module_config_is_validated_at_load_naming_its_path(tmp_path: Path) -> None:
    path, _ = write_app(tmp_path)
    with pytest.raises(
        ConfigError, match=r"modules.relay.config.gian: unknown setting; did you mean 'gain'\?$"
    ):
        load_application(path, ["modules.relay.config.gian=3"])
    with pytest.raises(ConfigError, match=r"modules.relay.config.gain: Input should be a valid number"):
        load_application(path, ["modules.relay.config.gain=loud"])
    # After substitution: a parameter of the wrong type is found in the module that uses it.
    with pytest.raises(ConfigError, match=r"modules.ticker.config.limit: Input should be a valid integer"):
        load_application(path, ["params.ticks=many"])
    with pytest.raises(
        ConfigError, match=r"modules.relay.module: module 'rellay' doesn't exist. Did you mean: relay"
    ):
        load_application(path, ["modules.relay.module=rellay"])
    with pytest.raises(
        ConfigError, match=r"app.modules.relay.restar: unknown setting; did you mean 'restart'\?"
    ):
        load_application(path, ["modules.relay.restar=never"])


def test_a_module_of_another_host_needing_what_this_machine_lacks_is_left_to_its_host(
    tmp_path: Path,
) -> None:
    path, _ = write_app(tmp_path, hosts={"hub": {}, "robot": {}}, router={"host": "hub"})
    sets = [
        "modules.relay.host=robot",
        "modules.ticker.host=hub",
        "modules.relay.module=robot_sdk_only.relay:Relay",
    ]
    app = load_application(path, sets, host="hub")
    assert "cannot import 'robot_sdk_only.relay'" in app.unchecked["relay"]
    with pytest.raises(ConfigError, match=r"modules.relay.module: .*cannot import 'robot_sdk_only.relay'"):
        load_application(path, sets, host="robot")
    with pytest.raises(ConfigError, match=r"modules.relay.module: module 'rellay' doesn't exist"):
        load_application(path, [*sets[:2], "modules.relay.module=rellay"], host="hub")


def test_a_bad_module_config_fails_the_launch_before_anything_starts(tmp_path: Path) -> None:
    path, endpoint = write_app(tmp_path)
    result = run_tmw("launch", str(path), "--set", "modules.relay.config.gian=3")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "error: invalid config: modules.relay.config.gian: unknown setting; did you mean 'gain'?"
    ]
    assert "router started" not in result.stdout and "alive" not in result.stdout
    assert not listening(endpoint)


def test_check_validates_everything_and_starts_nothing(tmp_path: Path) -> None:
    path, endpoint = write_app(tmp_path)
    result = run_tmw("launch", "--check", str(path), "--set", "params.ticks=3")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"OK: {path}: t: 2 modules")
    assert re.search(r"relay +relay on local", result.stdout)
    assert "params.ticks = 3" in result.stdout
    assert "router started" not in result.stdout
    assert not listening(endpoint)
    bad = run_tmw("launch", "--check", str(path), "--set", "params.tikcs=3")
    assert bad.returncode == 1
    assert bad.stderr.strip() == (
        "error: --set params.tikcs=3: the application has no parameter 'tikcs'; did you mean 'ticks'?"
    )
    network = run_tmw("launch", "--check", str(path), "--set", "network.moed=peer")
    assert network.returncode == 1 and "network.moed: unknown setting" in network.stderr


def test_hosts_split_one_application_over_two_launchers(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(
        tmp_path,
        hosts={"hub": {}, "edge": {}},
        router={"host": "hub", "listen": [f"tcp/127.0.0.1:{free_port()}"]},
    )
    data = yaml.safe_load(path.read_text())
    data["modules"]["relay"]["host"] = "hub"
    data["modules"]["ticker"]["host"] = "edge"
    data["modules"]["ticker"]["ends_application"] = True
    path.write_text(yaml.safe_dump(data))
    hub = launched(str(path), "--host", "hub")
    hub.wait_line("all modules alive")
    edge = launched(str(path), "--host", "edge", "--set", "params.ticks=5")
    assert edge.proc.wait(timeout=60) == 0
    edge.wait_line(r"ticker \| .*published 5 ticks")
    assert "relay" not in edge.pids() and "ticker" not in hub.pids()
    hub.proc.send_signal(signal.SIGINT)
    assert hub.proc.wait(timeout=10) == 0


def test_application_files_are_validated_with_field_names(tmp_path: Path) -> None:
    path, _ = write_app(tmp_path)
    with pytest.raises(ConfigError, match=r"app.modules.relay.restart"):
        load_application(path, ["modules.relay.restart=sometimes"])
    with pytest.raises(ConfigError, match=r"\$\{nope\} is used"):
        load_application(path, ["modules.relay.config.gain=${nope}"])
    with pytest.raises(ConfigError, match=r"modules.relay.host: 'mars'"):
        load_application(path, ["modules.relay.host=mars"])
    app = load_application(path, ["params.ticks=7"])
    assert app.modules["ticker"].config["limit"] == 7


# -- the router and the recorder, supervised ----------------------------------------------------------------
def recorder_pid(app: LaunchedApp, path: Path) -> int:
    match = app.wait_line(rf"recording every port into {re.escape(str(path))} \(pid (\d+)\)")
    return int(match.group(1))


def wait_for_relayed_tick(endpoint: str, namespace: str, timeout: float = 60.0) -> Tick:
    """A tick the relay publishes, read by a fresh client of the router (bounded)."""
    # A new router under load may take a while to accept a session: a generous connect timeout.
    network = NetworkConfig(connect=[endpoint], namespace=namespace, connect_timeout_s=30.0)
    with Node("observer", network, announce=False) as node:
        sub = node.subscriber("/relay/ticks", Tick, Fifo(8))
        tick = sub.read(timeout=timeout)
        assert isinstance(tick, Tick)
        return tick


def test_each_process_logs_into_its_own_file_at_its_own_level(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    out = tmp_path / "out"
    app = launched(str(path), "--out", str(out), "--set", "modules.relay.log_level=warning")
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(r"tmw \|\s+router\s+\w+\s+pid \d+")  # the summary's last row: every line is read
    ticker_lines = [line.split(" | ", 1)[1] for line in app.lines if line.startswith("ticker | ")]
    assert any("ticker running" in line for line in ticker_lines)
    # The same lines as the launcher shows, without its prefix.
    assert (out / "logs" / "ticker.log").read_text().splitlines() == ticker_lines
    assert "router listening" in (out / "logs" / "router.log").read_text()
    # The relay at warning: none of its INFO lines, in the file or on the launcher's output.
    assert "INFO" not in (out / "logs" / "relay.log").read_text()
    assert not any(line.startswith(" relay | ") and "INFO" in line for line in app.lines)


def test_the_headline_figures_of_results_are_summarised(tmp_path: Path) -> None:
    from tactile_mw.cli.launch import results_summary

    results = tmp_path / "results.json"
    results.write_text(
        json.dumps(
            {
                "completed": False,
                "reason": "step budget of 5 spent",
                "angle_error_deg": 3.14159,
                "position_error_mm": None,
                "steps": [1, 2],
            }
        )
    )
    assert results_summary(results) == [
        f"results ({results}):",
        "  completed          False",
        "  reason             step budget of 5 spent",
        "  angle_error_deg    3.14",
        "  position_error_mm  -",
    ]
    results.write_text("not json")
    assert results_summary(results) == []


def test_a_killed_router_is_reported_and_restarted_and_the_modules_reconnect(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched
) -> None:
    path, endpoint = write_app(tmp_path)
    namespace = yaml.safe_load(path.read_text())["network"]["namespace"]
    app = launched(str(path), "--set", "params.ticks=0")
    app.wait_line("all modules alive")
    first, second = kill_and_wait_for_restart(
        app, "router", r"restarting the router \(1/3\)", f"router started on {re.escape(endpoint)}"
    )
    # Ticker and relay reconnect by themselves: relayed ticks flow through the new router.
    assert wait_for_relayed_tick(endpoint, namespace).count > 0
    assert app.proc.poll() is None
    app.proc.send_signal(signal.SIGINT)
    assert app.proc.wait(timeout=30) == 0
    app.wait_line(r"router +stopped +pid \d+ .*1 restart\(s\)")
    assert not any(alive(pid) for pid in (first, second))


def test_a_router_out_of_restarts_fails_the_application(tmp_path: Path, launched) -> None:  # type: ignore[no-untyped-def]
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "params.ticks=0", "--set", "router.max_restarts=1")
    app.wait_line("all modules alive")
    first = app.pids()["router"]
    os.kill(first, signal.SIGKILL)
    match = app.wait_line(rf"router started on .* \(pid (?!{first}\))(\d+)\)")
    second = int(match.group(1))
    os.kill(second, signal.SIGKILL)
    assert app.proc.wait(timeout=45) == 1
    app.wait_line(
        r"application failed: router failed: killed by SIGKILL, after 1 restart\(s\) \(max_restarts: 1\)"
    )
    assert all_gone(app.pids().values())


def test_a_router_already_listening_is_used_and_not_supervised(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched, router: str
) -> None:
    path, _ = write_app(tmp_path, router={"listen": [router]})
    app = launched(str(path), "--set", "params.ticks=5", "--shared")  # else it starts its own elsewhere
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(
        rf"using the router already listening on {re.escape(router)} "
        r"\(not started by this launcher, so not supervised\)"
    )
    assert "router" not in app.pids()
    assert not any(re.search(r"\brouter +(stopped|failed)", line) for line in app.lines)


@pytest.mark.parametrize(
    ("signum", "reported", "stop"),
    [
        (signal.SIGKILL, r"recorder failed \(killed by SIGKILL\)", signal.SIGTERM),
        (signal.SIGTERM, r"recorder stopped \(exit code 0\)", signal.SIGINT),
    ],
)
def test_a_recorder_that_dies_records_on_into_a_new_part_and_every_part_reads(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched, signum: signal.Signals, reported: str, stop: signal.Signals
) -> None:
    path, _ = write_app(tmp_path)
    record = tmp_path / "run.mcap"
    stale = tmp_path / "run.part7.mcap"
    stale.write_bytes(b"an earlier run's part")
    app = launched(str(path), "--set", "params.ticks=0", "--record", str(record))
    first = recorder_pid(app, record)
    app.wait_line("all modules alive")
    assert not stale.exists(), "a part of an earlier recording of the same name would be read with this one"
    assert wait_until(lambda: record.stat().st_size > 2_000, 30.0), "the recorder never flushed a chunk"
    os.kill(first, signum)
    app.wait_line(rf"tmw \| {reported}")
    app.wait_line(r"restarting the recorder \(1/3\)")
    part2 = tmp_path / "run.part2.mcap"
    recorder_pid(app, part2)
    assert wait_until(lambda: part2.is_file() and len(list(read_messages(part2))) > 5, 30.0)
    app.proc.send_signal(stop)
    assert app.proc.wait(timeout=30) == 0
    app.wait_line(rf"{stop.name}: stopping the application")
    app.wait_line(r"recorder +stopped +pid \d+ .*1 restart\(s\)")
    # The part after the restart is complete: the official indexed reader reads it.
    assert official_count(part2) == len(list(read_messages(part2))) > 5
    if signum == signal.SIGKILL:
        # The part cut by kill -9 has no summary; what it holds is read as a stream (and can be recovered).
        with pytest.raises(McapError), record.open("rb") as stream:
            make_reader(stream).get_summary()
        assert len(list(read_messages(record))) > 0
    else:
        assert official_count(record) == len(list(read_messages(record))) > 0


def test_a_recording_of_an_application_that_ends_reads_with_the_official_reader(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched
) -> None:
    path, _ = write_app(tmp_path)
    record = tmp_path / "run.mcap"
    app = launched(str(path), "--set", "params.ticks=5", "--record", str(record))
    assert app.proc.wait(timeout=60) == 0
    app.wait_line(r"ticker ends the application")
    counts = {}
    with record.open("rb") as stream:
        for _, channel, _message in make_reader(stream).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {"/ticker/ticks": 5, "/relay/ticks": 5}
    assert not (tmp_path / "run.part2.mcap").exists()


def official_count(path: Path) -> int:
    """Messages of a recording as the official indexed reader sees them (it fails without a summary)."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        count = sum(1 for _ in reader.iter_messages())
    assert count == summary.statistics.message_count
    return count


def test_record_parts_are_named_after_the_file() -> None:
    assert record_part(Path("runs/cf.mcap"), 1) == Path("runs/cf.mcap")
    assert record_part(Path("runs/cf.mcap"), 2) == Path("runs/cf.part2.mcap")
    assert record_part(Path("cf"), 3) == Path("cf.part3")


# -- temporary folders ---------------------------------------------------------------------------------------
def launcher_folders(root: Path) -> dict[int, Path]:
    found = {}
    for entry in root.iterdir():
        if m := re.fullmatch(r"tmw-launch-(\d+)-.+", entry.name):
            found[int(m.group(1))] = entry
    return found


def test_a_killed_launchers_folder_is_removed_by_the_next_and_a_live_ones_kept(  # type: ignore[no-untyped-def]
    tmp_path: Path, launched, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setenv("TMPDIR", str(root))  # the launchers started below make their folders here
    apps = {}
    for name in ("live", "killed", "next"):  # three applications: own routers, own namespaces
        (tmp_path / name).mkdir()
        apps[name], _ = write_app(tmp_path / name)
    live_app, killed_app, next_app = apps["live"], apps["killed"], apps["next"]
    live = launched(str(live_app), "--set", "params.ticks=0")
    live.wait_line("all modules alive")
    killed = launched(str(killed_app), "--set", "params.ticks=0")
    killed.wait_line("all modules alive")
    killed.proc.send_signal(signal.SIGKILL)
    killed.proc.wait(timeout=10)
    assert all_gone(killed.pids().values())
    folders = launcher_folders(root)
    assert set(folders) == {live.proc.pid, killed.proc.pid}, "kill -9 leaves its folder"
    following = launched(str(next_app), "--set", "params.ticks=3")
    assert following.proc.wait(timeout=60) == 0
    following.wait_line(rf"removed {re.escape(str(folders[killed.proc.pid]))}, the temporary folder")
    assert set(launcher_folders(root)) == {live.proc.pid}, "the stale folder goes, the live one stays"
    assert folders[live.proc.pid].is_dir()
    live.proc.send_signal(signal.SIGINT)
    assert live.proc.wait(timeout=30) == 0
    assert launcher_folders(root) == {}, "a launcher removes its own folder when it ends"


def test_a_failed_launch_removes_its_folder(
    tmp_path: Path, launched, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setenv("TMPDIR", str(root))
    path, _ = write_app(tmp_path)
    app = launched(str(path), "--set", "modules.relay.config.gain=loud")
    assert app.proc.wait(timeout=30) == 1
    assert list(root.iterdir()) == []


def test_only_folders_of_gone_launchers_are_stale(tmp_path: Path) -> None:
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait(timeout=30)
    stale = tmp_path / f"tmw-launch-{gone.pid}-abc"
    mine = tmp_path / f"tmw-launch-{os.getpid()}-def"
    unnamed = tmp_path / "tmw-launch-qwerty"
    other = tmp_path / f"something-{gone.pid}-else"
    for folder in (stale, mine, unnamed, other):
        folder.mkdir()
        (folder / "relay.yaml").write_text("name: relay\n")
    assert remove_stale_workdirs(tmp_path) == [stale]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in (mine, unnamed, other))


def test_a_router_started_by_hand_in_place_of_the_dead_one_is_used_not_restarted(
    tmp_path: Path, router: str
) -> None:
    path, _ = write_app(tmp_path, router={"listen": [f"tcp/127.0.0.1:{free_port()}"]})
    output = io.StringIO()
    launcher = Launcher(load_application(path), output=output)
    assert not launcher._router_replaced(), "nothing listens on the application's endpoint"
    path, _ = write_app(tmp_path, router={"listen": [router]})
    output = io.StringIO()
    launcher = Launcher(load_application(path), output=output)
    assert launcher._router_replaced()
    assert f"a router is listening on {router} again, not started by this launcher" in output.getvalue()


def test_a_recorder_out_of_restarts_fails_the_application_naming_its_parts(tmp_path: Path) -> None:
    path, _ = write_app(tmp_path)
    output = io.StringIO()
    record = tmp_path / "run.mcap"
    launcher = Launcher(load_application(path), output=output, record=record)
    recorder = launcher._recorder
    assert recorder is not None and recorder.max_restarts == 3
    recorder.restarts = 3
    with pytest.raises(LaunchError) as failure:
        launcher._helper_failed(recorder, -signal.SIGKILL)
    assert str(failure.value) == (
        f"recorder failed: killed by SIGKILL, after 3 restart(s) (max_restarts: 3); "
        f"what it recorded is in {record} .. run.part4.mcap"
    )
    assert "recorder failed (killed by SIGKILL)" in output.getvalue()


def test_router_claims_keep_launches_of_one_machine_off_each_others_ports(tmp_path: Path) -> None:
    # Launchers claim their router's endpoints under one lock: a port claimed by a launch that is still
    # starting its router (nothing listens yet) is not handed to the next one; a dead launcher's claim is.
    claims = tmp_path / "claims"
    wanted = [f"tcp/127.0.0.1:{free_port()}", "unixsock-stream//tmp/x.sock"]
    first = claim_router_endpoints(wanted, "aaaaaa", claims)
    assert first == wanted
    second = claim_router_endpoints(wanted, "bbbbbb", claims)
    assert second[0] != wanted[0] and second[0].startswith("tcp/127.0.0.1:")
    assert second[1] == wanted[1]  # only tcp and tls endpoints have ports to move
    release_router_claim("aaaaaa", claims)
    assert claim_router_endpoints(wanted, "cccccc", claims)[0] == wanted[0]
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True
    )
    (claims / f"{int(dead.stdout)}-dddddd.json").write_text(json.dumps([second[0]]))
    release_router_claim("bbbbbb", claims)
    assert claim_router_endpoints([second[0]], "eeeeee", claims) == [second[0]]
    assert not (claims / f"{int(dead.stdout)}-dddddd.json").exists()
