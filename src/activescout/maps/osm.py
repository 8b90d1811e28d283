"""Read buildings out of an OpenStreetMap extract (.osm XML or .osm.pbf) with pyosmium.

What counts as a building: areas (closed ways and multipolygon relations, assembled by
osmium with their holes) tagged ``building=*`` (not ``building=no``) or
``building:part=*``. Following Simple 3D Buildings, an outline that has parts inside it
is replaced by its parts, so a tower is not counted (nor extruded) twice; the uncovered
rest of such an outline, where the parts leave a sizeable piece, stays at the
outline's height.

Real data has broken geometry. Everything is repaired or skipped, and counted in
:attr:`OsmExtract.counts`, never a crash: rings osmium cannot assemble (bow-ties,
self-intersections) are rebuilt from the way and fixed with shapely ``make_valid``;
repeated nodes are dropped; multipolygons become one footprint per polygon; pieces
under :data:`MIN_AREA_M2` (zero-area rings, slivers) are dropped.
"""

from __future__ import annotations

import gzip
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import osmium
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from activescout.errors import UserError
from activescout.maps.city import Building
from activescout.maps.heights import HeightInfo, building_height
from activescout.maps.projection import LocalProjection

MIN_AREA_M2 = 2.0  # smaller footprints are mapping slivers, not buildings
MIN_WIDTH_M = 1.0  # narrower leftovers of an outline around its parts are slivers
REPEATED_POINT_M = 0.05  # nodes closer than this are one node
PART_INSIDE = 0.5  # a part belongs to an outline when this share of its area lies inside
REMAINDER_KEEP = 0.25  # keep the uncovered rest of an outline when it is this share of it
NEGATIVE_ID_BASE = 10**15  # new objects (negative ids) are renumbered from here
HEIGHT_KEYS = ("height", "building:height", "min_height", "building:levels", "roof:levels",
               "building:min_level")


class NoBuildingsError(UserError):
    """The extract is OSM data but has no usable building in it."""


@dataclass
class OsmExtract:
    """Buildings of one extract in local metres, and what was done to get them."""

    buildings: list[Building]
    origin_lat: float
    origin_lon: float
    bounds_lonlat: tuple[float, float, float, float]  # west, south, east, north of the data
    counts: dict[str, int] = field(default_factory=dict)
    names: dict[str, str] = field(default_factory=dict)  # osm_id -> name (named ones only)


@dataclass
class _Element:
    osm_id: str  # "w123" or "r456"
    tags: dict[str, str]
    is_outline: bool
    is_part: bool
    ring_lonlat: list[tuple[float, float]] | None = None  # closed way, for rebuilding
    geometry: object = None  # shapely, lon/lat


