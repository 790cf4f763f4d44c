"""Recording to MCAP and replay: plain mcap readers decode it, kill -9 leaves it readable and recoverable,
replay is exact."""

from __future__ import annotations

import json
import re
import signal
import threading
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from typer.testing import CliRunner

from tactile_mw.cli.main import app
from tactile_mw.discovery import NodeWatcher
from tactile_mw.errors import DataError
from tactile_mw.examples import Tick
from tactile_mw.messages import decode_frame, encode
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Fifo
from tactile_mw.recording import (
    MCAP_MAGIC,
    Recorder,
    frame_from_json,
    frame_to_json,
    is_complete,
    play,
    read_messages,
    recover,
    summarize,
)
from tests.conftest import Processes, wait_until

runner = CliRunner()


def test_json_form_rebuilds_the_exact_frame() -> None:
    payload = encode(Tick(count=3, values=np.array([0.1, 1e-300, -2.5]), label="é"), seq=9, stamp=12.25)
    frame = decode_frame(payload)
    again = frame_from_json(frame_to_json(frame))
    from tactile_mw.messages import encode_frame

    assert encode_frame(again) == payload


def test_a_recording_opens_with_a_plain_mcap_reader(
    processes: Processes, network: NetworkConfig, tmp_path: Path
) -> None:
    out = tmp_path / "run.mcap"
    recorder = processes.tmw("record", str(out), "/ticker/ticks", "--count", "10", "--quiet")
    with Node("observer", network) as node:
        watcher = NodeWatcher(node.session, network.namespace)
        processes.tmw("run", "ticker", "--set", "period_s=0.02")
        assert watcher.wait_for(lambda alive: "ticker" in alive, 20.0)
        watcher.close()
    assert recorder.wait(timeout=30) == 0
    _, err = recorder.communicate(timeout=5)
    recorded = re.search(r"recorded (\d+) messages on 1 ports", err)
    assert recorded is not None and int(recorded.group(1)) == 10, err
    with out.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        (channel,) = summary.channels.values()
        assert channel.topic == "/ticker/ticks" and channel.message_encoding == "json"
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == "jsonschema" and schema.name == "tmw.Tick/1"
        assert "values" in json.loads(schema.data)["properties"]
        messages = [json.loads(m.data) for _, _, m in reader.iter_messages()]
    assert len(messages) == 10
    counts = [m["count"] for m in messages]
    assert counts == sorted(counts) and messages[0]["values"] == [float(counts[0] + i) for i in range(3)]


def test_a_recorder_killed_with_kill_9_leaves_a_readable_file(
    processes: Processes, network: NetworkConfig, tmp_path: Path
) -> None:
    out = tmp_path / "killed.mcap"
    recorder = processes.tmw("record", str(out), "--flush", "0.1", "--quiet")
    with Node("source", network) as node:
        pub = node.publisher("/src/ticks", Tick)
        assert wait_until(lambda: pub.has_subscribers, 20.0)
        for i in range(30):
            pub.publish(Tick(count=i, values=[float(i)]))
        assert wait_until(lambda: len(list(read_messages(out))) >= 30, 10.0), (
            "the recorder never flushed a chunk"
        )
    recorder.send_signal(signal.SIGKILL)
    recorder.wait(timeout=10)
    assert out.read_bytes()[-8:] != b"\x89MCAP0\r\n", (
        "a killed recorder cannot have written the closing magic"
    )
    recorded = list(read_messages(out))
    assert [r.frame.fields["count"] for r in recorded] == list(range(30))


def test_a_file_that_is_no_recording_is_refused_and_one_cut_within_the_magic_holds_nothing(
    tmp_path: Path,
) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording")
    with pytest.raises(DataError, match=r"notes\.mcap is not an MCAP recording"):
        list(read_messages(text))
    # A recorder that has just opened its file, or was killed before the magic was out: nothing yet,
    # which a reader waiting for messages must be able to read again.
    for cut in range(len(MCAP_MAGIC)):
        begun = tmp_path / f"begun-{cut}.mcap"
        begun.write_bytes(MCAP_MAGIC[:cut])
        assert list(read_messages(begun)) == []
        assert summarize(begun).messages == 0


def test_replay_republishes_frames_in_order_with_remapping(network: NetworkConfig, tmp_path: Path) -> None:
    out = tmp_path / "replay.mcap"
    with Node("source", network) as node:
        recorder = Recorder(node, out, ["/src/ticks"])
        pub = node.publisher("/src/ticks", Tick)
        assert wait_until(lambda: pub.has_subscribers, 10.0)
        for i in range(5):
            pub.publish(Tick(count=i, values=[i * 0.5]))
        assert wait_until(lambda: recorder.stats.messages == 5, 10.0)
        recorder.close()
    with Node("player", network) as player, Node("listener", network) as listener:
        sub = listener.subscriber("/replayed/ticks", Tick, Fifo(16))
        done = threading.Event()
        sent = [0]

        def run() -> None:
            sent[0] = play(player, out, rate=None, remap={"/src/ticks": "/replayed/ticks"})
            done.set()

        # The player declares its publisher when it starts; give the listener's subscription time to match.
        probe = player.publisher("/replayed/ticks", Tick)
        assert wait_until(lambda: probe.has_subscribers, 10.0)
        threading.Thread(target=run, daemon=True).start()
        got = [sub.read(timeout=10.0) for _ in range(5)]
        assert done.wait(10.0) and sent[0] == 5
    assert [m.count for m in got] == [0, 1, 2, 3, 4] and [m.seq for m in got] == [1, 2, 3, 4, 5]
    assert got[3].values.tolist() == [1.5]


