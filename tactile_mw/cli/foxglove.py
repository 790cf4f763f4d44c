"""``tmw foxglove``: serve every port of a namespace live to Foxglove (or Lichtblick) over WebSocket."""

from __future__ import annotations

import threading
from typing import Annotated

import typer
from rich.console import Console

from tactile_mw.cli.common import import_message_packages, network_options, user_errors
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.signals import stop_signals
from tactile_mw.views import ChannelSpec

console = Console(stderr=True, soft_wrap=True)  # whole lines: scripts grep them


@network_options
def foxglove_command(
    ports: Annotated[list[str] | None, typer.Argument(help="ports to serve (default: every port)")] = None,
    port: Annotated[int, typer.Option("--port", help="WebSocket port (0: any free one)")] = 8765,
    host: Annotated[
        str, typer.Option("--host", help="address to bind; 0.0.0.0 serves other machines too")
    ] = "127.0.0.1",
    *,
    network: NetworkConfig,
) -> None:
    """Serve ports live over the Foxglove WebSocket protocol until Ctrl-C; open ws://HOST:PORT in Foxglove."""
    from tactile_mw.bridge.foxglove import FoxgloveBridge

    import_message_packages()  # known types get their channels (and heat maps) before their first sample
    stop = threading.Event()
    with (
        stop_signals(lambda _signum: stop.set()),
        user_errors(),
        Node("_tmw_foxglove", network, announce=False) as node,
    ):
        bridge = FoxgloveBridge(node, host=host, port=port, ports=ports or None)
        try:

            def advertised(spec: ChannelSpec) -> None:
                console.print(f"channel {spec.topic} ({spec.schema_name})")

            bridge.on_new_channel(advertised)
            # The one line scripts wait for: the port actually bound (--port 0 picks one).
            console.print(
                f"serving namespace {network.namespace} on ws://{host}:{bridge.port} "
                "(Foxglove: Open connection > Foxglove WebSocket)"
            )
            stop.wait()
        finally:
            bridge.close()
        stats = bridge.stats
        console.print(f"forwarded {stats.forwarded} samples from {len(stats.per_port)} ports")
        if stats.rejected:
            console.print(f"  {stats.rejected} samples were not tactile-mw frames and were skipped")
        if stats.dropped:
            console.print(f"  {stats.dropped} samples were dropped: the bridge fell behind")
