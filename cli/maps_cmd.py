"""`activescout maps`: what maps are available and built."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table


def maps() -> None:
    """List the bundled scenes and the built maps (and the folder they are built in)."""
    from activescout.maps.store import available_maps, built_maps, bundled_scenes, maps_dir

    built, bundled = set(built_maps()), bundled_scenes()
    table = Table("name", "title", "bundled", "built", caption=f"built maps: {maps_dir()}")
    for name in available_maps():
        title = bundled[name].title if name in bundled else ""
        table.add_row(name, title, "yes" if name in bundled else "", "yes" if name in built else "")
    Console().print(table)


def register(app: typer.Typer) -> None:
    app.command("maps")(maps)