def cut_recording(network: NetworkConfig, tmp_path: Path) -> tuple[Path, Path, list[int]]:
    """A recording as ``kill -9`` leaves it (three flushed chunks of 10 messages, no summary), the
    complete one, and the file's size after each chunk."""
    whole = tmp_path / "whole.mcap"
    cut = tmp_path / "cut.mcap"
    sizes = []
    with Node("source", network) as node:
        recorder = Recorder(node, whole, ["/src/ticks"], flush_s=0.05)
        pub = node.publisher("/src/ticks", Tick)
        assert wait_until(lambda: pub.has_subscribers, 10.0)
        for chunk in range(3):
            for i in range(10 * chunk, 10 * chunk + 10):
                pub.publish(Tick(count=i, values=[float(i), 2.0 * i]))
            flushed = 10 * chunk + 10
            assert wait_until(lambda n=flushed: len(list(read_messages(whole))) == n, 10.0), (
                "no chunk flushed"
            )
            sizes.append(whole.stat().st_size)
        cut.write_bytes(whole.read_bytes())  # what is on disk before the summary
        recorder.close()
    return cut, whole, sizes


def test_recover_rewrites_a_cut_recording_as_a_complete_indexed_file(
    network: NetworkConfig, tmp_path: Path
) -> None:
    cut, whole, _ = cut_recording(network, tmp_path)
    assert not is_complete(cut) and is_complete(whole)
    with pytest.raises(McapError), cut.open("rb") as stream:
        make_reader(stream).get_summary()
    recovery = recover(cut, tmp_path / "recovered.mcap")
    assert (recovery.messages, recovery.channels, recovery.orphans) == (30, 1, 0)
    with recovery.out.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 30
        (channel,) = summary.channels.values()
        assert channel.topic == "/src/ticks" and channel.metadata["tmw_schema"] == "tmw.Tick/1"
        assert summary.schemas[channel.schema_id].name == "tmw.Tick/1"
        recovered = [(m.log_time, m.publish_time, m.sequence, m.data) for _, _, m in reader.iter_messages()]
    with whole.open("rb") as stream:
        original = [
            (m.log_time, m.publish_time, m.sequence, m.data)
            for _, _, m in make_reader(stream).iter_messages()
        ]
    assert recovered == original
    assert [r.frame.fields["count"] for r in read_messages(recovery.out)] == list(range(30))


def test_recover_keeps_what_precedes_a_cut_inside_a_chunk(network: NetworkConfig, tmp_path: Path) -> None:
    cut, _, sizes = cut_recording(network, tmp_path)
    # Into the third chunk's record: its messages are lost, the first two chunks' are kept.
    cut.write_bytes(cut.read_bytes()[: sizes[1] + 20])
    recovery = recover(cut, tmp_path / "recovered.mcap")
    assert recovery.messages == 20
    with recovery.out.open("rb") as stream:
        counts = [json.loads(m.data)["count"] for _, _, m in make_reader(stream).iter_messages()]
    assert counts == list(range(20))


def test_tmw_recording_recover_command(network: NetworkConfig, tmp_path: Path) -> None:
    cut, whole, _ = cut_recording(network, tmp_path)
    result = runner.invoke(app, ["recording", "recover", str(cut)])
    assert result.exit_code == 0, result.output
    out = tmp_path / "cut.recovered.mcap"
    assert f"recovered 30 messages on 1 channels from {cut} into {out}" in result.output
    assert is_complete(out)
    named = tmp_path / "named" / "r.mcap"
    assert runner.invoke(app, ["recording", "recover", str(cut), "-o", str(named)]).exit_code == 0
    assert is_complete(named)
    result = runner.invoke(app, ["recording", "recover", str(whole)])
    assert result.exit_code == 0 and "is complete" in result.output and "nothing to recover" in result.output
    assert not (tmp_path / "whole.recovered.mcap").exists()
    for args, expected in (
        ([str(cut), "-o", str(cut)], "is the recording itself"),
        ([str(tmp_path / "none.mcap")], "does not exist"),
    ):
        result = runner.invoke(app, ["recording", "recover", *args])
        assert result.exit_code == 1 and result.output.count("\n") == 1 and expected in result.output
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording")
    result = runner.invoke(app, ["recording", "recover", str(text)])
    assert result.exit_code == 1
    assert (
        result.output.strip()
        == f"error: {text} is not an MCAP recording (it does not start with the MCAP magic)"
    )


def test_tmw_recording_info_counts_channels_of_complete_and_cut_files(
    network: NetworkConfig, tmp_path: Path
) -> None:
    cut, whole, _ = cut_recording(network, tmp_path)
    for path, complete in ((whole, True), (cut, False)):
        result = runner.invoke(app, ["recording", "info", str(path), "--json"])
        assert result.exit_code == 0, result.output
        info = json.loads(result.output)
        assert info["complete"] is complete and info["messages"] == 30
        (channel,) = info["channels"]
        assert channel["topic"] == "/src/ticks" and channel["messages"] == 30
        assert channel["schema"] == "tmw.Tick/1" and channel["view_of"] is None
        assert info["duration_s"] == (channel["last_ns"] - channel["first_ns"]) / 1e9 > 0
    text = runner.invoke(app, ["recording", "info", str(cut)])
    assert text.exit_code == 0
    assert "cut short: no index" in text.output and "/src/ticks" in text.output and "30 msgs" in text.output
    garbage = tmp_path / "not.mcap"
    garbage.write_bytes(b"hello")
    result = runner.invoke(app, ["recording", "info", str(garbage)])
    assert result.exit_code == 1 and "is not an MCAP recording" in result.output
