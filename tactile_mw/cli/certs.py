"""``tmw certs``: a test certificate authority, host certificates and passwords for the secured profile."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tactile_mw.cli.common import user_errors

certs_app = typer.Typer(
    name="certs",
    help="Make a test CA, host certificates and passwords for configs/network/secure-*.yaml.",
    no_args_is_help=True,
)


@certs_app.command("create")
def create_command(
    folder: Annotated[Path, typer.Argument(help="where to write them, e.g. /etc/tmw/certs", file_okay=False)],
    certs: Annotated[
        list[str] | None,
        typer.Argument(
            help="certificates to issue: NAME or NAME=ADDR,ADDR (IP addresses or DNS names the name's "
            "endpoints are dialled at), e.g. router=10.77.0.1 controller robot"
        ),
    ] = None,
    users: Annotated[
        list[str] | None,
        typer.Option("--user", "-u", help="a user to give a password (repeatable)"),
    ] = None,
    days: Annotated[int, typer.Option("--days", help="validity in days")] = 365,
) -> None:
    """Make (or reuse) FOLDER/ca.pem, then NAME.pem/NAME.key per certificate and passwords per user."""
    from tactile_mw.certs import create_bundle

    with user_errors():
        written = create_bundle(folder, certs or [], users or [], days=days)
    for path in written:
        typer.echo(str(path))
    if not written:
        typer.echo(f"nothing to do: {folder} has a CA already; name certificates or --user to add")


@certs_app.command("show")
def show_command(
    cert: Annotated[Path, typer.Argument(help="a PEM certificate", exists=True, dir_okay=False)],
) -> None:
    """Print a certificate's common name, addresses, issuer and validity."""
    from cryptography import x509

    from tactile_mw.errors import ConfigError

    with user_errors():
        try:
            parsed = x509.load_pem_x509_certificate(cert.read_bytes())
        except ValueError:
            raise ConfigError(f"{cert} is not a PEM certificate") from None
    try:
        alt = parsed.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        names = ", ".join(str(n.value) for n in alt)
    except x509.ExtensionNotFound:
        names = "-"
    typer.echo(f"subject   {parsed.subject.rfc4514_string()}")
    typer.echo(f"addresses {names}")
    typer.echo(f"issuer    {parsed.issuer.rfc4514_string()}")
    typer.echo(f"valid     {parsed.not_valid_before_utc:%Y-%m-%d} to {parsed.not_valid_after_utc:%Y-%m-%d}")
