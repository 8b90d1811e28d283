"""The table of subcommand modules: each has ``register(app)`` adding its commands."""

from __future__ import annotations

import importlib

import typer

MODULES = [
    "cli.maps_cmd",
    "cli.fetch_map",
    "cli.run",
    "cli.report",
    "cli.recover",
    "cli.sweep",
    "cli.render",
    "cli.nerf_fit",
]


def register_all(app: typer.Typer) -> None:
    for module in MODULES:
        importlib.import_module(module).register(app)
