"""`activescout recover`: rebuild the MCAP log of a run killed hard (no summary, no
footer) into a complete file; the cut-off original is kept beside it."""

from __future__ import annotations

from pathlib import Path

import typer


def recover(
    run_dir: Path = typer.Argument(..., help="A run folder (with episode.mcap)."),
) -> None:
    """Rebuild a hard-killed run's episode log (every whole control step) with a proper
    summary, so that every MCAP reader opens it; keeps the original as *.mcap.partial."""
    from activescout.recording.recover import recover_run

    recovered = recover_run(run_dir)
    for recovery in recovered:
        typer.echo(recovery.describe())
    if not recovered:
        typer.echo(f"{run_dir}: every MCAP log is complete; nothing to recover")


def register(app: typer.Typer) -> None:
    app.command("recover")(recover)
