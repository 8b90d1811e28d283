"""`activescout fetch-map`: build a map from a bundled scene, a local OSM file or Overpass."""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console

from activescout.cli.notes import default_note
from activescout.errors import UserError
from activescout.maps.bbox import MAX_AREA_KM2, parse_bbox, parse_origin

if TYPE_CHECKING:
    from activescout.maps.pipeline import BuiltMap


class _Steps:
    """A spinner on the current step; each finished step stays on screen with its time."""

    def __init__(self, console: Console) -> None:
        self.console, self.step, self.started = console, "", 0.0
        self.status = console.status("")

    def __call__(self, step: str) -> None:
        self._finish()
        self.step, self.started = step, time.perf_counter()
        self.status.update(f"{step} ...")

    def _finish(self) -> None:
        if self.step:
            self.console.print(f"  [green]done[/] {self.step} "
                               f"({time.perf_counter() - self.started:.1f} s)")
        self.step = ""

    def __enter__(self) -> _Steps:
        self.status.start()
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        self.status.stop()
        if exc_type is None:
            self._finish()


def fetch_map(
    name: str = typer.Argument(None, help="Map name: a bundled scene (philly_cc, nyc_stuy), "
                               "or the name to give a map built with --osm-file / --bbox."),
    osm_file: Path = typer.Option(None, "--osm-file", help="Local .osm or .osm.pbf extract."),
    name_opt: str = typer.Option(None, "--name", help="Name of the map to build (maps/NAME/)."),
    origin: str = typer.Option(None, "--origin", help="Map origin LAT,LON in degrees. "
                               + default_note("the centre of the data")),
    bbox: str = typer.Option(None, "--bbox", help="Download the buildings in SOUTH,WEST,NORTH,"
                             "EAST (degrees) from the Overpass API."),
    overpass_url: str = typer.Option(
        None, "--overpass-url", help="Overpass API endpoint. "
        + default_note("$ACTIVESCOUT_OVERPASS_URL, else overpass-api.de")),
    max_area_km2: float = typer.Option(MAX_AREA_KM2, "--max-area-km2",
                                       help="Largest --bbox area accepted (km^2)."),
    force: bool = typer.Option(False, "--force", help="Rebuild a map that already exists."),
    preview: Path = typer.Option(None, "--preview", help="Also copy the preview picture here "
                                 "(it is always written to maps/NAME/preview.png)."),
) -> None:
    """Build a map (mesh, filter grid, ground graph, metadata) into maps/NAME/.

    Examples: `activescout fetch-map philly_cc`;
    `activescout fetch-map --osm-file city.osm.pbf --name mycity`;
    `activescout fetch-map --bbox 40.7270,-73.9840,40.7380,-73.9720 --name stuy2`.
    """
    if name and name_opt and name != name_opt:
        raise UserError(f"two names given ({name!r} and --name {name_opt!r}); give one")
    map_name = name_opt or name
    if osm_file is not None and bbox is not None:
        raise UserError("--osm-file and --bbox both given; choose one source")
    if not map_name:
        raise UserError("no map name; e.g. `activescout fetch-map philly_cc`, or "
                        "`--osm-file PATH --name NAME`, or `--bbox S,W,N,E --name NAME`")
    from activescout.maps.pipeline import (  # trimesh, osmium: on use only
        PREVIEW_FILE,
        build_from_osm_file,
        fetch_bbox,
        fetch_bundled,
    )

    lat_lon = parse_origin(origin) if origin else None
    console = Console(stderr=True)
    with _Steps(console) as steps:
        if osm_file is not None:
            built = build_from_osm_file(osm_file, map_name, origin=lat_lon, force=force,
                                        progress=steps)
        elif bbox is not None:
            south, west, north, east = parse_bbox(bbox)
            built = fetch_bbox(south, west, north, east, map_name, overpass_url=overpass_url,
                               force=force, max_area_km2=max_area_km2, origin=lat_lon,
                               progress=steps)
        else:
            if origin:
                raise UserError("--origin applies to --osm-file or --bbox; a bundled scene "
                                "has its own origin")
            built = fetch_bundled(map_name, force=force, progress=steps)
    if preview is not None:
        preview.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(built.folder / PREVIEW_FILE, preview)
    _summary(Console(), built, preview)


def _summary(console: Console, built: BuiltMap, preview: Path | None) -> None:
    meta, scene = built.city.metadata, built.city.scene
    tallest = meta["tallest"]
    label = f"{tallest['name']} ({tallest['osm_id']})" if tallest["name"] else tallest["osm_id"]
    dx, dy = scene.cell_size_m
    console.print(f"[bold]{scene.name}[/]: {meta['buildings']} buildings over "
                  f"{meta['grid_area_km2']:.2f} km^2 (heights: {meta['heights_tagged']} tagged, "
                  f"{meta['heights_from_levels']} from levels, {meta['heights_defaulted']} "
                  f"defaulted)")
    console.print(f"  tallest: {label}, {tallest['height_m']:.0f} m")
    console.print(f"  grid: {scene.grid_cells[0]} x {scene.grid_cells[1]} cells of "
                  f"{dx:.1f} x {dy:.1f} m, {meta['grid_free_cells']} free; "
                  f"mesh {meta['triangles']} triangles")
    console.print(f"  built in {built.elapsed_s:.1f} s -> {built.folder}"
                  + (f" (preview also at {preview})" if preview else ""))


def register(app: typer.Typer) -> None:
    app.command("fetch-map")(fetch_map)
