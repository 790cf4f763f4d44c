"""``tmw record``, ``tmw play``, ``tmw recording ...``: MCAP recordings of ports, progress, a summary."""

from __future__ import annotations

import json
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.live import Live

from tactile_mw.cli.common import import_message_packages, network_options, user_errors
from tactile_mw.cli.run import exit_with_parent
from tactile_mw.errors import ConfigError
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.provenance import BUILD_RECORD, build_info, read_metadata_file
from tactile_mw.recording import Recorded, Recorder, is_complete, play, recover, summarize
from tactile_mw.signals import stop_signals

recording_app = typer.Typer(
    help="MCAP recordings (tmw record, tmw launch --record): what one holds (info), make one cut short "
    "readable (recover).",
    no_args_is_help=True,
)

console = Console(stderr=True)


@network_options
def record_command(
    out: Annotated[Path, typer.Argument(help="the .mcap file to write")],
    ports: Annotated[list[str] | None, typer.Argument(help="ports to record (default: every port)")] = None,
    duration: Annotated[float, typer.Option("--duration", help="stop after S seconds (0: until Ctrl-C)")] = 0,
    count: Annotated[int, typer.Option("--count", "-n", help="stop after N messages (0: no limit)")] = 0,
    flush_s: Annotated[float, typer.Option("--flush", help="seconds between chunk flushes")] = 1.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress line")] = False,
    name: Annotated[str | None, typer.Option("--name", help="announce the recorder under this name")] = None,
    metadata: Annotated[
        Path | None,
        typer.Option("--metadata", help='JSON file of MCAP metadata records: {"name": {"key": "value"}}'),
    ] = None,
    parent_pid: Annotated[int | None, typer.Option("--parent-pid", hidden=True)] = None,
    *,
    network: NetworkConfig,
) -> None:
    """Record ports into MCAP (for the mcap tools and Foxglove) until Ctrl-C, --duration or --count."""
    import_message_packages()  # so each channel gets its type's full JSON Schema
    records = {BUILD_RECORD: build_info()}
    if parent_pid is not None:
        exit_with_parent(parent_pid)
    stop = threading.Event()
    with stop_signals(lambda _signum: stop.set()):
        with user_errors():
            if metadata is not None:
                records.update(read_metadata_file(metadata))
        with (
            user_errors(),
            Node(
                name or "_tmw_record",
                network,
                announce=name is not None,
                ready=False,
            ) as node,
        ):
            recorder = Recorder(node, out, ports or None, flush_s=flush_s, limit=count, metadata=records)
            node.declare_ready()  # subscribed: whoever waits for the recorder may start publishing
            started = time.monotonic()
            try:
                with Live(
                    console=Console(stderr=True, quiet=quiet), refresh_per_second=4, transient=True
                ) as live:
                    while not stop.wait(0.25):
                        elapsed = time.monotonic() - started
                        stats = recorder.stats
                        live.update(
                            f"recording {out}: {stats.messages} messages, "
                            f"{stats.bytes_written / 1e6:.2f} MB, "
                            f"{stats.messages / max(elapsed, 1e-9):.1f} msg/s, {elapsed:.0f} s"
                        )
                        if (duration and elapsed >= duration) or recorder.full.is_set():
                            break
            finally:
                recorder.close()
            stats = recorder.stats
            console.print(f"recorded {stats.messages} messages on {len(stats.per_port)} ports into {out}")
            for port, n in sorted(stats.per_port.items()):
                console.print(f"  {port:<40} {n}")
            if stats.rejected:
                console.print(f"  {stats.rejected} samples were not tactile-mw frames and were skipped")
            if stats.view_errors:
                console.print(f"  {stats.view_errors} samples got no heat map (or other view); see the log")


