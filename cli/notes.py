"""The ``[default: X]`` note of an option's help text, written once for every command.

With rich (typer's default) help texts are rich markup, where a bare bracket reads as a
style tag and is dropped, so the note's bracket is escaped; with ``TYPER_USE_RICH=0``
typer prints the text as it is, so the note is written plain.
"""

from __future__ import annotations

from typer.core import HAS_RICH

OPEN = "\\[" if HAS_RICH else "["


def default_note(value: object) -> str:
    """``[default: VALUE]``, as the help renderer at hand shows it."""
    return f"{OPEN}default: {value}]"
