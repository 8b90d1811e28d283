"""Reading hand-written OSM files: holes, parts, broken geometry, and files that are not OSM."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from osm_xml import OsmXml, rect, small_town

from activescout.errors import UserError
from activescout.maps.city import load_city_dir
from activescout.maps.osm import read_osm
from activescout.maps.pipeline import build_from_osm_file

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def maps_root(tmp_path, monkeypatch):
    root = tmp_path / "maps"
    root.mkdir()
    monkeypatch.setenv("ACTIVESCOUT_MAPS_DIR", str(root))
    return root


def test_multipolygon_with_hole_builds_a_courtyard(tmp_path, maps_root):
    osm = OsmXml()
    # the outer ring is split over two ways, as mappers often do; osmium joins them
    a, b, c, d = (osm.node(*p) for p in rect(-50, -50, 50, 50))
    south_east = osm.way([a, b, c], close=False)
    north_west = osm.way([c, d, a], close=False)
    hole = osm.way(rect(-25, -25, 25, 25))
    osm.multipolygon([south_east, north_west], [hole], {"building": "yes", "height": "18"})
    path = osm.write(tmp_path / "courtyard.osm")

    extract = read_osm(path, origin=osm.origin)
    assert len(extract.buildings) == 1
    building = extract.buildings[0]
    assert building.osm_id.startswith("r")
    assert len(building.footprint.interiors) == 1
    assert building.footprint.area == pytest.approx(100 * 100 - 50 * 50, rel=1e-3)
    assert building.height_m == 18.0

    built = build_from_osm_file(path, "courtyard", origin=osm.origin)
    city = load_city_dir(built.folder)
    grid = city.grid
    assert grid.inside_building[grid.cell_of(np.array([-42.0, -42.0]))]  # in the ring
    assert not grid.inside_building[grid.cell_of(np.array([5.0, 5.0]))]  # in the courtyard
    assert city.is_free(np.array([0.0, 0.0, 5.0])) and not city.is_free(np.array([-40, 0, 5.0]))
    assert {p.name for p in built.folder.iterdir()} >= {"meta.json", "preview.png", "city.ply"}


def test_parts_replace_the_outline_they_cover(tmp_path):
    osm = OsmXml()
    osm.way(rect(0, 0, 40, 40), {"building": "yes", "height": "50", "name": "Twin Hall"})
    osm.way(rect(0, 0, 20, 40), {"building:part": "yes", "height": "30"})
    osm.way(rect(20, 0, 40, 40), {"building:part": "yes", "height": "80"})
    # a podium mapped as the outline, with a tower part on a quarter of it: the rest stays
    osm.way(rect(100, 0, 140, 40), {"building": "yes", "height": "12"})
    osm.way(rect(100, 0, 120, 20), {"building:part": "yes", "height": "90", "min_height": "0"})
    # a part on its own, and a way tagged both building and building:part
    osm.way(rect(200, 0, 210, 10), {"building:part": "yes"})
    osm.way(rect(300, 0, 310, 10), {"building": "yes", "building:part": "yes", "height": "7"})
    extract = read_osm(osm.write(tmp_path / "parts.osm"))

    by_height = sorted((b.height_m, round(b.footprint.area)) for b in extract.buildings)
    assert by_height == [(7.0, 100), (10.0, 100), (12.0, 1200), (30.0, 800), (80.0, 800),
                         (90.0, 400)]
    assert extract.counts["outlines_replaced_by_parts"] == 1
    assert extract.counts["outline_remainders_kept"] == 1
    assert extract.counts["osm_buildings"] == 3 and extract.counts["osm_building_parts"] == 4
    # the parts of Twin Hall carry its name, so the summary can name the tallest building
    tallest_part = next(b for b in extract.buildings if b.height_m == 80.0)
    assert extract.names[tallest_part.osm_id] == "Twin Hall"


def test_degenerate_geometry_is_repaired_or_skipped_and_counted(tmp_path):
    osm = OsmXml()
    osm.way(rect(0, 0, 20, 20), {"building": "yes", "height": "approx 20m"})
    osm.way([(40, 0), (60, 20), (60, 0), (40, 20)], {"building": "yes"})  # bow-tie
    a, b = osm.node(100, 0), osm.node(110, 0)
    osm.way([a, b, a], {"building": "yes"}, close=False)  # zero area
    osm.way(rect(120, 0, 140, 20), {"building": "yes"}, close=False)  # not closed
    n = [osm.node(*p) for p in rect(0, 40, 20, 60)]
    twin = osm.node(20.0, 40.01)  # a second node 1 cm from a corner
    osm.way([n[0], n[1], n[1], twin, n[2], n[3]], {"building": "yes", "building:levels": "tall"})
    osm.way(rect(200, 0, 220, 20), {"building": "no"})
    osm.node(300, 300, {"building": "yes"})
    osm.way([(400, 0), (400, 0.05), (400.05, 0)], {"building": "yes"})  # a sliver
    extract = read_osm(osm.write(tmp_path / "broken.osm"))

    c = extract.counts
    assert c["osm_buildings"] == 6  # building=no and the node are not buildings
    assert c["osm_building_nodes_skipped"] == 1
    assert c["skipped_unclosed_ways"] == 1
    assert c["skipped_degenerate_ways"] == 1  # the zero-area way: osmium makes no area of it
    assert c["areas_invalid"] == 1 and c["rebuilt_from_way"] == 1 and c["made_valid"] == 1
    assert c["multipolygon_extra_pieces"] == 1  # the bow-tie is two triangles
    assert c["repeated_nodes_removed"] >= 1
    assert c["skipped_zero_area"] == 1  # the sliver
    assert c["height_tags_repaired"] == 1 and c["height_tags_unreadable"] == 1
    areas = sorted(round(b.footprint.area) for b in extract.buildings)
    assert areas == [100, 100, 400, 400]
    assert all(b.footprint.is_valid for b in extract.buildings)
    assert c["buildings"] == 4 and c["heights_height"] == 1 and c["heights_default"] == 3


def test_unsorted_file_with_negative_ids_is_read(tmp_path):
    """JOSM saves new objects with negative ids, in any order; osmium's assembler needs
    sorted positive ids, so the reader re-sorts such files."""
    text = small_town().text()
    lines = text.splitlines()
    body = [line for line in lines if line.strip().startswith("<node")][::-1]
    body += [line for line in lines if line.strip().startswith("<way")][::-1]
    text = "\n".join(lines[:2] + body + ["</osm>"]).replace('id="', 'id="-').replace(
        'ref="', 'ref="-')
    path = tmp_path / "josm.osm"
    path.write_text(text)
    extract = read_osm(path)
    assert len(extract.buildings) == 3
    assert extract.counts["input_resorted"] == 1
    assert all(b.osm_id.startswith("w-") for b in extract.buildings)


def test_build_writes_metadata(tmp_path, maps_root):
    path = small_town().write(tmp_path / "town.osm")
    built = build_from_osm_file(path, "town")
    meta = json.loads((built.folder / "meta.json").read_text())
    assert meta["buildings"] == 3
    assert (meta["heights_tagged"], meta["heights_from_levels"], meta["heights_defaulted"]) == (
        1, 1, 1)
    assert meta["tallest"] == {"osm_id": meta["tallest"]["osm_id"], "name": "Tower",
                               "height_m": 30.0}
    assert len(meta["source_sha256"]) == 64
    assert "OpenStreetMap contributors" in meta["attribution"]
    # default origin: the centre of the buildings' lat/lon box, so the scene is centred
    west, south, east, north = meta["bounds_lonlat"]
    assert meta["origin_lat"] == pytest.approx((south + north) / 2)
    assert meta["origin_lon"] == pytest.approx((west + east) / 2)
    assert meta["scene"]["grid_x_m"][0] == pytest.approx(-meta["scene"]["grid_x_m"][1], abs=1)
    with pytest.raises(UserError, match="already exists.*--force"):
        build_from_osm_file(path, "town")
    assert build_from_osm_file(path, "town", force=True).folder == built.folder


def _cut_pbf(tmp_path: Path) -> Path:
    data = (REPO / "maps" / "philly_cc.osm.pbf").read_bytes()
    path = tmp_path / "cut.osm.pbf"
    path.write_bytes(data[: len(data) // 3])
    return path


def _random_bytes(tmp_path: Path) -> Path:
    path = tmp_path / "noise.osm.pbf"
    path.write_bytes(np.random.default_rng(0).bytes(5000))
    return path


def _html(tmp_path: Path) -> Path:
    path = tmp_path / "error.osm"
    path.write_text("<!DOCTYPE html><html><body><h1>504 Gateway Time-out</h1></body></html>")
    return path


def _no_buildings(tmp_path: Path) -> Path:
    osm = OsmXml()
    osm.way([(0, 0), (100, 0)], {"highway": "primary"}, close=False)
    osm.way(rect(0, 0, 50, 50), {"leisure": "park"})
    return osm.write(tmp_path / "park.osm")


def _empty(tmp_path: Path) -> Path:
    path = tmp_path / "empty.osm"
    path.write_bytes(b"")
    return path


@pytest.mark.parametrize("make, message", [
    (_random_bytes, "neither OSM XML nor OSM PBF"),
    (_html, "HTML page"),
    (_cut_pbf, "truncated or corrupt"),
    (_no_buildings, "no buildings"),
    (_empty, "empty"),
    (lambda tmp: tmp / "missing.osm.pbf", "does not exist"),
])
def test_bad_files_raise_one_line_and_leave_no_folder(tmp_path, maps_root, make, message):
    path = make(tmp_path)
    with pytest.raises(UserError, match=message) as info:
        build_from_osm_file(path, "bad")
    assert "\n" not in str(info.value)
    assert list(maps_root.iterdir()) == []  # no folder, not even a temporary one


def test_cli_reports_bad_file_on_one_line(tmp_path, maps_root, monkeypatch, capsys):
    from activescout.cli.main import main

    path = _html(tmp_path)
    monkeypatch.setattr(sys, "argv", ["activescout", "fetch-map", "--osm-file", str(path),
                                      "--name", "bad"])
    with pytest.raises(SystemExit) as info:
        main()
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "HTML page" in err[-1]
    assert list(maps_root.iterdir()) == []


def test_cli_builds_a_local_file_with_preview(tmp_path, maps_root, monkeypatch, capsys):
    from activescout.cli.main import main

    path = small_town().write(tmp_path / "town.osm")
    preview = tmp_path / "out" / "town.png"
    monkeypatch.setattr(sys, "argv", ["activescout", "fetch-map", "--osm-file", str(path),
                                      "--name", "town", "--origin", "40.0,-75.0",
                                      "--preview", str(preview)])
    with pytest.raises(SystemExit) as info:
        main()
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "3 buildings" in out and "Tower" in out and "30 m" in out
    assert preview.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (maps_root / "town" / "preview.png").exists()
    meta = json.loads((maps_root / "town" / "meta.json").read_text())
    assert (meta["origin_lat"], meta["origin_lon"]) == (40.0, -75.0)
