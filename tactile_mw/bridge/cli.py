"""``tmw bridge yarp MAPPING.yaml``: YARP ports mirrored into tactile-mw ports and back."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tactile_mw.cli.common import (
    LogLevel,
    import_message_packages,
    network_options,
    setup_logging,
    user_errors,
)
from tactile_mw.network import NetworkConfig
from tactile_mw.signals import stop_signals

bridge_app = typer.Typer(
    help="Mirror another middleware's ports into tactile-mw ports and back.", no_args_is_help=True
)


@bridge_app.command("yarp")
@network_options
def yarp_command(
    mapping_file: Annotated[
        Path,
        typer.Argument(help="YAML mapping of the links (see docs/hardware.md)", exists=True, dir_okay=False),
    ],
    log_level: LogLevel = "info",
    *,
    network: NetworkConfig,
) -> None:
    """Run a YARP bridge until Ctrl-C: each link of the mapping mirrors one YARP port one way."""
    setup_logging(log_level)
    with user_errors():
        from tactile_mw.bridge.mapping import load_mapping
        from tactile_mw.bridge.yarp_bridge import YarpBridge

        import_message_packages()
        bridge = YarpBridge(load_mapping(mapping_file), network)

        with stop_signals(lambda _signum: bridge.stop()):
            bridge.run(ready=typer.echo)
        for port, counts in bridge.status().items():
            typer.echo(f"{port}: {counts}")
