"""``tmw run`` (one module in the foreground) and ``tmw router`` (a Zenoh router in Python)."""

from __future__ import annotations

import ctypes
import os
import signal
import threading
import time
from pathlib import Path
from typing import Annotated

import typer
import zenoh

from tactile_mw.cli.common import (
    Connect,
    Listen,
    LogLevel,
    NetworkFile,
    network_options,
    read_network_file,
    setup_logging,
    user_errors,
)
from tactile_mw.cli.introspection import complete_module_type
from tactile_mw.config import apply_overrides, read_yaml
from tactile_mw.launcher import read_launch_description
from tactile_mw.module import build_module
from tactile_mw.network import DEFAULT_ROUTER, NetworkConfig, load_network, open_session
from tactile_mw.signals import stop_signals
from tactile_mw.state import StateStore

PR_SET_PDEATHSIG = 1
#: How long a process may take to stop after its launcher died before it is ended outright: a recorder
#: writes its summary and index first. (A recorder once outlived 3 s: its signal handler had deadlocked,
#: see tactile_mw.signals, since fixed.)
PARENT_EXIT_GRACE_S = 10.0

Sets = Annotated[
    list[str] | None, typer.Option("--set", "-s", help="override a config value: key.sub=value (repeatable)")
]


@network_options
def run_command(
    module: Annotated[
        str,
        typer.Argument(
            help="module type (`tmw modules` lists them) or package.module:Class",
            autocompletion=complete_module_type,
        ),
    ],
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", help="YAML config of the module", exists=True, dir_okay=False),
    ] = None,
    sets: Sets = None,
    name: Annotated[str | None, typer.Option("--name", help="instance name (default: the module's)")] = None,
    parent_pid: Annotated[int | None, typer.Option("--parent-pid", hidden=True)] = None,
    state_dir: Annotated[
        Path | None,
        typer.Option(
            "--state-dir",
            help="folder of the module's checkpoint: saved there, restored from there when it holds one",
            file_okay=False,
        ),
    ] = None,
    restarts: Annotated[
        int, typer.Option("--restarts", min=0, help="how many times this module was restarted before")
    ] = 0,
    application: Annotated[
        Path | None,
        typer.Option(
            "--application", hidden=True, help="the launch description tmw launch hands its modules"
        ),
    ] = None,
    log_level: LogLevel = "info",
    *,
    network: NetworkConfig,
) -> None:
    """Run one module in the foreground until Ctrl-C, `tmw rpc NAME quit`, or it finishes."""
    setup_logging(log_level)
    if parent_pid is not None:
        exit_with_parent(parent_pid)
    with user_errors():
        data = read_yaml(config) if config is not None else {}
        data = apply_overrides(data, sets or [])
        if name is not None:
            data["name"] = name
        instance = build_module(module, data)
        if application is not None:
            instance.application = read_launch_description(application)
        state = StateStore(state_dir, restarts) if state_dir is not None or restarts else None
        code = instance.run(network, state=state)
    raise typer.Exit(code=code)


def exit_with_parent(parent_pid: int) -> None:
    """Stop this process when ``parent_pid`` (the launcher) dies, even by ``kill -9``: no orphans.

    The kernel sends SIGTERM at once where it can (``PR_SET_PDEATHSIG`` on Linux), which stops the process
    gracefully; a watcher thread also notices the parent's death and, should the graceful stop not finish
    within ``PARENT_EXIT_GRACE_S``, ends the process outright.
    """
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)
        return
    kernel_signals = False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        kernel_signals = libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM) == 0 and os.getppid() == parent_pid
    except (OSError, AttributeError):
        kernel_signals = False  # not Linux: the watcher alone

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        if not kernel_signals:
            os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(PARENT_EXIT_GRACE_S)
        os._exit(1)

    threading.Thread(target=watch, name="tmw-parent-watch", daemon=True).start()


def router_command(
    listen: Listen = None,
    network: NetworkFile = None,
    connect: Connect = None,
    log_level: LogLevel = "info",
    parent_pid: Annotated[int | None, typer.Option("--parent-pid", hidden=True)] = None,
) -> None:
    """Run a Zenoh router (no separate binary needed) until Ctrl-C; modules connect to it as clients."""
    setup_logging(log_level)
    if parent_pid is not None:
        exit_with_parent(parent_pid)
    # Zenoh's own log says why a session was refused (certificates, passwords); TMW's does not know.
    zenoh.init_log_from_env_or("warn")
    with user_errors():
        data = read_network_file(network) if network is not None else {}
        data["mode"] = "router"
        if listen:
            data["listen"] = listen
        elif not data.get("listen"):
            data["listen"] = [DEFAULT_ROUTER]
        # A router connects to nothing unless told (the model's default endpoint is a client's).
        data["connect"] = connect or data.get("connect") or []
        net = load_network(data)
        stop = threading.Event()
        with stop_signals(lambda _signum: stop.set()):
            session = open_session(net)
            try:
                listening = ", ".join(net.listen)
                typer.echo(f"router listening on {listening} (namespace-agnostic); Ctrl-C stops it")
                while not stop.wait(1.0):
                    pass
            finally:
                session.close()
