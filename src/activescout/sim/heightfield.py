"""Which filter cells a view sees, from the city's height field instead of a render.

The city is extruded footprints, so a 2.5-D height field (``CityMap.heights``: the top
of the buildings on a 2 m raster) says where it is solid: a point is inside a building
iff its z is below the raster value at its xy. A cell is seen from a camera when

* it is in the view (the same projection and image bounds as
  :func:`activescout.sim.visibility.in_view`),
* it is within ``max_range_m`` of the camera, and
* the segment from the camera to it passes over every height-field texel it crosses
  (line of sight), but for its last ``tolerance_m`` (the render path's depth slack).

Line of sight is exact against the raster: the segment's texels are walked in order
(Amanatides and Woo's grid traversal), and in each the segment's lowest z (an end of
the stretch inside it, z being linear in the parameter) is compared with the texel's
top. A max-pool of the raster in blocks of :data:`BLOCK_TEXELS` texels is walked first,
and only blocks the segment dips into are walked texel by texel: most of a segment
from a camera 100 m up runs above every roof near it. The walk starts at the cell and
ends at the camera, so a cell hidden by the building next to it is decided in a few
texels.

The yaw turn of a planning candidate shares its position: line of sight is computed
once per position and cell, for the cells any of the headings has in view.

Compared with the render path (``World.visible_cells(..., method="render")``, 128-px
depth renders) this needs no GL and no pixels: the kernel is exact where the render is
quantised by its pixels, and approximate where the raster is (footprint edges to ~1 m,
overhangs counted solid down to the ground). ``tests/test_heightfield.py`` measures the
agreement of the two and with per-cell ray casts on the bundled cities.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from activescout.camera import Intrinsics, pose_to_matrix
from activescout.maps.city import HeightField

#: Side of the max-pool blocks, in texels (16 m at the 2 m raster).
BLOCK_TEXELS = 8

_FLAGS = dict(nogil=True, cache=True, boundscheck=False, error_model="numpy")


def block_max(top_m: np.ndarray, block: int = BLOCK_TEXELS) -> np.ndarray:
    """(ceil(rows / block), ceil(cols / block)) max of ``top_m`` over each block."""
    rows, cols = top_m.shape
    pad = np.zeros((-(-rows // block) * block, -(-cols // block) * block), dtype=top_m.dtype)
    pad[:rows, :cols] = top_m
    r, c = pad.shape
    return pad.reshape(r // block, block, c // block, block).max(axis=(1, 3))


@dataclass(frozen=True)
class ColumnTops:
    """A height field on a raster whose texels may be rectangular: the top of what is
    solid in each (x, y) column of a voxel grid (a NeRF's observed surfaces), as
    :class:`~activescout.maps.city.HeightField` is for the city's buildings."""

    origin_m: tuple[float, float]
    resolution_m: tuple[float, float]  # texel size along x, along y
    top_m: np.ndarray  # (rows along y, cols along x)


class HeightFieldVisibility:
    """Line of sight over a height field (a :class:`HeightField`, square texels, or
    :class:`ColumnTops`), with the frustum and range tests."""

    def __init__(self, heights: HeightField | ColumnTops, block: int = BLOCK_TEXELS):
        self.heights = heights
        self.block = int(block)
        self._resolution_xy = np.broadcast_to(
            np.asarray(heights.resolution_m, dtype=np.float64), (2,))
        self._top = np.ascontiguousarray(heights.top_m, dtype=np.float64)
        self._blocks = np.ascontiguousarray(block_max(self._top, self.block))

    def visible(
        self,
        poses: np.ndarray,
        points_m: np.ndarray,
        intrinsics: Intrinsics,
        max_range_m: float = np.inf,
        tolerance_m: float = 0.0,
    ) -> np.ndarray:
        """(P, N) bool for poses (P, Y, 5), all Y of a row at one position (a yaw turn;
        Y = 1 for single views) and points (N, 3): the point is seen from any of the Y
        headings."""
        raster, positions, rotations, points_m, camera, out = self._inputs(
            poses, points_m, intrinsics)
        if out.size:
            _visible(*raster, positions, rotations, points_m, camera, float(max_range_m),
                     float(tolerance_m), out)
        return out

    def sprite_visible(
        self,
        poses: np.ndarray,
        points_m: np.ndarray,
        intrinsics: Intrinsics,
        size_px: int,
        max_range_m: float = np.inf,
        tolerance_m: float = 0.0,
    ) -> np.ndarray:
        """(P, N) bool for poses (P, Y, 5) at one position per row and points (N, 3):
        from some heading, a ``size_px`` point sprite drawn at the point would leave a
        fragment on the image: its centre is in the image and in range, and the segment
        from the camera to the world point behind some pixel the sprite covers (at the
        point's own z-depth, as :func:`activescout.sim.visibility.sprite_points` puts
        it) is clear. The centre is tried first, so a point in plain sight costs one
        line-of-sight test, a hidden one up to ``size_px**2``."""
        raster, positions, rotations, points_m, camera, out = self._inputs(
            poses, points_m, intrinsics)
        if out.size:
            _sprite_visible(*raster, positions, rotations, points_m, camera, int(size_px),
                            float(max_range_m), float(tolerance_m), out)
        return out

    def _inputs(self, poses: np.ndarray, points_m: np.ndarray, intrinsics: Intrinsics):
        """The kernels' shared arguments: the raster (tops, block maxima, block size,
        origin, texel size), positions (P, 3), rotations (P, Y, 3, 3), points (N, 3), the
        camera (focal, cx, cy, width, height) and the (P, N) result to fill."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[-1] != 5:
            raise ValueError(f"poses must have shape (P, Y, 5), got {poses.shape}")
        rotations = np.ascontiguousarray(pose_to_matrix(poses)[..., :3, :3])
        positions = np.ascontiguousarray(poses[:, 0, :3])
        points_m = np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 3)
        (x0, y0), (rx, ry) = self.heights.origin_m, self._resolution_xy
        raster = (self._top, self._blocks, self.block, float(x0), float(y0), float(rx),
                  float(ry))
        camera = np.array([intrinsics.focal_px, intrinsics.cx_px, intrinsics.cy_px,
                           intrinsics.width_px, intrinsics.height_px], dtype=np.float64)
        out = np.zeros((len(positions), len(points_m)), dtype=bool)
        return raster, positions, rotations, points_m, camera, out


@njit(parallel=True, **_FLAGS)
def _sprite_visible(top, blocks, block, x0, y0, rx, ry, positions, rotations, points,
                    camera, size_px, max_range, tolerance, out):
    """``out[p, n]``: some fragment of point n's sprite is in sight from a heading of
    position p (the geometry of ``visibility.sprite_points``)."""
    focal, cx, cy, width, height = camera[0], camera[1], camera[2], camera[3], camera[4]
    for p in prange(positions.shape[0]):
        ax, ay, az = positions[p, 0], positions[p, 1], positions[p, 2]
        for n in range(points.shape[0]):
            bx, by, bz = points[n, 0], points[n, 1], points[n, 2]
            dist = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
            if dist > max_range:
                continue
            # no heading has the centre in its image: OpenGL draws no fragment of it
            if not _in_any_view(rotations[p], bx - ax, by - ay, bz - az, focal, cx, cy,
                                width, height):
                continue
            if _line_clear(top, blocks, block, x0, y0, rx, ry, bx, by, bz, ax, ay, az,
                           dist, tolerance):
                out[p, n] = True
                continue
            for y in range(rotations.shape[1]):
                if _fragment_clear(top, blocks, block, x0, y0, rx, ry, rotations[p, y],
                                   ax, ay, az, bx, by, bz, focal, cx, cy, width, height,
                                   size_px, tolerance):
                    out[p, n] = True
                    break


@njit(**_FLAGS)
def _fragment_clear(top, blocks, block, x0, y0, rx, ry, r, ax, ay, az, bx, by, bz, focal,
                    cx, cy, width, height, size_px, tolerance):
    """Some pixel of point b's sprite, seen from camera a with rotation r, is in the
    image and in sight (the centre in the image too, or OpenGL drops the point)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    xc = dx * r[0, 0] + dy * r[1, 0] + dz * r[2, 0]
    yc = dx * r[0, 1] + dy * r[1, 1] + dz * r[2, 1]
    z = -(dx * r[0, 2] + dy * r[1, 2] + dz * r[2, 2])
    if z <= 0.0:
        return False
    u = cx + focal * xc / z
    v = cy - focal * yc / z
    if not (0.0 <= u < width and 0.0 <= v < height):
        return False
    col0 = np.ceil(u - size_px / 2.0 - 0.5)
    row0 = np.ceil(v - size_px / 2.0 - 0.5)
    for i in range(size_px):
        pv = row0 + i + 0.5
        if pv < 0.0 or pv >= height:
            continue
        for j in range(size_px):
            pu = col0 + j + 0.5
            if pu < 0.0 or pu >= width:
                continue
            # the world point behind pixel (pu, pv) at the sprite's z-depth
            fx = (pu - cx) / focal * z
            fy = -(pv - cy) / focal * z
            wx = ax + r[0, 0] * fx + r[0, 1] * fy - r[0, 2] * z
            wy = ay + r[1, 0] * fx + r[1, 1] * fy - r[1, 2] * z
            wz = az + r[2, 0] * fx + r[2, 1] * fy - r[2, 2] * z
            d = np.sqrt((wx - ax) ** 2 + (wy - ay) ** 2 + (wz - az) ** 2)
            if _line_clear(top, blocks, block, x0, y0, rx, ry, wx, wy, wz, ax, ay, az, d,
                           tolerance):
                return True
    return False


@njit(parallel=True, **_FLAGS)
def _visible(top, blocks, block, x0, y0, rx, ry, positions, rotations, points, camera,
             max_range, tolerance, out):
    """``out[p, n]``: point n in view of a heading of position p, in range, in sight."""
    focal, cx, cy, width, height = camera[0], camera[1], camera[2], camera[3], camera[4]
    for p in prange(positions.shape[0]):
        ax, ay, az = positions[p, 0], positions[p, 1], positions[p, 2]
        for n in range(points.shape[0]):
            dx = points[n, 0] - ax
            dy = points[n, 1] - ay
            dz = points[n, 2] - az
            dist = np.sqrt(dx * dx + dy * dy + dz * dz)
            if dist > max_range:
                continue
            if not _in_any_view(rotations[p], dx, dy, dz, focal, cx, cy, width, height):
                continue
            out[p, n] = _line_clear(top, blocks, block, x0, y0, rx, ry, points[n, 0],
                                    points[n, 1], points[n, 2], ax, ay, az, dist, tolerance)


@njit(**_FLAGS)
def _in_any_view(rotations, dx, dy, dz, focal, cx, cy, width, height):
    """Whether offset (dx, dy, dz) from the camera projects into the image of any of the
    rotations (Y, 3, 3), as :func:`activescout.camera.project_points` projects."""
    for y in range(rotations.shape[0]):
        r = rotations[y]
        xc = dx * r[0, 0] + dy * r[1, 0] + dz * r[2, 0]
        yc = dx * r[0, 1] + dy * r[1, 1] + dz * r[2, 1]
        z = -(dx * r[0, 2] + dy * r[1, 2] + dz * r[2, 2])
        if z <= 0.0:
            continue
        u = cx + focal * xc / z
        v = cy - focal * yc / z
        if 0.0 <= u < width and 0.0 <= v < height:
            return True
    return False


@njit(**_FLAGS)
def _axis(start, delta, t0):
    """DDA set-up along one axis from ``start + t0 * delta``: (cell, step, t of the next
    boundary, t per cell)."""
    x = start + t0 * delta
    cell = int(np.floor(x))
    if delta > 0.0:
        return cell, 1, t0 + (cell + 1 - x) / delta, 1.0 / delta
    if delta < 0.0:
        return cell, -1, t0 + (x - cell) / -delta, -1.0 / delta
    return cell, 0, np.inf, np.inf


@njit(**_FLAGS)
def _clip(start, delta, size, t0, t1):
    """The part of [t0, t1] where ``start + t * delta`` lies in [0, size)."""
    if delta == 0.0:
        if start < 0.0 or start >= size:
            return 1.0, 0.0
        return t0, t1
    ta = (0.0 - start) / delta
    tb = (size - start) / delta
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta), min(t1, tb)


