"""Measuring a port's traffic, like ``ros2 topic hz/bw/delay/info``: ``tmw hz``, ``bw``, ``delay``, ``info``.

``hz``, ``bw`` and ``delay`` report once a second over a window of the latest samples, and once more at
the end; ``--duration`` and ``--count`` bound them, ``--json`` prints each report as one JSON line.
"""

from __future__ import annotations

import itertools
import json
import math
import statistics
import time
from collections import deque
from collections.abc import Callable
from typing import Annotated, Any, ClassVar

import typer

from tactile_mw.cli.common import network_options, user_errors
from tactile_mw.cli.introspection import (
    Arrival,
    JsonFlag,
    PortArgument,
    PortTimeout,
    PortTraffic,
    port_wait,
    tool_node,
)
from tactile_mw.discovery import AliveTokens, list_alive, merge_alive, port_users
from tactile_mw.errors import DecodeError
from tactile_mw.messages import decode_frame
from tactile_mw.network import NetworkConfig

Window = Annotated[int, typer.Option("--window", "-w", help="samples in the window each report covers")]
Duration = Annotated[float, typer.Option("--duration", help="stop after S seconds (0: never)")]
Count = Annotated[int, typer.Option("--count", "-n", help="stop after N samples (0: never)")]


class Meter:
    """One measure over a window of the latest samples: ``add`` each one, ``summary`` when reporting."""

    payloads: ClassVar[bool] = False

    def __init__(self, window: int) -> None:
        self.window = max(window, 2)

    def add(self, arrival: Arrival) -> None:
        raise NotImplementedError

    def summary(self) -> dict[str, Any]:
        raise NotImplementedError

    def text(self, port: str, summary: dict[str, Any]) -> str:
        raise NotImplementedError


class RateMeter(Meter):
    def __init__(self, window: int) -> None:
        super().__init__(window)
        self.times: deque[float] = deque(maxlen=self.window)

    def add(self, arrival: Arrival) -> None:
        self.times.append(arrival.monotonic)

    def summary(self) -> dict[str, Any]:
        gaps = [b - a for a, b in itertools.pairwise(self.times)]
        if not gaps or sum(gaps) <= 0:
            return {"rate_hz": None, "window": len(self.times)}
        return {
            "rate_hz": 1.0 / statistics.fmean(gaps),
            "min_ms": min(gaps) * 1e3,
            "max_ms": max(gaps) * 1e3,
            "std_ms": statistics.pstdev(gaps) * 1e3,
            "window": len(self.times),
        }

    def text(self, port: str, summary: dict[str, Any]) -> str:
        if summary["rate_hz"] is None:
            return f"{port}: no messages yet"
        return (
            f"{port}: {summary['rate_hz']:8.2f} Hz  min {summary['min_ms']:.2f} ms"
            f"  max {summary['max_ms']:.2f} ms  std {summary['std_ms']:.2f} ms  window {summary['window']}"
        )


def _size(n: float) -> str:
    if n < 1e3:
        return f"{n:.0f} B"
    if n < 1e6:
        return f"{n / 1e3:.2f} kB"
    return f"{n / 1e6:.2f} MB"


class BandwidthMeter(Meter):
    def __init__(self, window: int) -> None:
        super().__init__(window)
        self.samples: deque[tuple[float, int]] = deque(maxlen=self.window)

    def add(self, arrival: Arrival) -> None:
        self.samples.append((arrival.monotonic, arrival.size))

    def summary(self) -> dict[str, Any]:
        if not self.samples:
            return {"bytes_per_s": None, "mean_bytes": None, "window": 0}
        sizes = [size for _, size in self.samples]
        span = self.samples[-1][0] - self.samples[0][0]
        return {
            # The bytes after the first sample, over the time since it: the first opens the window.
            "bytes_per_s": sum(sizes[1:]) / span if span > 0 else None,
            "mean_bytes": statistics.fmean(sizes),
            "min_bytes": min(sizes),
            "max_bytes": max(sizes),
            "window": len(sizes),
        }

    def text(self, port: str, summary: dict[str, Any]) -> str:
        if summary["mean_bytes"] is None:
            return f"{port}: no messages yet"
        rate = (
            "? B/s (one sample)" if summary["bytes_per_s"] is None else f"{_size(summary['bytes_per_s'])}/s"
        )
        return (
            f"{port}: {rate}  mean {_size(summary['mean_bytes'])}  min {_size(summary['min_bytes'])}"
            f"  max {_size(summary['max_bytes'])}  window {summary['window']}"
        )


