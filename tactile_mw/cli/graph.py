"""``tmw graph``: the module graph of an application file, or of a running namespace (``--live``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tactile_mw.cli.common import network_options, user_errors
from tactile_mw.cli.introspection import tool_node
from tactile_mw.cli.run import Sets
from tactile_mw.discovery import list_alive
from tactile_mw.errors import ConfigError
from tactile_mw.network import NetworkConfig
from tactile_mw.wiring import Graph, app_graph, draw_graph, graph_text, live_graph


@network_options
def graph_command(
    app_file: Annotated[
        Path | None,
        typer.Argument(help="application YAML (see configs/); omit with --live", exists=True, dir_okay=False),
    ] = None,
    sets: Sets = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="draw the graph into this .png or .svg file as well")
    ] = None,
    live: Annotated[
        bool, typer.Option("--live", help="the graph of the modules alive in --namespace, from discovery")
    ] = False,
    timeout: Annotated[float, typer.Option("--timeout", help="seconds to wait for discovery (--live)")] = 2.0,
    *,
    network: NetworkConfig,
) -> None:
    """Show who reads whom: each connection from an output (or service) to the input (or client) that
    reads it, checked as `tmw launch --check` checks them; with --out, also drawn into a PNG or SVG."""
    from tactile_mw.launcher import load_application

    with user_errors():
        graph: Graph
        if live:
            if app_file is not None:
                raise ConfigError("give an application file or --live, not both")
            with tool_node(network) as node:
                alive = list_alive(node.session, node.namespace, timeout=timeout)
            if not alive:
                raise ConfigError(
                    f"no module is alive in namespace {network.namespace!r}: start the application, or "
                    "pass its --namespace (`tmw list` shows every namespace)"
                )
            graph = live_graph(alive, f"namespace {network.namespace}")
        else:
            if app_file is None:
                raise ConfigError("name an application file (tmw graph configs/APP.yaml), or pass --live")
            graph = app_graph(load_application(app_file, sets or []))
        for line in graph_text(graph):
            typer.echo(line)
        if out is not None:
            typer.echo(f"drawn into {draw_graph(graph, out)}")


def acl_command(
    app_file: Annotated[
        Path,
        typer.Argument(help="application YAML with its modules placed on hosts", exists=True, dir_okay=False),
    ],
    sets: Sets = None,
    login: Annotated[
        list[str] | None,
        typer.Option("--login", help="HOST=LOGIN: the login (and certificate name) of a host's machine"),
    ] = None,
    operator: Annotated[
        str | None,
        typer.Option(
            "--operator", help="the host whose login may send every command (default: the router's)"
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="write the section into this file too")] = None,
) -> None:
    """Print the secured router's access_control section for an application: each host's login may
    publish, serve, announce and call only what its modules do (see docs/operations.md)."""
    import yaml

    from tactile_mw.acl import access_control
    from tactile_mw.launcher import load_application

    with user_errors():
        logins = {}
        for item in login or []:
            host, sep, name = item.partition("=")
            if not sep or not host or not name:
                raise ConfigError(f"--login {item!r}: write HOST=LOGIN, e.g. --login A=controller")
            logins[host] = name
        section = access_control(load_application(app_file, sets or []), logins, operator)
    text = yaml.safe_dump({"access_control": section}, sort_keys=False)
    typer.echo(text, nl=False)
    if out is not None:
        out.write_text(text)
