"""Lat/lon boxes and origins as the user writes them (``--bbox S,W,N,E``, ``--origin
LAT,LON``): parsing, checks and the largest box fetched. A module of its own, with no
mesh or OSM library, so that the CLI's help can show the limit without loading them."""

from __future__ import annotations

from activescout.errors import UserError
from activescout.maps.projection import LocalProjection

#: The largest ``--bbox`` area fetched from an Overpass server by default (km^2).
MAX_AREA_KM2 = 25.0


def parse_bbox(text: str) -> tuple[float, float, float, float]:
    """``"S,W,N,E"`` in degrees -> (south, west, north, east)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4:
        raise UserError(f"--bbox {text!r} is not four numbers SOUTH,WEST,NORTH,EAST, "
                        f"e.g. --bbox 39.9476,-75.1761,39.9561,-75.1572")
    return values  # type: ignore[return-value]


def parse_origin(text: str) -> tuple[float, float]:
    """``"LAT,LON"`` in degrees."""
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"--origin {text!r} is not LAT,LON in degrees, "
                        f"e.g. --origin 39.95175,-75.16705") from None
    if not (-89 < lat < 89 and -180 <= lon <= 180):
        raise UserError(f"--origin {text!r}: latitude must be in (-89, 89) and longitude in "
                        f"[-180, 180]")
    return lat, lon


def bbox_area_km2(south: float, west: float, north: float, east: float) -> float:
    kx, ky = LocalProjection((south + north) / 2.0, (west + east) / 2.0).metres_per_degree
    return (east - west) * kx * (north - south) * ky / 1e6


def check_bbox(south: float, west: float, north: float, east: float,
               max_area_km2: float = MAX_AREA_KM2) -> float:
    """The box's area in km^2, or UserError when it is malformed, inverted or too large."""
    box = f"{south},{west},{north},{east}"
    if not (-89 < south < 89 and -89 < north < 89 and -180 <= west <= 180
            and -180 <= east <= 180):
        raise UserError(f"--bbox {box}: latitudes must be in (-89, 89) and longitudes in "
                        f"[-180, 180], in the order SOUTH,WEST,NORTH,EAST")
    if south >= north or west >= east:
        raise UserError(f"--bbox {box} is inverted or empty: it needs SOUTH < NORTH and "
                        f"WEST < EAST (order SOUTH,WEST,NORTH,EAST)")
    area = bbox_area_km2(south, west, north, east)
    if area > max_area_km2:
        raise UserError(f"--bbox {box} covers {area:.1f} km^2, more than the limit of "
                        f"{max_area_km2:g} km^2; choose a smaller box or raise --max-area-km2")
    return area
