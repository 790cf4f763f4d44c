"""The ``tmw`` command: one file per command group, joined here.

Groups that live outside the middleware (it knows nothing of touch) register a ``typer.Typer`` under the
entry-point group ``tactile_mw.commands``; each is mounted as a sub-command.
"""

from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, entry_points, version
from pathlib import Path
from typing import Annotated

import typer

from tactile_mw.bridge.cli import bridge_app
from tactile_mw.cli import measure, tools
from tactile_mw.cli.certs import certs_app
from tactile_mw.cli.common import OneLineValueErrors
from tactile_mw.cli.daemon import daemon_command
from tactile_mw.cli.foxglove import foxglove_command
from tactile_mw.cli.graph import acl_command, graph_command
from tactile_mw.cli.launch import launch_command, sweep_command
from tactile_mw.cli.record import play_command, record_command, recording_app
from tactile_mw.cli.run import router_command, run_command

app = typer.Typer(
    name="tmw",
    cls=OneLineValueErrors,
    help="tactile-mw: ports, modules and applications over Zenoh. Start with `tmw router` and `tmw run`.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def version_text() -> str:
    """The installed version, and the git revision when running from a checkout (``+dirty`` if edited)."""
    try:
        text = f"tmw {version('tactile-mw')}"
    except PackageNotFoundError:
        text = "tmw (not installed)"
    checkout = Path(__file__).resolve().parents[2]
    if not (checkout / ".git").exists():
        return text
    try:
        revision = subprocess.run(
            ["git", "-C", str(checkout), "describe", "--always", "--dirty=+dirty", "--abbrev=10"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return text
    return f"{text} (git {revision.stdout.strip()})" if revision.returncode == 0 else text


def _print_version(asked: bool) -> None:
    if asked:
        typer.echo(version_text())
        raise typer.Exit()


@app.callback()
def _root(
    show_version: Annotated[
        bool,
        typer.Option("--version", help="print the version and exit", callback=_print_version, is_eager=True),
    ] = False,
) -> None:
    """tactile-mw: ports, modules and applications over Zenoh. Start with `tmw router` and `tmw run`."""


app.command("run")(run_command)
app.command("router")(router_command)
app.command("launch")(launch_command)
app.command("graph")(graph_command)
app.command("acl")(acl_command)
app.command("sweep")(sweep_command)
app.command("daemon")(daemon_command)
app.command("list")(tools.list_command)
app.command("echo")(tools.echo_command)
app.command("hz")(measure.hz_command)
app.command("bw")(measure.bw_command)
app.command("delay")(measure.delay_command)
app.command("info")(measure.info_command)
app.command("pub")(tools.pub_command)
app.command("rpc")(tools.rpc_command)
app.command("describe")(tools.describe_command)
app.command("modules")(tools.modules_command)
app.command("record")(record_command)
app.command("play")(play_command)
app.command("foxglove")(foxglove_command)
app.add_typer(certs_app, name="certs")
app.add_typer(recording_app, name="recording")
app.add_typer(bridge_app, name="bridge")


def _mount_plugins(argv: list[str]) -> None:
    """Mount plug-in groups; only the one asked for when a command is named, to keep start-up quick."""
    wanted = next((a for a in argv if not a.startswith("-")), None)
    if wanted in {command.name for command in app.registered_commands} or argv == ["--version"]:
        return
    for ep in entry_points(group="tactile_mw.commands"):
        try:
            sub = ep.load()
        except (ImportError, AttributeError) as exc:
            # One broken plug-in must not take the whole CLI down.
            print(f"tmw: command group {ep.name!r} unavailable ({exc})", file=sys.stderr)
            continue
        app.add_typer(sub, name=ep.name)


def _command_line() -> list[str]:
    """The words after ``tmw``: the process's own, or those the shell asks to complete (which it passes in
    the environment, so that completing a built-in command's arguments skips loading the plug-ins)."""
    if os.environ.get("_TMW_COMPLETE"):
        return (os.environ.get("COMP_WORDS") or os.environ.get("_TYPER_COMPLETE_ARGS") or "").split()[1:]
    return sys.argv[1:]


def main() -> None:
    _mount_plugins(_command_line())
    app(prog_name="tmw")  # also as `python -m tactile_mw.cli.main`, as the launcher starts its processes


if __name__ == "__main__":
    main()
