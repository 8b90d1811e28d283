"""Where maps live: the bundled extracts with their scene table, and the built maps.

* The bundled extracts (``*.osm.pbf``), ``scenes.toml`` and their licence (``README.md``)
  are the repository's ``maps/``; a non-editable install carries a copy of those files as
  the package data ``activescout/_bundled_maps`` (pyproject.toml maps one onto the other).
* Built maps (``NAME/``) go to :func:`maps_dir`: ``$ACTIVESCOUT_MAPS_DIR``, else the
  repository's ``maps/`` when the package runs from a checkout (an editable install),
  else the user cache ``$XDG_CACHE_HOME/activescout/maps`` (``~/.cache/activescout/maps``).
"""

from __future__ import annotations

import os
import tempfile
from functools import cache
from pathlib import Path

from activescout.errors import UserError
from activescout.maps.city import META_FILE, CityMap, cache_is_current, load_city_dir
from activescout.maps.scene import SceneParams, load_bundled_scenes

MAPS_ENV = "ACTIVESCOUT_MAPS_DIR"
SCENE_TABLE = "scenes.toml"

_HERE = Path(__file__).resolve()
# src/activescout/maps/store.py in a checkout: the repository's maps/
_CHECKOUT_MAPS = _HERE.parents[3] / "maps"
# activescout/maps/store.py in an installed package: the bundled files as package data
_PACKAGED_MAPS = _HERE.parents[1] / "_bundled_maps"


def _in_checkout() -> bool:
    return _HERE.parents[2].name == "src" and (_CHECKOUT_MAPS / SCENE_TABLE).is_file()


def user_maps_dir() -> Path:
    """``$XDG_CACHE_HOME/activescout/maps``, by default ``~/.cache/activescout/maps``."""
    cache_home = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache_home) / "activescout" / "maps"


def maps_dir() -> Path:
    """The folder of built maps: ``$ACTIVESCOUT_MAPS_DIR``, else the repository's ``maps/``
    in a checkout, else :func:`user_maps_dir`."""
    if os.environ.get(MAPS_ENV):
        return Path(os.environ[MAPS_ENV])
    return _CHECKOUT_MAPS if _in_checkout() else user_maps_dir()


def bundled_dir() -> Path:
    """The folder of the bundled extracts and ``scenes.toml``: :func:`maps_dir` when it holds
    its own scene table (a checkout's ``maps/``, or a copy at ``$ACTIVESCOUT_MAPS_DIR``),
    else the copy installed with the package."""
    root = maps_dir()
    if (root / SCENE_TABLE).is_file():
        return root
    return _PACKAGED_MAPS if _PACKAGED_MAPS.is_dir() else _CHECKOUT_MAPS


def writable_maps_dir() -> Path:
    """:func:`maps_dir`, created if missing; a `UserError` naming it and the fix when no map
    can be written there."""
    root = maps_dir()
    try:
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=root):
            pass
    except OSError as exc:
        raise UserError(
            f"cannot write built maps to {root} ({exc.strerror or exc}); set ${MAPS_ENV} "
            f"to a writable folder"
        ) from exc
    return root


@cache
def _bundled(folder: Path) -> dict[str, SceneParams]:
    table = folder / SCENE_TABLE
    return load_bundled_scenes(table) if table.exists() else {}


def bundled_scenes() -> dict[str, SceneParams]:
    return _bundled(bundled_dir())


def built_maps() -> list[str]:
    root = maps_dir()
    if not root.is_dir():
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
