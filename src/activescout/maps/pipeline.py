"""OSM data -> a built map under ``maps/NAME/``: the one path every source goes through.

* :func:`fetch_bundled` builds one of the paper's scenes from its bundled extract;
* :func:`build_from_osm_file` builds any local ``.osm`` / ``.osm.pbf`` extract;
* :func:`fetch_bbox` downloads the buildings of a lat/lon box from an Overpass API
  server, keeps the raw ``.osm`` next to the result, then builds it like a local file.

Each writes the city (mesh, grid, graph, height field), ``meta.json`` and
``preview.png`` atomically through :func:`save_city`: an error leaves nothing under
``maps/``. An existing map is only replaced with ``force``.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import requests
import shapely

from activescout import __version__
from activescout.errors import UserError
from activescout.maps.bbox import MAX_AREA_KM2, check_bbox
from activescout.maps.city import META_FILE, CityMap, build_city, save_city
from activescout.maps.heights import DEFAULT_HEIGHT_M, LEVEL_HEIGHT_M
from activescout.maps.osm import NoBuildingsError, OsmExtract, read_osm
from activescout.maps.projection import LocalProjection
from activescout.maps.scene import SceneParams
from activescout.maps.store import bundled_dir, bundled_scenes, writable_maps_dir

OVERPASS_ENV = "ACTIVESCOUT_OVERPASS_URL"
DEFAULT_OVERPASS_URL = "https://overpass-api.de/api/interpreter"
OVERPASS_TIMEOUT_S = 180  # what the query asks the server for
CLIENT_GRACE_S = 30.0  # the client waits this much longer than the server's own limit
RAW_FILE, PREVIEW_FILE = "source.osm", "preview.png"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

#: Called with a short description as each long step starts (the CLI shows a spinner).
Progress = Callable[[str], None]


@dataclass
class BuiltMap:
    folder: Path
    city: CityMap
    elapsed_s: float


def _quiet(step: str) -> None:
    pass


# --- sources ------------------------------------------------------------------------------


def fetch_bundled(name: str, force: bool = False, progress: Progress | None = None) -> BuiltMap:
    """Build one of the bundled scenes (``maps/scenes.toml``) from its extract."""
    scenes = bundled_scenes()
    if name not in scenes:
        raise UserError(f"{name!r} is not a bundled map (bundled: {', '.join(sorted(scenes))}); "
                        f"for another city pass --osm-file PATH or --bbox S,W,N,E")
    scene = scenes[name]
    path = bundled_dir() / scene.source
    if not path.is_file():
        raise UserError(f"the bundled extract {path} of {name!r} is missing; restore it "
                        f"with `git checkout maps/{scene.source}`")
    return build_from_osm_file(path, name, force=force, scene=scene, progress=progress)


def build_from_osm_file(path: Path, name: str, origin: tuple[float, float] | None = None,
                        force: bool = False, scene: SceneParams | None = None,
                        progress: Progress | None = None, keep_source: bool = False,
                        extra_metadata: dict | None = None) -> BuiltMap:
    """Build map ``name`` from a local OSM extract.

    ``scene``: the scene parameters; by default the bundled scene's when ``name`` is
    bundled, else :meth:`SceneParams.around` the buildings, with the origin (lat, lon) at
    ``origin`` or the centre of the data's bounding box. ``keep_source`` copies the
    extract into the map folder as ``source.osm`` (downloads are kept that way).
    """
    # matplotlib is imported here, not with this module, which the CLI imports for every
    # command (to register `fetch-map`)
    from activescout.maps.preview import render_preview

    started = time.perf_counter()
    progress = progress or _quiet
    folder = target_folder(name, force)
    path = Path(path)
    if scene is None and name in bundled_scenes():
        scene = bundled_scenes()[name]
    if scene is not None:
        if origin is not None and not _same_origin(origin, scene):
            raise UserError(f"{name!r} is a bundled scene with origin ({scene.origin_lat}, "
                            f"{scene.origin_lon}); drop --origin or choose another --name")
        origin = (scene.origin_lat, scene.origin_lon)
    progress(f"reading buildings from {path.name}")
    extract = read_osm(path, origin)
    if scene is None:
        scene = _scene_around(name, extract, source=path.name)
    progress(f"extruding {len(extract.buildings)} buildings, laying out the grid and graph")
    city = build_city(scene, extract.buildings)
    city.metadata.update(_metadata(city, extract, path, keep_source, extra_metadata))
    with tempfile.TemporaryDirectory(prefix="activescout-preview-") as tmp:
        progress("drawing the preview")
        preview = render_preview(city, Path(tmp) / PREVIEW_FILE)
        progress(f"saving into {folder}")
        extras = {PREVIEW_FILE: preview, **({RAW_FILE: path} if keep_source else {})}
        city.metadata["build_time_s"] = round(time.perf_counter() - started, 3)
        save_city(city, folder, extra_files=extras)
    return BuiltMap(folder, city, time.perf_counter() - started)


def fetch_bbox(south: float, west: float, north: float, east: float, name: str,
               overpass_url: str | None = None, force: bool = False,
               max_area_km2: float = MAX_AREA_KM2, origin: tuple[float, float] | None = None,
               timeout_s: float = OVERPASS_TIMEOUT_S,
               progress: Progress | None = None) -> BuiltMap:
    """Download the buildings in a lat/lon box from Overpass and build map ``name``; the
    raw answer is kept as ``maps/NAME/source.osm``."""
    started = time.perf_counter()
    progress = progress or _quiet
    check_bbox(south, west, north, east, max_area_km2)
    target_folder(name, force)  # fail before downloading anything
    url = overpass_url or os.environ.get(OVERPASS_ENV) or DEFAULT_OVERPASS_URL
    with tempfile.TemporaryDirectory(prefix="activescout-overpass-") as tmp:
        raw = Path(tmp) / RAW_FILE
        progress(f"downloading buildings from {url}")
        download_overpass((south, west, north, east), url, raw, timeout_s)
        if origin is None:
            origin = ((south + north) / 2.0, (west + east) / 2.0)
        try:
            built = build_from_osm_file(
                raw, name, origin=origin, force=force, progress=progress, keep_source=True,
                extra_metadata={"overpass_url": url, "bbox_swne": [south, west, north, east]})
        except NoBuildingsError as exc:
            raise UserError(f"no buildings in the box {south},{west},{north},{east}: Overpass "
                            f"returned no building=* areas; choose a built-up area") from exc
    built.elapsed_s = time.perf_counter() - started
    return built


# --- validation ---------------------------------------------------------------------------


def target_folder(name: str, force: bool) -> Path:
    """``maps/NAME`` after checking the name, and that it is free unless ``force``."""
    if not _NAME.match(name or ""):
        raise UserError(f"map name {name!r} is not valid; use letters, digits, '_', '-' or '.' "
                        f"(up to 64, not starting with a dot), e.g. --name paris_centre")
    folder = writable_maps_dir() / name
    if (folder.exists() or (folder / META_FILE).exists()) and not force:
        raise UserError(f"map {name!r} already exists in {folder}; pass --force to rebuild it")
    return folder


# --- Overpass -----------------------------------------------------------------------------


def overpass_query(south: float, west: float, north: float, east: float,
                   timeout_s: float = OVERPASS_TIMEOUT_S) -> str:
    """Building ways and relations (outlines and parts) in the box, with their members
    and nodes, as OSM XML. ``timeout:`` is at least 1 s (Overpass rejects 0)."""
    box = f"{south},{west},{north},{east}"
    return (
        f"[out:xml][timeout:{max(1, int(timeout_s))}];\n"
        f'(way["building"]({box});relation["building"]({box});'
        f'way["building:part"]({box});relation["building:part"]({box}););\n'
        "(._;>;);\nout body;\n"
    )


def download_overpass(bbox_swne: tuple[float, float, float, float], url: str, dest: Path,
                      timeout_s: float = OVERPASS_TIMEOUT_S) -> Path:
    """POST the query to ``url`` and stream the answer into ``dest``; UserError (one line)
    for every way this fails."""
    query = overpass_query(*bbox_swne, timeout_s=timeout_s)
    hint = f"retry later or use another server with --overpass-url / ${OVERPASS_ENV}"
    try:
        with requests.post(url, data={"data": query}, timeout=(10.0, timeout_s + CLIENT_GRACE_S),
                           stream=True, headers={"User-Agent": f"activescout/{__version__}"}
                           ) as response:
            if response.status_code == 429:
                raise UserError(f"Overpass server {url} is rate-limiting this address (HTTP 429 "
                                f"Too Many Requests); wait a minute, then {hint}")
            if response.status_code >= 400:
                raise UserError(f"Overpass server {url} answered HTTP {response.status_code} "
                                f"{response.reason}{_error_line(response.text)}; {hint}")
            with open(dest, "wb") as f:
                for chunk in response.iter_content(1 << 16):
                    f.write(chunk)
    except requests.Timeout as exc:
        raise UserError(f"Overpass server {url} did not answer within "
                        f"{timeout_s + CLIENT_GRACE_S:.0f} s; "
                        f"try a smaller --bbox, or {hint}") from exc
    except requests.ConnectionError as exc:
        raise UserError(f"cannot reach the Overpass server {url} ({_reason(exc)}); check the "
                        f"network, or {hint}") from exc
    except requests.RequestException as exc:
        raise UserError(f"download from Overpass server {url} failed ({exc}); {hint}") from exc
    _check_overpass_body(dest, url, hint)
    return dest


def _check_overpass_body(path: Path, url: str, hint: str) -> None:
    data = path.read_bytes()
    remark = re.search(rb"<remark>(.*?)</remark>", data, re.DOTALL)
    if remark:
        text = " ".join(remark.group(1).decode("utf-8", "replace").split())
        raise UserError(f"Overpass server {url} reported an error: {text[:200]}; {hint}")
    if b"<osm" not in data[:4096]:
        kind = "an HTML page" if b"<html" in data[:4096].lower() else "something else"
        raise UserError(f"Overpass server {url} returned {kind}, not OSM XML; {hint}")


def _error_line(body: str) -> str:
    """Overpass explains a rejected query in an HTML page: keep its first error line."""
    match = re.search(r"Error</strong>:(.*?)</p>", body or "", re.DOTALL)
    return f" ({' '.join(match.group(1).split())[:160]})" if match else ""


def _reason(exc: Exception) -> str:
    text = str(exc)
    for known in ("Connection refused", "Name or service not known", "No route to host",
                  "Temporary failure in name resolution", "Network is unreachable"):
        if known in text:
            return known.lower()
    return type(exc).__name__


# --- metadata -----------------------------------------------------------------------------


def _scene_around(name: str, extract: OsmExtract, source: str) -> SceneParams:
    bounds = tuple(float(v) for v in shapely.total_bounds([b.footprint
                                                             for b in extract.buildings]))
    tallest = max(b.height_m for b in extract.buildings)
    scene = SceneParams.around(name, extract.origin_lat, extract.origin_lon, bounds, tallest,
                               source=source)
    return scene


def _same_origin(origin: tuple[float, float], scene: SceneParams) -> bool:
    return abs(origin[0] - scene.origin_lat) < 1e-7 and abs(origin[1] - scene.origin_lon) < 1e-7


def _metadata(city: CityMap, extract: OsmExtract, path: Path, keep_source: bool,
              extra: dict | None) -> dict:
    counts = extract.counts
    tallest = max(city.buildings, key=lambda b: b.height_m)
    (x0, x1), (y0, y1) = city.scene.grid_x_m, city.scene.grid_y_m
    return {
        "source_file": RAW_FILE if keep_source else str(path.resolve()),
        "source_sha256": _sha256(path),
        "source_bytes": path.stat().st_size,
        "bounds_lonlat": list(extract.bounds_lonlat),
        "grid_area_km2": round((x1 - x0) * (y1 - y0) / 1e6, 4),
        "footprint_area_km2": round(sum(b.footprint.area for b in city.buildings) / 1e6, 4),
        "heights_tagged": counts.get("heights_height", 0),
        "heights_from_levels": counts.get("heights_levels", 0),
        "heights_defaulted": counts.get("heights_default", 0),
        "default_height_m": DEFAULT_HEIGHT_M,
        "level_height_m": LEVEL_HEIGHT_M,
        "tallest": {"osm_id": tallest.osm_id, "name": extract.names.get(tallest.osm_id, ""),
                    "height_m": tallest.height_m},
        "counts": counts,
        "built_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "activescout_version": __version__,
        **(extra or {}),
    }


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