def sniff_format(path: Path) -> str:
    """The osmium format name of ``path`` from its first bytes, or UserError when it is
    not OSM data; the extension is not trusted (downloads are often misnamed)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"OSM file {path} does not exist; check the path")
    with open(path, "rb") as f:
        head = f.read(4096)
    if not head:
        raise UserError(f"OSM file {path} is empty; download the extract again")
    if head[:2] == b"\x1f\x8b":
        return "osm.gz" if _gzip_is_xml(path) else _not_osm(path, "a gzip file that is not OSM XML")
    if head[:3] == b"BZh":
        return "osm.bz2"
    if len(head) > 8 and b"OSMHeader" in head[4:32]:
        return "pbf"
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n").lower()
    if (text.startswith(b"<?xml") or text.startswith(b"<osm")) and b"<osm" in text:
        return "osm"
    if b"<html" in text or b"<!doctype html" in text:
        _not_osm(path, "an HTML page (an error page saved by a download?)")
    return _not_osm(path, "neither OSM XML nor OSM PBF")


def _gzip_is_xml(path: Path) -> bool:
    try:
        with gzip.open(path, "rb") as f:
            return b"<osm" in f.read(4096)
    except OSError:
        return False


def _not_osm(path: Path, what: str) -> str:
    raise UserError(f"{path} is {what}; pass an .osm or .osm.pbf extract, e.g. from "
                    f"https://extract.bbbike.org or `activescout fetch-map --bbox`")


def _roles(tags: osmium.osm.TagList) -> tuple[bool, bool]:
    """(is a building outline, is a building part); a few ways are both."""
    return tags.get("building", "no") != "no", tags.get("building:part", "no") != "no"


class _NeedsSorting(Exception):
    """The area assembler needs objects sorted by type and id, with positive ids."""


def _read_elements(path: Path, counts: Counter) -> list[_Element]:
    fmt = sniff_format(path)
    try:
        return _assemble(osmium.io.File(str(path), fmt), counts, path)
    except _NeedsSorting:
        # files saved by editors (JOSM) come unsorted and with negative ids for new objects
        with tempfile.TemporaryDirectory(prefix="activescout-osm-") as tmp:
            sorted_path = _sorted_copy(path, fmt, Path(tmp) / "sorted.osm.pbf")
            counts.clear()
            counts["input_resorted"] = 1
            return _assemble(osmium.io.File(str(sorted_path), "pbf"), counts, path)


def _assemble(source: osmium.io.File, counts: Counter, path: Path) -> list[_Element]:
    elements: dict[str, _Element] = {}
    areas: dict[str, object] = {}
    wkb = osmium.geom.WKBFactory()
    try:
        for obj in osmium.FileProcessor(source).with_areas():
            if obj.is_area():
                key = ("w" if obj.from_way() else "r") + str(_original_id(obj.orig_id()))
                if any(_roles(obj.tags)):
                    try:
                        areas[key] = shapely.from_wkb(wkb.create_multipolygon(obj))
                    except RuntimeError:
                        counts["areas_invalid"] += 1  # rebuilt below from the way's nodes
                continue
            if obj.id < 0:
                raise _NeedsSorting
            if obj.is_node():
                counts["osm_building_nodes_skipped"] += "building" in obj.tags
                continue
            outline, part = _roles(obj.tags)
            if not (outline or part):
                continue
            counts["osm_buildings" if outline else "osm_building_parts"] += 1
            key = f"{obj.type_str()}{_original_id(obj.id)}"
            if obj.is_way():
                ring = _closed_ring(obj, counts)
                if ring is not None:
                    elements[key] = _Element(key, _keep_tags(obj.tags), outline, part, ring)
            elif obj.tags.get("type") == "multipolygon":
                elements[key] = _Element(key, _keep_tags(obj.tags), outline, part)
            else:
                counts["skipped_relations"] += 1
    except RuntimeError as exc:
        if "out of order" in str(exc):
            raise _NeedsSorting from exc
        raise UserError(f"cannot read OSM data from {path}: {exc}; the file is truncated or "
                        f"corrupt, download it again") from exc
    for key, geometry in areas.items():
        if key in elements:
            elements[key].geometry = geometry
    return list(elements.values())


def _original_id(osm_id: int) -> int:
    return NEGATIVE_ID_BASE - osm_id if osm_id > NEGATIVE_ID_BASE else osm_id


def _sorted_copy(path: Path, fmt: str, out: Path) -> Path:
    """Rewrite an extract sorted by type and id, negative ids renumbered above every real
    one (libosmium's location index and area assembler need both)."""

    def renumber(i: int) -> int:
        return i if i > 0 else NEGATIVE_ID_BASE - i

    objects: dict[str, list] = {"n": [], "w": [], "r": []}
    try:
        for o in osmium.FileProcessor(osmium.io.File(str(path), fmt)):
            tags = dict(o.tags)
            if o.is_node():
                objects["n"].append(osmium.osm.mutable.Node(
                    id=renumber(o.id), location=(o.location.lon, o.location.lat), tags=tags))
            elif o.is_way():
                objects["w"].append(osmium.osm.mutable.Way(
                    id=renumber(o.id), nodes=[renumber(n.ref) for n in o.nodes], tags=tags))
            elif o.is_relation():
                members = [(m.type, renumber(m.ref), m.role) for m in o.members]
                objects["r"].append(osmium.osm.mutable.Relation(id=renumber(o.id),
                                                                members=members, tags=tags))
    except RuntimeError as exc:
        raise UserError(f"cannot read OSM data from {path}: {exc}; the file is truncated or "
                        f"corrupt, download it again") from exc
    with osmium.SimpleWriter(str(out)) as writer:
        for kind, add in (("n", writer.add_node), ("w", writer.add_way),
                          ("r", writer.add_relation)):
            for o in sorted(objects[kind], key=lambda o: o.id):
                add(o)
    return out


def _closed_ring(way: osmium.osm.Way, counts: Counter) -> list[tuple[float, float]] | None:
    if not way.is_closed():
        counts["skipped_unclosed_ways"] += 1
        return None
    ring = [(n.lon, n.lat) for n in way.nodes if n.location.valid()]
    if len(ring) < len(way.nodes):
        counts["skipped_missing_nodes"] += 1  # clipped at the extract's edge
        return None
    return ring


def _keep_tags(tags: osmium.osm.TagList) -> dict[str, str]:
    return {k: tags[k] for k in (*HEIGHT_KEYS, "name") if k in tags}


def _lonlat_geometries(elements: list[_Element], counts: Counter) -> list[_Element]:
    """Give every element a lon/lat geometry; rebuild what osmium could not assemble."""
    out = []
    for e in elements:
        if e.geometry is None and e.ring_lonlat is not None and len(e.ring_lonlat) >= 4:
            e.geometry = Polygon(e.ring_lonlat)  # invalid ring: make_valid repairs it later
            counts["rebuilt_from_way"] += 1
        if e.geometry is None or e.geometry.is_empty:
            counts["skipped_relations" if e.osm_id[0] == "r" else "skipped_degenerate_ways"] += 1
            continue
        out.append(e)
    return out


def read_osm(path: Path, origin: tuple[float, float] | None = None) -> OsmExtract:
    """Buildings of an OSM file in metres about ``origin`` (lat, lon; default: the centre
    of the buildings' bounding box). UserError for files that are not OSM or hold no
    buildings."""
    path = Path(path)
    counts: Counter = Counter()
    elements = _lonlat_geometries(_read_elements(path, counts), counts)
    if not elements:
        raise NoBuildingsError(f"no buildings in {path}: it has no building=* areas; choose "
                               f"an extract of a built-up area")
    west, south, east, north = shapely.total_bounds([e.geometry for e in elements])
    bounds = (float(west), float(south), float(east), float(north))
    if origin is None:
        origin = ((south + north) / 2.0, (west + east) / 2.0)
    projection = LocalProjection(float(origin[0]), float(origin[1]))
    buildings, names = _buildings_in_metres(elements, projection, counts)
    if not buildings:
        raise NoBuildingsError(f"no usable buildings in {path}: all {len(elements)} footprints "
                               f"were degenerate; choose another extract")
    counts["buildings"] = len(buildings)
    for source in ("height", "levels", "default"):
        counts[f"heights_{source}"] = sum(b.height_source == source for b in buildings)
    return OsmExtract(buildings, projection.origin_lat, projection.origin_lon, bounds,
                      dict(sorted(counts.items())), names)


def _buildings_in_metres(elements: list[_Element], projection: LocalProjection,
                         counts: Counter) -> tuple[list[Building], dict[str, str]]:
    geoms = shapely.transform(np.array([e.geometry for e in elements], dtype=object),
                              projection.lonlat_array_to_local)
    polygons, owner = _repair(geoms, counts)
    heights = [building_height(e.tags) for e in elements]
    counts["height_tags_repaired"] = sum(h.repaired for h in heights)
    counts["height_tags_unreadable"] = sum(h.ignored for h in heights)
    is_part = np.array([elements[i].is_part for i in owner], dtype=bool)
    is_outline = np.array([elements[i].is_outline for i in owner], dtype=bool)
    keep, remainders = _replace_outlines_by_parts(polygons, is_outline, is_part, counts)
    names = {e.osm_id: e.tags["name"] for e in elements if "name" in e.tags}
    buildings = []
    for k in np.flatnonzero(keep):
        if int(k) not in remainders:
            buildings.append(_building(polygons[k], elements[owner[k]].osm_id, heights[owner[k]]))
            continue
        every = _polygons(remainders[int(k)])
        # parts drawn a little inside the outline leave thin strips: not buildings
        pieces = [p for p in every if p.area >= MIN_AREA_M2
                  and 2.0 * p.area / p.length >= MIN_WIDTH_M]
        counts["remainder_slivers_dropped"] += len(every) - len(pieces)
        counts["remainder_extra_pieces"] += len(pieces) - 1  # parts may cut it in several
        buildings += [_building(p, elements[owner[k]].osm_id, heights[owner[k]]) for p in pieces]
    _inherit_names(buildings, polygons, owner, is_outline, elements, names)
    return buildings, names


def _building(footprint: Polygon, osm_id: str, h: HeightInfo) -> Building:
    footprint = orient(footprint, 1.0)  # exterior counter-clockwise, holes clockwise
    return Building(footprint, h.height_m, h.min_height_m, osm_id, h.source)


def _repair(geoms: np.ndarray, counts: Counter) -> tuple[list[Polygon], list[int]]:
    """Valid, non-tiny polygons (metres) and, for each, the index of its element."""
    n_before = shapely.get_num_coordinates(geoms)
    geoms = shapely.remove_repeated_points(geoms, REPEATED_POINT_M)
    counts["repeated_nodes_removed"] = int(np.sum(n_before - shapely.get_num_coordinates(geoms)))
    invalid = ~shapely.is_valid(geoms)
    counts["made_valid"] = int(invalid.sum())
    geoms[invalid] = shapely.make_valid(geoms[invalid])
    polygons, owner = [], []
    for i, g in enumerate(geoms):
        every = _polygons(g)
        pieces = [p for p in every if p.area >= MIN_AREA_M2]
        if not pieces:
            counts["skipped_zero_area"] += 1
            continue
        counts["dropped_small_pieces"] += len(every) - len(pieces)
        counts["multipolygon_extra_pieces"] += len(pieces) - 1
        polygons += [_drop_small_holes(p) for p in pieces]
        owner += [i] * len(pieces)
    return polygons, owner


def _polygons(geom: object) -> list[Polygon]:
    """The polygons of any geometry (make_valid may return lines and points too)."""
    parts = shapely.get_parts(shapely.get_parts(geom))  # collections of multipolygons, too
    out = []
    for p in parts:
        if isinstance(p, Polygon) and not p.is_empty:
            out.append(p)
        elif p.geom_type in ("MultiPolygon", "GeometryCollection"):
            out += _polygons(p)
    return out


def _drop_small_holes(polygon: Polygon) -> Polygon:
    holes = [r for r in polygon.interiors if Polygon(r).area >= MIN_AREA_M2]
    if len(holes) == len(polygon.interiors):
        return polygon
    return Polygon(polygon.exterior, holes)


def _replace_outlines_by_parts(polygons: list[Polygon], is_outline: np.ndarray,
                               is_part: np.ndarray, counts: Counter
                               ) -> tuple[np.ndarray, dict[int, object]]:
    """Which polygons to extrude: every part, and the outlines that have no parts inside.
    An outline whose parts leave a large share uncovered keeps that share (returned as
    ``{index: remainder}``) at the outline's height. A way tagged both ``building`` and
    ``building:part`` is a part, and also an outline when other parts lie inside it."""
    keep = np.ones(len(polygons), dtype=bool)
    remainders: dict[int, object] = {}
    part_idx, outline_idx = np.flatnonzero(is_part), np.flatnonzero(is_outline)
    if not len(part_idx) or not len(outline_idx):
        return keep, remainders
    geoms = np.array(polygons, dtype=object)
    tree = shapely.STRtree(geoms[part_idx])
    pair_o, pair_p = tree.query(geoms[outline_idx], predicate="intersects")
    pair_o, pair_p = outline_idx[pair_o], part_idx[pair_p]
    pair_o, pair_p = pair_o[pair_o != pair_p], pair_p[pair_o != pair_p]
    overlap = shapely.area(shapely.intersection(geoms[pair_o], geoms[pair_p]))
    inside = overlap >= PART_INSIDE * shapely.area(geoms[pair_p])
    for k in np.unique(pair_o[inside]):
        covered = shapely.union_all(geoms[pair_p[inside & (pair_o == k)]])
        rest = shapely.difference(geoms[k], covered)
        if is_part[k]:
            continue  # both roles: its own parts stand on it, as parts of parts do
        keep[k] = False
        if rest.area >= REMAINDER_KEEP * geoms[k].area and rest.area >= MIN_AREA_M2:
            keep[k] = True
            remainders[int(k)] = rest
            counts["outline_remainders_kept"] += 1
        else:
            counts["outlines_replaced_by_parts"] += 1
    return keep, remainders


def _inherit_names(buildings: list[Building], polygons: list[Polygon], owner: list[int],
                   is_outline: np.ndarray, elements: list[_Element], names: dict[str, str]
                   ) -> None:
    """Parts rarely carry a name; give them the name of the outline they stand in, so the
    summary can say which building is the tallest."""
    named = [k for k in np.flatnonzero(is_outline) if "name" in elements[owner[k]].tags]
    unnamed = [b for b in buildings if b.osm_id not in names]
    if not named or not unnamed:
        return
    tree = shapely.STRtree(np.array([polygons[k] for k in named], dtype=object))
    points = shapely.points([b.footprint.representative_point().coords[0] for b in unnamed])
    point_i, outline_i = tree.query(points, predicate="within")
    for p, o in zip(point_i, outline_i, strict=True):
        names.setdefault(unnamed[p].osm_id, elements[owner[named[o]]].tags["name"])
