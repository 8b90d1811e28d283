"""Latitude / longitude <-> local metres (x east, y north) about a map origin.

The projection is equirectangular about the origin, scaled by the WGS84 radii of
curvature *at the origin*: ``x = (lon - lon0) * N cos(lat0)``, ``y = (lat - lat0) * M``,
with M the meridional and N the prime-vertical radius. It is exactly invertible, and
within a few kilometres of the origin it agrees with the local tangent plane (ENU)
to well under a metre (at Philadelphia's latitude: 0.07 m at 1 km, 0.26 m at 2 km,
1.6 m at 5 km; the error grows with the square of the distance, and the test checks it
against the exact ENU transform), far below the size of a filter cell.
Scenes of tens of kilometres would need a proper map projection; the pipeline caps
fetched areas at 25 km^2 by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


@dataclass(frozen=True)
class LocalProjection:
    """Maps lat/lon in degrees to metres about ``(origin_lat, origin_lon)`` and back."""

    origin_lat: float
    origin_lon: float

    def __post_init__(self) -> None:
        if not (-89.0 < self.origin_lat < 89.0 and -180.0 <= self.origin_lon <= 180.0):
            raise ValueError(
                f"origin ({self.origin_lat}, {self.origin_lon}) is not a latitude in (-89, 89) "
                f"and a longitude in [-180, 180]"
            )

    @property
    def metres_per_degree(self) -> tuple[float, float]:
        """(east, north) metres per degree of longitude and latitude at the origin."""
        lat = np.radians(self.origin_lat)
        w = 1.0 - WGS84_E2 * np.sin(lat) ** 2
        meridional_m = WGS84_A_M * (1.0 - WGS84_E2) / w**1.5
        prime_vertical_m = WGS84_A_M / np.sqrt(w)
        return (float(np.radians(1.0) * prime_vertical_m * np.cos(lat)),
                float(np.radians(1.0) * meridional_m))

    def to_local(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_m, y_m) of points given in degrees (any shape)."""
        kx, ky = self.metres_per_degree
        dlon = (np.asarray(lon_deg, dtype=np.float64) - self.origin_lon + 180.0) % 360.0 - 180.0
        return dlon * kx, (np.asarray(lat_deg, dtype=np.float64) - self.origin_lat) * ky

    def to_latlon(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lat_deg, lon_deg) of local points (any shape)."""
        kx, ky = self.metres_per_degree
        lat = self.origin_lat + np.asarray(y_m, dtype=np.float64) / ky
        lon = self.origin_lon + np.asarray(x_m, dtype=np.float64) / kx
        return lat, (lon + 180.0) % 360.0 - 180.0

    def lonlat_array_to_local(self, lonlat: np.ndarray) -> np.ndarray:
        """(..., 2) lon/lat coordinates (the order OSM geometries use) -> (..., 2) metres;
        the signature shapely.transform expects."""
        x, y = self.to_local(lonlat[..., 1], lonlat[..., 0])
        return np.stack([x, y], axis=-1)


def enu_m(lat_deg: np.ndarray, lon_deg: np.ndarray, origin_lat: float,
          origin_lon: float) -> np.ndarray:
    """Exact east/north/up of points on the ellipsoid (height 0) in the tangent plane at the
    origin: the reference the equirectangular projection is tested against."""

    def ecef(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        lat, lon = np.radians(lat), np.radians(lon)
        n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        return np.stack([n * np.cos(lat) * np.cos(lon), n * np.cos(lat) * np.sin(lon),
                         n * (1.0 - WGS84_E2) * np.sin(lat)], axis=-1)

    p = ecef(np.asarray(lat_deg, float), np.asarray(lon_deg, float)) - ecef(
        np.array(origin_lat), np.array(origin_lon))
    lat0, lon0 = np.radians(origin_lat), np.radians(origin_lon)
    east = np.array([-np.sin(lon0), np.cos(lon0), 0.0])
    north = np.array([-np.sin(lat0) * np.cos(lon0), -np.sin(lat0) * np.sin(lon0), np.cos(lat0)])
    up = np.array([np.cos(lat0) * np.cos(lon0), np.cos(lat0) * np.sin(lon0), np.sin(lat0)])
    return np.stack([p @ east, p @ north, p @ up], axis=-1)
