"""``tmw daemon``: serve launches on this host (see ``tactile_mw.daemon``)."""

from __future__ import annotations

import signal
import threading
from typing import Annotated

import typer

from tactile_mw.cli.common import LogLevel, network_options, setup_logging, user_errors
from tactile_mw.network import NetworkConfig


@network_options
def daemon_command(
    host: Annotated[str, typer.Option("--host", help="this machine's name in application files (hosts:)")],
    log_level: LogLevel = "warning",
    *,
    network: NetworkConfig,
) -> None:
    """Start the modules `tmw launch` places on this host, from any machine; Ctrl-C stops it and them."""
    from tactile_mw.daemon import Daemon

    setup_logging(log_level)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with user_errors():
            code = Daemon(host, network).run(stop)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    raise typer.Exit(code=code)