class DelayMeter(Meter):
    """Now minus the frame's stamp (the publisher's wall clock): across hosts it needs synchronised clocks."""

    payloads = True

    def __init__(self, window: int) -> None:
        super().__init__(window)
        self.delays: deque[float] = deque(maxlen=self.window)
        self.unstamped = 0
        self.rejected = 0

    def add(self, arrival: Arrival) -> None:
        try:
            stamp = decode_frame(arrival.payload or b"").stamp
        except DecodeError:
            self.rejected += 1
            return
        if stamp <= 0:
            self.unstamped += 1
            return
        self.delays.append(arrival.wall - stamp)

    def summary(self) -> dict[str, Any]:
        counts = {"window": len(self.delays), "unstamped": self.unstamped, "rejected": self.rejected}
        if not self.delays:
            return {"median_ms": None, **counts}
        return {
            "median_ms": statistics.median(self.delays) * 1e3,
            "min_ms": min(self.delays) * 1e3,
            "max_ms": max(self.delays) * 1e3,
            **counts,
        }

    def text(self, port: str, summary: dict[str, Any]) -> str:
        extra = "".join(f"  ({summary[k]} {k})" for k in ("unstamped", "rejected") if summary[k])
        if summary["median_ms"] is None:
            return f"{port}: no stamped messages yet{extra}"
        return (
            f"{port}: delay median {summary['median_ms']:.2f} ms  min {summary['min_ms']:.2f} ms"
            f"  max {summary['max_ms']:.2f} ms  window {summary['window']}{extra}"
        )


def _measure(
    meter: Meter,
    port: str,
    network: NetworkConfig,
    *,
    duration: float,
    count: int,
    timeout: float | None,
    as_json: bool,
) -> None:
    """Feed ``meter`` from the port and report once a second, and at the end, until duration or count."""

    def report(dropped: int) -> None:
        summary = {**meter.summary(), **({"dropped": dropped} if dropped else {})}
        if as_json:
            typer.echo(json.dumps({"port": port, **summary}))
            return
        lost = f"  ({dropped} dropped: this terminal could not keep up)" if dropped else ""
        typer.echo(meter.text(port, summary) + lost)

    with (
        user_errors(),
        tool_node(network) as node,
        PortTraffic(node, port, payloads=meter.payloads) as traffic,
    ):
        end = time.monotonic() + duration if duration > 0 else math.inf
        received = fresh = reports = 0
        try:
            traffic.wait_published(port_wait(timeout, duration))
            next_report = time.monotonic() + 1.0
            while time.monotonic() < end and (count == 0 or received < count):
                arrival = traffic.next(min(next_report, end) - time.monotonic())
                if arrival is not None:
                    meter.add(arrival)
                    received += 1
                    fresh += 1
                if time.monotonic() >= next_report:
                    report(traffic.dropped)
                    reports += 1
                    fresh = 0
                    next_report += 1.0
        except KeyboardInterrupt:
            pass
        if fresh or not reports:
            report(traffic.dropped)