@njit(**_FLAGS)
def _march(grid, gx, gy, ddx, ddy, z0, ddz, t0, t1):
    """Walk the cells of ``grid`` (in its own units) crossed by ``(gx, gy) + t (ddx,
    ddy)`` for t in [t0, t1]; return the first t interval (of positive length) where
    the segment's z (``z0 + t ddz``) dips below the cell's value, or (1, 0) when none
    does."""
    ix, sx, tx, dtx = _axis(gx, ddx, t0)
    iy, sy, ty, dty = _axis(gy, ddy, t0)
    rows, cols = grid.shape
    t = t0
    while t < t1:
        te = min(tx, ty, t1)
        if te > t and 0 <= iy < rows and 0 <= ix < cols:  # corners touched count not
            low = min(z0 + t * ddz, z0 + te * ddz)
            if low < grid[iy, ix]:
                return t, te
        t = te
        if tx < ty:
            ix += sx
            tx += dtx
        else:
            iy += sy
            ty += dty
    return 1.0, 0.0


@njit(**_FLAGS)
def _line_clear(top, blocks, block, x0, y0, rx, ry, bx, by, bz, ax, ay, az, dist, tolerance):
    """No texel of ``top`` above the segment from point b to camera a, but within
    ``tolerance`` of b. Blocks of ``blocks`` the segment stays above are skipped."""
    gx, gy = (bx - x0) / rx, (by - y0) / ry  # texels, from the point
    ddx, ddy, ddz = (ax - bx) / rx, (ay - by) / ry, az - bz
    t0 = min(1.0, tolerance / dist) if dist > 0.0 else 1.0
    rows, cols = top.shape
    t0, t1 = _clip(gx, ddx, cols, t0, 1.0)
    t0, t1 = _clip(gy, ddy, rows, t0, t1)
    inv = 1.0 / block
    while t0 < t1:  # block after block the segment dips into
        ta, tb = _march(blocks, gx * inv, gy * inv, ddx * inv, ddy * inv, bz, ddz, t0, t1)
        if ta > tb:
            return True
        fa, fb = _march(top, gx, gy, ddx, ddy, bz, ddz, ta, tb)
        if fa <= fb:
            return False
        t0 = tb
    return True


__all__ = ["BLOCK_TEXELS", "ColumnTops", "HeightFieldVisibility", "block_max"]
