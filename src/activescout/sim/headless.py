"""Headless OpenGL for pyrender: pick the platform, hold the one offscreen renderer.

PyOpenGL binds its platform when ``OpenGL`` is first imported, so
``PYOPENGL_PLATFORM`` must be set before pyrender is imported: this module sets it
(EGL when ``libEGL`` is installed, else OSMesa when ``libOSMesa`` is) and only then
imports pyrender. A value the user already set is respected.

One :class:`pyrender.OffscreenRenderer` serves the whole process. pyrender stores a
mesh's GPU buffer ids on the mesh itself, so two renderers (two GL contexts) drawing
the same scene would overwrite each other's ids; resizing the one renderer instead
costs a framebuffer reallocation, well under a millisecond.
"""

from __future__ import annotations

import ctypes.util
import os
import sys

from activescout.errors import UserError

PLATFORM_ENV = "PYOPENGL_PLATFORM"
#: Debian packages that provide each headless platform.
PLATFORM_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}
_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}
#: Largest image side we ask of the renderer (llvmpipe allows 16384; this keeps memory sane).
MAX_IMAGE_PX = 4096


class HeadlessGLError(UserError, RuntimeError):
    """No headless OpenGL platform works: names the Debian package to install."""


def choose_platform() -> str:
    """Set ``PYOPENGL_PLATFORM`` (if unset) to the first headless platform whose library
    is installed, and return it."""
    chosen = os.environ.get(PLATFORM_ENV)
    if chosen:
        return chosen
    if "OpenGL" in sys.modules:
        raise HeadlessGLError(
            "PyOpenGL was imported before activescout.sim without PYOPENGL_PLATFORM; "
            "import activescout.sim first or set PYOPENGL_PLATFORM=egl"
        )
    for platform, library in _LIBRARIES.items():
        if ctypes.util.find_library(library):
            os.environ[PLATFORM_ENV] = platform
            return platform
    raise HeadlessGLError(
        "no headless OpenGL found: install EGL (`apt-get install libegl1`) or OSMesa "
        "(`apt-get install libosmesa6`)"
    )


def _missing(platform: str, exc: BaseException) -> HeadlessGLError:
    other = "osmesa" if platform == "egl" else "egl"
    return HeadlessGLError(
        f"headless OpenGL through {platform} failed ({exc.__class__.__name__}: {exc}); "
        f"install it with `apt-get install {PLATFORM_PACKAGES.get(platform, platform)}`, or "
        f"run with {PLATFORM_ENV}={other} after `apt-get install {PLATFORM_PACKAGES[other]}`"
    )


PLATFORM = choose_platform()

try:
    import pyrender  # must follow choose_platform: PyOpenGL loads its library on import
except (ImportError, OSError) as _exc:
    raise _missing(PLATFORM, _exc) from _exc

_renderer: pyrender.OffscreenRenderer | None = None


def shared_renderer(width_px: int, height_px: int) -> pyrender.OffscreenRenderer:
    """The process's one offscreen renderer, resized to ``width_px x height_px``."""
    global _renderer
    if not (0 < width_px <= MAX_IMAGE_PX and 0 < height_px <= MAX_IMAGE_PX):
        raise ValueError(
            f"image size {width_px} x {height_px} px is outside 1..{MAX_IMAGE_PX} px per side"
        )
    if _renderer is None:
        try:
            _renderer = pyrender.OffscreenRenderer(width_px, height_px)
        except Exception as exc:  # pyrender raises bare errors from EGL / OSMesa
            raise _missing(PLATFORM, exc) from exc
    if (_renderer.viewport_width, _renderer.viewport_height) != (width_px, height_px):
        _renderer.viewport_width = width_px
        _renderer.viewport_height = height_px
    return _renderer
