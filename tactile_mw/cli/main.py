"""The ``tmw`` command: one file per command group, joined here.

Groups that live outside the middleware (it knows nothing of touch) register a ``typer.Typer`` under the
entry-point group ``tactile_mw.commands``; each is mounted as a sub-command.
"""

from __future__ import annotations

import sys
from importlib.metadata import entry_points

import typer

from tactile_mw.bridge.cli import bridge_app
from tactile_mw.cli import tools
from tactile_mw.cli.certs import certs_app
from tactile_mw.cli.launch import launch_command, sweep_command
from tactile_mw.cli.record import play_command, record_command
from tactile_mw.cli.run import router_command, run_command

app = typer.Typer(
    name="tmw",
    help="tactile-mw: ports, modules and applications over Zenoh. Start with `tmw router` and `tmw run`.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

app.command("run")(run_command)
app.command("router")(router_command)
app.command("launch")(launch_command)
app.command("sweep")(sweep_command)
app.command("list")(tools.list_command)
app.command("echo")(tools.echo_command)
app.command("hz")(tools.hz_command)
app.command("pub")(tools.pub_command)
app.command("rpc")(tools.rpc_command)
app.command("describe")(tools.describe_command)
app.command("record")(record_command)
app.command("play")(play_command)
app.add_typer(certs_app, name="certs")
app.add_typer(bridge_app, name="bridge")


def _mount_plugins(argv: list[str]) -> None:
    """Mount plug-in groups; only the one asked for when a command is named, to keep start-up quick."""
    wanted = next((a for a in argv if not a.startswith("-")), None)
    if wanted in {command.name for command in app.registered_commands}:
        return
    for ep in entry_points(group="tactile_mw.commands"):
        try:
            sub = ep.load()
        except (ImportError, AttributeError) as exc:
            # One broken plug-in must not take the whole CLI down.
            print(f"tmw: command group {ep.name!r} unavailable ({exc})", file=sys.stderr)
            continue
        app.add_typer(sub, name=ep.name)


def main() -> None:
    _mount_plugins(sys.argv[1:])
    app()


if __name__ == "__main__":
    main()
