"""The `activescout` command: typer commands, a thin layer over the library."""
