"""What every ``tmw`` command shares: network flags, logging, and one-line user errors."""

from __future__ import annotations

import contextlib
import functools
import inspect
import logging
import os
import sys
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from tactile_mw.config import read_yaml
from tactile_mw.errors import TmwError
from tactile_mw.network import NetworkConfig, load_network, with_files_from

NetworkFile = Annotated[
    Path | None,
    typer.Option(
        "--network",
        help="YAML file with a network profile (mode, endpoints, TLS, auth); see configs/network/",
        envvar="TMW_NETWORK",
        exists=True,
        dir_okay=False,
    ),
]
Mode = Annotated[str | None, typer.Option("--mode", "-m", help="client | peer | router", envvar="TMW_MODE")]
Connect = Annotated[
    list[str] | None,
    typer.Option("--connect", "-e", help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)"),
]
Listen = Annotated[
    list[str] | None, typer.Option("--listen", "-l", help="endpoint to listen on (repeatable)")
]
Namespace = Annotated[
    str | None,
    typer.Option("--namespace", help="key namespace shared by the application", envvar="TMW_NAMESPACE"),
]
LogLevel = Annotated[str, typer.Option("--log-level", help="debug | info | warning | error")]


def read_network_file(path: Path) -> dict[str, Any]:
    """A profile's settings, bare or under ``network:``, relative file paths taken from its folder."""
    data: dict[str, Any] = read_yaml(path)
    if isinstance(data.get("network"), dict):
        data = data["network"]
    return with_files_from(data, path.resolve().parent)


def network_from(
    network_file: Path | None,
    mode: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    namespace: str | None = None,
) -> NetworkConfig:
    """The network profile (file or default) with the command-line flags applied over it."""
    data = read_network_file(network_file) if network_file is not None else {}
    env_connect = os.environ.get("TMW_CONNECT")
    if not connect and env_connect:
        connect = [e for e in env_connect.split(",") if e]
    return load_network(data).with_overrides(mode=mode, connect=connect, listen=listen, namespace=namespace)


def network_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Give a typer command the shared network flags; it receives them resolved, as ``network``.

    Typer has no groups of options, so the flags are added to the signature typer reads, and the wrapper
    turns them into one :class:`NetworkConfig` before the command runs: a bad profile fails there, in one
    line. The command declares ``*, network: NetworkConfig`` and nothing else of the network; one that
    also declares ``namespace_given: bool`` learns whether a namespace was chosen (flag, TMW_NAMESPACE or
    profile) rather than defaulted.
    """
    own = inspect.signature(command, eval_str=True)
    if "network" not in own.parameters:
        raise TypeError(f"{command.__name__} needs a keyword-only parameter `network: NetworkConfig`")
    wants_choice = "namespace_given" in own.parameters
    flags = [
        inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=annotation)
        for name, annotation in (
            ("network_file", NetworkFile),
            ("mode", Mode),
            ("connect", Connect),
            ("listen", Listen),
            ("namespace", Namespace),
        )
    ]
    params = [p for p in own.parameters.values() if p.name not in ("network", "namespace_given")] + flags

    @functools.wraps(command)
    def with_network(
        *args: Any,
        network_file: Path | None = None,
        mode: str | None = None,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        namespace: str | None = None,
        **kwargs: Any,
    ) -> Any:
        with user_errors():
            network = network_from(network_file, mode, connect, listen, namespace)
            if wants_choice:
                kwargs["namespace_given"] = namespace is not None or (
                    network_file is not None and "namespace" in read_network_file(network_file)
                )
        return command(*args, network=network, **kwargs)

    with_network.__signature__ = own.replace(parameters=params)  # type: ignore[attr-defined]
    with_network.__annotations__ = {p.name: p.annotation for p in params}
    return with_network


def setup_logging(level: str = "info") -> None:
    numeric = logging.getLevelName(level.upper())
    if not isinstance(numeric, int):
        raise typer.BadParameter(f"unknown log level {level!r}; use debug, info, warning or error")
    logging.basicConfig(
        level=numeric,
        format="%(asctime)s.%(msecs)03d %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
    )


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn the project's errors into one line on stderr and exit code 1."""
    try:
        yield
    except TmwError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from None


class OneLineValueErrors(TyperGroup):
    """The ``tmw`` group: a bad or missing value on the command line is a user error: one line, exit 1.

    Typer checks ``exists=True`` paths, typed values and required arguments before a command runs and
    reports a failure in a multi-line box with exit code 2. Every sub-command's arguments are parsed
    inside this group's ``invoke``, so catching the error here covers every command, plug-in groups
    included. An unknown option keeps typer's usage message (with its suggestions) and exit code 2.
    """

    def invoke(self, ctx: Any) -> Any:  # typer's own click Context, which it does not export
        try:
            return super().invoke(ctx)
        except typer.BadParameter as exc:
            command = exc.ctx.command_path if exc.ctx is not None else ctx.command_path
            typer.echo(f"error: {exc.format_message().rstrip('.')}; see `{command} --help`", err=True)
            raise typer.Exit(code=1) from None


def import_message_packages() -> None:
    """Import every package that declares message types (entry points ``tactile_mw.messages``)."""
    for ep in entry_points(group="tactile_mw.messages"):
        try:
            ep.load()
        except ImportError as exc:
            logging.getLogger("tactile_mw.cli").warning(
                "message package %s failed to import: %s", ep.value, exc
            )
