"""Entry point: registers every subcommand and turns bad input into one clear line."""

from __future__ import annotations

import sys

import typer

from activescout import __version__
from activescout.errors import UserError

app = typer.Typer(
    name="activescout",
    help="Active Scout: track ground targets in OpenStreetMap cities with an online NeRF "
    "and mutual information.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"activescout {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Active Scout command line."""


def _register() -> None:
    from activescout.cli.commands import register_all

    register_all(app)


_register()


def main() -> None:
    try:
        app()
    except UserError as exc:
        typer.secho(f"error: {exc}", fg="red", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.secho("interrupted", fg="yellow", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
