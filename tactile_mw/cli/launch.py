"""``tmw launch``: run an application file across processes (and, with --host, across machines)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from tactile_mw.application import LOCAL, Application
from tactile_mw.cli.common import network_from, setup_logging, user_errors
from tactile_mw.cli.run import Sets
from tactile_mw.launcher import (
    Launcher,
    check_application,
    isolate,
    load_application,
    new_launch_id,
)


def launch_command(
    app_file: Annotated[
        Path, typer.Argument(help="application YAML (see configs/)", exists=True, dir_okay=False)
    ],
    sets: Sets = None,
    host: Annotated[
        str | None,
        typer.Option("--host", help="start only the modules placed on this host (one launcher per host)"),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="output folder, passed to the app as ${out}")
    ] = None,
    record: Annotated[
        Path | None, typer.Option("--record", help="record every port of the run into this .mcap file")
    ] = None,
    log_level: Annotated[str, typer.Option("--log-level", help="the launcher's own log level")] = "warning",
    network_file: Annotated[
        Path | None,
        typer.Option(
            "--network",
            help="this machine's profile, to reach the hub and the daemons of a multi-host launch",
            exists=True,
            dir_okay=False,
        ),
    ] = None,
    shared: Annotated[
        bool,
        typer.Option(
            "--shared", help="use the application's router and namespace as they are, even when taken"
        ),
    ] = False,
    check: Annotated[
        bool,
        typer.Option(
            "--check", help="validate the application, overrides and every module config; start nothing"
        ),
    ] = False,
) -> None:
    """Start every module of an application as its own process; Ctrl-C stops them all.

    Modules placed on other hosts (``host:``) start through those hosts' daemons (``tmw daemon``).
    """
    setup_logging(log_level)
    params = {"out": str(out.resolve())} if out is not None else None
    if check:
        with user_errors():
            app = load_application(app_file, sets or [], params, host=host or LOCAL)
            make_launcher(app, host)  # the host and its network, as a launch would check them
            summary = check_application(app)
        typer.echo(f"OK: {app_file}: {summary[0]}")
        for line in summary[1:]:
            typer.echo(line)
        raise typer.Exit(code=0)
    started = time.time()
    with user_errors():
        app = load_application(app_file, sets or [], params, host=host or LOCAL)
        launch_id = new_launch_id()
        everywhere = spans_hosts(app, host)
        notes = []
        if host is None and not shared:
            notes = isolate(app, launch_id, sets or [], everywhere=everywhere)
        launcher = make_launcher(
            app,
            host,
            record=record,
            app_file=app_file,
            overrides=sets or [],
            log_dir=out.resolve() / "logs" if out is not None else None,
            network=network_from(network_file) if network_file is not None else None,
            launch_id=launch_id,
        )
        if host is None:
            router = f", router {', '.join(app.router.listen)}" if app.router is not None else ""
            launcher.say(f"launch {launch_id}: namespace {launcher.network.namespace}{router}")
        for note in notes:
            launcher.say(note)
        code = launcher.run()
    results = Path(str(app.params.get("out", ""))) / "results.json"
    if "out" in app.params and results.is_file() and results.stat().st_mtime >= started:
        for line in results_summary(results):
            typer.echo(line)
    raise typer.Exit(code=code)


def spans_hosts(app: Application, host: str | None) -> bool:
    """Whether a launch without ``--host`` runs modules on other hosts (through their daemons)."""
    return host is None and any(entry.host != LOCAL for entry in app.modules.values())


def make_launcher(app: Application, host: str | None, **options: Any) -> Launcher:
    """The launcher of ``tmw launch``: one host's share with ``--host``, else the whole application."""
    return Launcher(app, host or LOCAL, everywhere=spans_hosts(app, host), **options)


#: The headline figures of a run's results, in the order shown at the end of a launch.
HEADLINE = ("completed", "reason", "angle_error_deg", "position_error_mm", "reaction_time_taps", "total_taps")


def results_summary(path: Path) -> list[str]:
    """A short table of the headline figures of ``results.json`` (those it has); empty if unreadable."""
    try:
        results = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(results, dict):
        return []
    rows = [(key, results[key]) for key in HEADLINE if key in results]
    if not rows:
        return []
    width = max(len(key) for key, _ in rows)
    lines = [f"results ({path}):"]
    for key, value in rows:
        shown = f"{value:.3g}" if isinstance(value, float) else "-" if value is None else str(value)
        lines.append(f"  {key:<{width}}  {shown}")
    return lines


def sweep_command(
    app_file: Annotated[
        Path,
        typer.Argument(help="application YAML that writes ${out}/results.json", exists=True, dir_okay=False),
    ],
    vary: Annotated[list[str], typer.Option("--vary", help="key=v1,v2,... (repeatable: every combination)")],
    out: Annotated[Path, typer.Option("--out", help="folder for the runs, sweep.json and sweep.md")],
    sets: Sets = None,
    timeout_s: Annotated[float, typer.Option("--timeout", help="seconds allowed per run")] = 600,
    plot: Annotated[
        str, typer.Option("--plot", help="comma-separated result fields to plot against the last --vary key")
    ] = "",
    parallel: Annotated[int, typer.Option("--parallel", help="how many runs go at once", min=1)] = 1,
    hosts: Annotated[
        str,
        typer.Option(
            "--hosts", help="comma-separated hosts: run k goes wholly on host k mod N, through its daemon"
        ),
    ] = "",
    network_file: Annotated[
        Path | None,
        typer.Option(
            "--network",
            help="this machine's profile for the launches (tmw launch --network)",
            exists=True,
            dir_okay=False,
        ),
    ] = None,
) -> None:
    """Launch an application once per combination of parameters and tabulate the results."""
    from tactile_mw.sweep import parse_vary, sweep

    with user_errors():
        grid = parse_vary(vary)
        rows = sweep(
            app_file,
            grid,
            out,
            sets or [],
            timeout_s=timeout_s,
            on_run=lambda name, code: typer.echo(f"{name}: {'done' if code == 0 else f'failed ({code})'}"),
            plot=[m for m in plot.split(",") if m],
            parallel=parallel,
            hosts=[h for h in hosts.split(",") if h],
            network=network_file,
        )
    typer.echo(f"{len(rows)} runs; table in {out / 'sweep.md'}")
    if any(row["exit_code"] != 0 for row in rows):
        raise typer.Exit(code=1)
