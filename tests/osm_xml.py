"""Write small OSM XML files by hand for tests: shapes given in local metres about an
origin, turned into nodes with the project's own projection."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

from activescout.maps.projection import LocalProjection

ORIGIN = (40.0, -75.0)


@dataclass
class OsmXml:
    origin: tuple[float, float] = ORIGIN
    nodes: list[str] = field(default_factory=list)
    ways: list[str] = field(default_factory=list)
    relations: list[str] = field(default_factory=list)
    _next_id: int = 1

    def _id(self) -> int:
        self._next_id += 1
        return self._next_id

    def node(self, x_m: float, y_m: float, tags: dict | None = None) -> int:
        lat, lon = LocalProjection(*self.origin).to_latlon(x_m, y_m)
        nid = self._id()
        self.nodes.append(f'<node id="{nid}" version="1" lat="{float(lat):.9f}" '
                          f'lon="{float(lon):.9f}">{_tags(tags)}</node>')
        return nid

    def way(self, points_m: list[tuple[float, float]] | list[int], tags: dict | None = None,
            close: bool = True) -> int:
        """A way through new nodes at ``points_m`` (or through existing node ids)."""
        refs = [p if isinstance(p, int) else self.node(*p) for p in points_m]
        if close:
            refs.append(refs[0])
        wid = self._id()
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        self.ways.append(f'<way id="{wid}" version="1">{nds}{_tags(tags)}</way>')
        return wid

    def multipolygon(self, outers: list[int], inners: list[int], tags: dict) -> int:
        rid = self._id()
        members = "".join(f'<member type="way" ref="{w}" role="outer"/>' for w in outers)
        members += "".join(f'<member type="way" ref="{w}" role="inner"/>' for w in inners)
        tags = {"type": "multipolygon", **tags}
        self.relations.append(f'<relation id="{rid}" version="1">{members}{_tags(tags)}'
                              f'</relation>')
        return rid

    def text(self) -> str:
        body = "\n ".join(self.nodes + self.ways + self.relations)
        return (f'<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">'
                f'\n {body}\n</osm>\n')

    def write(self, path: Path) -> Path:
        path.write_text(self.text())
        return path


def _tags(tags: dict | None) -> str:
    return "".join(f"<tag k={quoteattr(k)} v={quoteattr(str(v))}/>"
                   for k, v in (tags or {}).items())


def rect(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def small_town() -> OsmXml:
    """Three plain buildings and a road: a valid extract to build maps from."""
    osm = OsmXml()
    osm.way(rect(-60, -40, -20, 0), {"building": "yes", "height": "20"})
    osm.way(rect(10, 10, 50, 60), {"building": "office", "building:levels": "10",
                                   "name": "Tower"})
    osm.way(rect(-50, 30, -30, 50), {"building": "house"})
    osm.way([(-80, -5), (80, -5)], {"highway": "residential"}, close=False)
    return osm
