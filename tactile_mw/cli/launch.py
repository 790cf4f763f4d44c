"""``tmw launch``: run an application file across processes (and, with --host, across machines)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from tactile_mw.cli.common import setup_logging, user_errors
from tactile_mw.cli.run import Sets
from tactile_mw.launcher import LOCAL, Launcher, check_application, load_application


def launch_command(
    app_file: Annotated[
        Path, typer.Argument(help="application YAML (see configs/)", exists=True, dir_okay=False)
    ],
    sets: Sets = None,
    host: Annotated[str, typer.Option("--host", help="start only the modules placed on this host")] = LOCAL,
    out: Annotated[
        Path | None, typer.Option("--out", help="output folder, passed to the app as ${out}")
    ] = None,
    record: Annotated[
        Path | None, typer.Option("--record", help="record every port of the run into this .mcap file")
    ] = None,
    log_level: Annotated[str, typer.Option("--log-level", help="the launcher's own log level")] = "warning",
    check: Annotated[
        bool,
        typer.Option(
            "--check", help="validate the application, overrides and every module config; start nothing"
        ),
    ] = False,
) -> None:
    """Start every module of an application as its own process; Ctrl-C stops them all."""
    setup_logging(log_level)
    params = {"out": str(out.resolve())} if out is not None else None
    if check:
        with user_errors():
            app = load_application(app_file, sets or [], params, host=host)
            Launcher(app, host)  # the host and its network, as a launch would check them
            summary = check_application(app)
        typer.echo(f"OK: {app_file}: {summary[0]}")
        for line in summary[1:]:
            typer.echo(line)
        raise typer.Exit(code=0)
    started = time.time()
    with user_errors():
        app = load_application(app_file, sets or [], params, host=host)
        launcher = Launcher(
            app,
            host,
            record=record,
            app_file=app_file,
            overrides=sets or [],
            log_dir=out.resolve() / "logs" if out is not None else None,
        )
        code = launcher.run()
    results = Path(str(app.params.get("out", ""))) / "results.json"
    if "out" in app.params and results.is_file() and results.stat().st_mtime >= started:
        for line in results_summary(results):
            typer.echo(line)
    raise typer.Exit(code=code)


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
        )
    typer.echo(f"{len(rows)} runs; table in {out / 'sweep.md'}")
    if any(row["exit_code"] != 0 for row in rows):
        raise typer.Exit(code=1)
