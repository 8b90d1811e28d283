"""Lazy package exports (PEP 562): a package's public names, imported on first use.

A package whose ``__init__`` imported its heavy modules (trimesh, torch) would load them
for every import of one of its light submodules (``maps.scene``, ``nerf.config``), which
the CLI's input checks and many tests need without the heavy part. With

    __all__, __getattr__, __dir__ = lazy_exports(globals(), {"submodule": ["Name", ...]})

in the ``__init__``, ``from package import Name`` still works and imports
``package.submodule`` only then.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(
    namespace: dict, modules: dict[str, list[str]]
) -> tuple[list[str], Callable[[str], object], Callable[[], list[str]]]:
    """``__all__``, ``__getattr__`` and ``__dir__`` for the package whose globals are
    ``namespace``: it exports the names listed under each of its submodules."""
    package = namespace["__name__"]
    home = {name: module for module, names in modules.items() for name in names}

    def __getattr__(name: str) -> object:
        if name not in home:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{home[name]}"), name)
        namespace[name] = value  # later lookups find it without this function
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *home})

    return sorted(home), __getattr__, __dir__