@network_options
def play_command(
    recording: Annotated[Path, typer.Argument(help="the .mcap file to replay", exists=True, dir_okay=False)],
    rate: Annotated[float, typer.Option("--rate", help="speed factor on the original timing")] = 1.0,
    fast: Annotated[bool, typer.Option("--fast", help="as fast as possible")] = False,
    loop: Annotated[bool, typer.Option("--loop", help="start again at the end, until Ctrl-C")] = False,
    remap: Annotated[list[str] | None, typer.Option("--remap", help="OLD=NEW port name (repeatable)")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress line")] = False,
    *,
    network: NetworkConfig,
) -> None:
    """Republish a recording with its original timing, --rate, or --fast; --loop; --remap ports."""
    mapping: dict[str, str] = {}
    for item in remap or []:
        old, sep, new = item.partition("=")
        if not sep:
            raise typer.BadParameter(f"--remap {item!r} must look like /old/port=/new/port")
        mapping[old] = new
    if rate <= 0:
        raise typer.BadParameter("--rate must be positive")
    stop = threading.Event()
    with stop_signals(lambda _signum: stop.set()), user_errors():
        if not recording.suffix == ".mcap":
            raise ConfigError(f"{recording} is not an .mcap recording")
        with Node("_tmw_play", network, announce=False) as node:
            shown = [0]
            with Live(
                console=Console(stderr=True, quiet=quiet), refresh_per_second=4, transient=True
            ) as live:

                def progress(item: Recorded) -> None:
                    shown[0] += 1
                    live.update(f"playing {recording}: {shown[0]} messages, last on {item.port}")

                sent = play(
                    node,
                    recording,
                    rate=None if fast else rate,
                    loop=loop,
                    remap=mapping,
                    stop=stop,
                    on_message=progress,
                )
        console.print(f"played {sent} messages from {recording}")


@recording_app.command("recover")
def recover_command(
    recording: Annotated[
        Path, typer.Argument(help="a recording cut short (kill -9, power loss)", exists=True, dir_okay=False)
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="the complete file to write (default: NAME.recovered.mcap)"),
    ] = None,
) -> None:
    """Rewrite a recording that has no summary (its recorder was killed) as a complete, indexed file."""
    with user_errors():
        target = out if out is not None else recording.with_name(f"{recording.stem}.recovered.mcap")
        if target.resolve() == recording.resolve():
            raise ConfigError(f"--out {target} is the recording itself; name another file")
        if is_complete(recording):
            typer.echo(f"{recording} is complete (it has its summary and index): nothing to recover")
            return
        recovery = recover(recording, target)
    lost = (
        f"; {recovery.orphans} messages of channels lost in the cut were left out" if recovery.orphans else ""
    )
    typer.echo(
        f"recovered {recovery.messages} messages on {recovery.channels} channels from {recording} "
        f"into {recovery.out} (what was not yet flushed when it was cut is lost){lost}"
    )


@recording_app.command("info")
def info_command(
    recording: Annotated[Path, typer.Argument(help="an MCAP recording", exists=True, dir_okay=False)],
    as_json: Annotated[bool, typer.Option("--json", help="machine-readable JSON output")] = False,
) -> None:
    """What a recording holds: channels, message counts, rates, duration and metadata (like ros2 bag info)."""
    with user_errors():
        summary = summarize(recording)
    if as_json:
        data = {
            "path": str(summary.path),
            "size_bytes": summary.size_bytes,
            "complete": summary.complete,
            "messages": summary.messages,
            "start_ns": summary.start_ns,
            "end_ns": summary.end_ns,
            "duration_s": summary.duration_s,
            "channels": [vars(c) for c in summary.channels],
            "metadata": summary.metadata,
        }
        typer.echo(json.dumps(data, indent=2))
        return
    state = "complete (indexed)" if summary.complete else "cut short: no index (`tmw recording recover` it)"
    typer.echo(f"file:      {summary.path} ({summary.size_bytes / 1e6:.2f} MB, {state})")
    typer.echo(f"duration:  {summary.duration_s:.3f} s")
    if summary.start_ns is not None and summary.end_ns is not None:
        start = datetime.fromtimestamp(summary.start_ns / 1e9, tz=UTC).isoformat(timespec="milliseconds")
        end = datetime.fromtimestamp(summary.end_ns / 1e9, tz=UTC).isoformat(timespec="milliseconds")
        typer.echo(f"start:     {start}\nend:       {end}")
    typer.echo(f"messages:  {summary.messages}")
    typer.echo(f"channels:  {len(summary.channels)}")
    width = max((len(c.topic) for c in summary.channels), default=5)
    for channel in summary.channels:
        span = (
            (channel.last_ns - channel.first_ns) / 1e9
            if channel.first_ns is not None and channel.last_ns is not None
            else 0.0
        )
        rate = (
            f"{(channel.messages - 1) / span:8.2f} Hz"
            if channel.messages > 1 and span > 0
            else "        -   "
        )
        view = f"  (view of {channel.view_of})" if channel.view_of else ""
        typer.echo(f"  {channel.topic:<{width}}  {channel.messages:>7} msgs  {rate}  {channel.schema}{view}")
    if summary.metadata:
        typer.echo("metadata:  " + ", ".join(sorted(summary.metadata)))
