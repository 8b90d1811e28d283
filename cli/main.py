"""Entry point: registers every subcommand and turns bad input into one clear line."""

from __future__ import annotations

import sys

import typer
from typer.core import TyperGroup

from activescout import __version__
from activescout.errors import UserError

#: What a value of each parsed type must be, by the type of its parsing error
#: (``int_parsing`` -> ``int``).
KINDS = {"int": "a whole number", "float": "a number", "bool": "true or false"}


class OneLineErrors(TyperGroup):
    """The command group: an option value of the wrong type (``--scouts 1.5``, ``--seed
    x``, any int, float or bool option of any command) is a UserError, one ``error:``
    line and exit 2 like every other bad value, not typer's usage box."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except typer.BadParameter as exc:
            message = bad_value_message(exc)
            if message is None:  # not a value typer could not parse (a missing option)
                raise
            raise UserError(message) from exc


def bad_value_message(exc: typer.BadParameter) -> str | None:
    """``--scouts must be a whole number, got '1.5'`` (the option, what it takes, the
    value given), from the parser's error under typer's; None for any other error."""
    option = max(getattr(exc.param, "opts", None) or [""], key=len)
    errors = getattr(exc.__cause__, "errors", lambda: [])()
    if not option or not errors or not isinstance(errors[0], dict) or "input" not in errors[0]:
        return None
    kind = KINDS.get(str(errors[0].get("type", "")).split("_")[0])
    said = str(errors[0].get("msg", exc.message)).split(",")[0]  # "Input should be ..."
    what = f"must be {kind}" if kind else said.replace("Input should be", "must be", 1)
    return f"{option} {what}, got {errors[0]['input']!r}"


app = typer.Typer(
    name="activescout",
    cls=OneLineErrors,
    help="Active Scout: track ground targets in OpenStreetMap cities with an online NeRF "
    "and mutual information.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Help texts are rich markup (typer's default with rich installed; said here because
    # every command's texts depend on it): a literal bracket is escaped, as cli/notes.py does,
    # or rich reads it as a style tag and drops it.
    rich_markup_mode="rich",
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
