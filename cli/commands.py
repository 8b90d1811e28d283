"""The table of subcommand modules: each has ``register(app)`` adding its commands."""

from __future__ import annotations

import importlib

import typer

MODULES = [
    "activescout.cli.maps_cmd",
    "activescout.cli.fetch_map",
    "activescout.cli.run",
    "activescout.cli.report",
    "activescout.cli.recover",
    "activescout.cli.sweep",
    "activescout.cli.render",
    "activescout.cli.nerf_fit",
]


def register_all(app: typer.Typer) -> None:
    for module in MODULES:
        importlib.import_module(module).register(app)