def _meter_command(meter: type[Meter], help_text: str) -> Callable[..., None]:
    """A command that runs ``meter`` on a port: hz, bw and delay differ in their meter alone."""

    def command(
        port: PortArgument,
        window: Window = 100,
        duration: Duration = 0,
        count: Count = 0,
        timeout: PortTimeout = None,
        as_json: JsonFlag = False,
        *,
        network: NetworkConfig,
    ) -> None:
        _measure(
            meter(window), port, network, duration=duration, count=count, timeout=timeout, as_json=as_json
        )

    command.__doc__ = help_text
    return network_options(command)


hz_command = _meter_command(RateMeter, "Print the rate at which samples arrive on a port, once a second.")
bw_command = _meter_command(
    BandwidthMeter, "Print the bandwidth a port uses (bytes per second, message sizes), once a second."
)
delay_command = _meter_command(
    DelayMeter,
    "Print how old samples are when they arrive (now minus their stamp), once a second.\n\n"
    "Stamps are the publisher's wall clock: across machines the figure includes their clocks' offset.",
)


@network_options
def info_command(
    port: PortArgument,
    duration: Annotated[
        float, typer.Option("--duration", help="seconds over which to measure the rate")
    ] = 2.0,
    timeout: PortTimeout = None,
    as_json: JsonFlag = False,
    *,
    network: NetworkConfig,
) -> None:
    """Show a port's message type, its publishers and subscribers (from discovery, watched over the window)
    and its rate."""
    with user_errors(), tool_node(network) as node, PortTraffic(node, port, payloads=True) as traffic:
        # Open for the whole window: a node whose reply missed the query's timeout is still listed.
        watched = AliveTokens(node.session, node.namespace)
        users = port_users(
            merge_alive(list_alive(node.session, node.namespace), watched.nodes()), traffic.port
        )
        if not users.declared:
            # The watch may see a server or subscriber the query missed: that ends the wait too.
            traffic.wait_published(
                port_wait(timeout), until=lambda: port_users(watched.nodes(), traffic.port).declared
            )
            users = port_users(watched.nodes(), traffic.port)
        rate = RateMeter(window=1_000_000)
        seen_schemas: set[str] = set()
        end = time.monotonic() + (duration if not users.servers or users.publishers else 0.0)
        try:
            while (remaining := end - time.monotonic()) > 0:
                arrival = traffic.next(remaining)
                if arrival is None:
                    continue
                rate.add(arrival)
                try:
                    frame = decode_frame(arrival.payload or b"")
                    seen_schemas.add(f"{frame.schema}/{frame.version}")
                except DecodeError:
                    seen_schemas.add("(undecodable)")
        except KeyboardInterrupt:
            pass
        # Again after the window: a publisher that started meanwhile is listed too.
        users = port_users(
            merge_alive(list_alive(node.session, node.namespace), watched.nodes()), traffic.port
        )
        watched.close()
    measured = rate.summary()
    info = {
        "port": users.port,
        "namespace": network.namespace,
        "types": users.schemas or sorted(seen_schemas),
        "publishers": users.publishers,
        "subscribers": users.subscribers,
        "servers": users.servers,
        "rate_hz": measured["rate_hz"],
        "samples": len(rate.times),
        "duration_s": duration,
    }
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    unannounced = "none announced (samples come from a tool or another client)" if rate.times else "none"
    typer.echo(f"{info['port']}  (namespace {info['namespace']})")
    typer.echo(f"  type         {', '.join(info['types']) or 'unknown'}")
    typer.echo(f"  publishers   {', '.join(info['publishers']) or unannounced}")
    typer.echo(f"  subscribers  {', '.join(info['subscribers']) or 'none'}")
    if info["servers"]:
        typer.echo(f"  served by    {', '.join(info['servers'])} (`tmw rpc {info['servers'][0]} help`)")
        return
    if info["rate_hz"] is None:
        typer.echo(f"  rate         {info['samples']} samples in {duration:g} s")
    else:
        typer.echo(f"  rate         {info['rate_hz']:.2f} Hz ({info['samples']} samples in {duration:g} s)")
