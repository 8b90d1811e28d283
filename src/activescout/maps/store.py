"""Where maps live: bundled extracts, the scene table and the cache of built maps."""

from __future__ import annotations

import os
from functools import cache
from pathlib import Path

from activescout.maps.city import META_FILE, CityMap, cache_is_current, load_city_dir
from activescout.maps.scene import SceneParams, load_bundled_scenes

MAPS_ENV = "ACTIVESCOUT_MAPS_DIR"


def maps_dir() -> Path:
    """``$ACTIVESCOUT_MAPS_DIR``, else the repository's ``maps/`` (next to ``src/``),
    else ``./maps``."""
    if os.environ.get(MAPS_ENV):
        return Path(os.environ[MAPS_ENV])
    repo_maps = Path(__file__).resolve().parents[3] / "maps"
    return repo_maps if (repo_maps / "scenes.toml").exists() else Path.cwd() / "maps"


@cache
def _bundled(folder: Path) -> dict[str, SceneParams]:
    table = folder / "scenes.toml"
    return load_bundled_scenes(table) if table.exists() else {}


def bundled_scenes() -> dict[str, SceneParams]:
    return _bundled(maps_dir())


def built_maps() -> list[str]:
    root = maps_dir()
    if not root.exists():
        return []
    return sorted(p.name for p in root.iterdir() if (p / META_FILE).exists())


def available_maps() -> list[str]:
    """Names that `load_city` accepts: built maps and bundled scenes."""
    return sorted(set(built_maps()) | set(bundled_scenes()))


def needs_build(name: str) -> bool:
    """Whether ``name`` is a bundled scene that is not built, or was built by a version
    whose cache differs (``CACHE_VERSION``): `load_city` builds it first."""
    folder = maps_dir() / name
    return name in bundled_scenes() and not (
        (folder / META_FILE).exists() and cache_is_current(folder))


def load_city(name: str) -> CityMap:
    """Load a built map; a bundled scene that `needs_build` is built first (once)."""
    folder = maps_dir() / name
    built = (folder / META_FILE).exists()
    if needs_build(name):
        from activescout.maps.pipeline import fetch_bundled

        fetch_bundled(name, force=built)
    elif not built:
        raise KeyError(
            f"unknown map {name!r}; available: {', '.join(available_maps()) or 'none'} "
            f"(build one with `activescout fetch-map`)"
        )
    return load_city_dir(folder)
