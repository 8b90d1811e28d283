"""Both bundled scenes built from their real extracts, checked against real figures.

Each map is built once per session into a temporary maps folder (a copy of the
extracts and scenes.toml), so the repository's maps/ is never touched.
"""

import shutil
from pathlib import Path

import numpy as np
import osmium
import pytest
import shapely

from activescout.maps.city import load_city_dir
from activescout.maps.pipeline import fetch_bundled
from activescout.maps.store import bundled_scenes

REPO_MAPS = Path(__file__).resolve().parents[1] / "maps"
# building-tagged ways in the extracts, as maps/README.md lists them (nyc: one is
# building=no, which is not a building)
BUILDING_WAYS = {"philly_cc": 1048, "nyc_stuy": 595}


@pytest.fixture(scope="session")
def bundled(tmp_path_factory):
    root = tmp_path_factory.mktemp("maps")
    for name in ("philly_cc.osm.pbf", "nyc_stuy.osm.pbf", "scenes.toml"):
        shutil.copy(REPO_MAPS / name, root / name)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ACTIVESCOUT_MAPS_DIR", str(root))
        built = {name: fetch_bundled(name) for name in ("philly_cc", "nyc_stuy")}
        scenes = bundled_scenes()
    return {name: (b, load_city_dir(b.folder), scenes[name]) for name, b in built.items()}


def _source_counts(path: Path) -> dict[str, int]:
    counts = {"ways": 0, "buildings": 0, "parts": 0}
    for obj in osmium.FileProcessor(str(path)):
        if obj.is_node():
            continue
        counts["ways"] += obj.is_way() and "building" in obj.tags
        if obj.tags.get("building", "no") != "no":
            counts["buildings"] += 1
        elif obj.tags.get("building:part", "no") != "no":
            counts["parts"] += 1
    return counts


@pytest.mark.parametrize("name", ["philly_cc", "nyc_stuy"])
@pytest.mark.slow
def test_building_counts_match_the_source(bundled, name):
    built, city, _ = bundled[name]
    source = _source_counts(REPO_MAPS / f"{name}.osm.pbf")
    assert source["ways"] == BUILDING_WAYS[name]
    c = city.metadata["counts"]
    # every building way and multipolygon relation, and every part, is accounted for
    assert c["osm_buildings"] == source["buildings"]
    assert c["osm_building_parts"] == source["parts"]
    skipped = sum(v for k, v in c.items() if k.startswith("skipped_"))
    expected = (c["osm_buildings"] + c["osm_building_parts"] - skipped
                - c.get("outlines_replaced_by_parts", 0) + c.get("multipolygon_extra_pieces", 0)
                + c.get("remainder_extra_pieces", 0))
    assert len(city.buildings) == city.metadata["buildings"] == expected
    assert skipped <= 0.01 * c["osm_buildings"]  # real data: almost nothing is lost
    heights = (city.metadata["heights_tagged"] + city.metadata["heights_from_levels"]
               + city.metadata["heights_defaulted"])
    assert heights == len(city.buildings)
    assert built.folder.name == name and (built.folder / "preview.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", ["philly_cc", "nyc_stuy"])
@pytest.mark.slow
def test_bounds_match_the_scene(bundled, name):
    _, city, scene = bundled[name]
    assert city.scene == scene
    assert (city.metadata["origin_lat"], city.metadata["origin_lon"]) == (
        scene.origin_lat, scene.origin_lon)
    (gx0, gx1), (gy0, gy1) = scene.grid_x_m, scene.grid_y_m
    bx0, by0, bx1, by1 = shapely.total_bounds([b.footprint for b in city.buildings])
    # the extract is the scene's grid, give or take the buildings that cross its edge
    assert abs(bx0 - gx0) < 100 and abs(bx1 - gx1) < 100
    assert abs(by0 - gy0) < 100 and abs(by1 - gy1) < 100
    # the ground plane covers the grid, with margin
    lo, hi = city.mesh.bounds
    assert lo[0] < gx0 and lo[1] < gy0 and hi[0] > gx1 and hi[1] > gy1 and lo[2] == 0.0
    assert city.grid.shape == scene.grid_cells[::-1]
    assert 0.2 < city.grid.inside_building.mean() < 0.6  # a dense city, with streets


@pytest.mark.slow
def test_tallest_philadelphia_building_is_the_comcast_technology_center(bundled):
    _, city, _ = bundled["philly_cc"]
    tallest = city.metadata["tallest"]
    assert tallest["name"] == "Comcast Technology Center"
    assert tallest["height_m"] == pytest.approx(341.0, abs=2.0)
    # the free-space test knows: just below the spire is inside, above the cap is not free
    top = max(city.buildings, key=lambda b: b.height_m)
    xy = np.array(top.footprint.representative_point().coords[0])
    assert city.inside_building(np.r_[xy, 335.0])
    assert not city.is_free(np.r_[xy, 100.0])


@pytest.mark.slow
def test_nyc_stuyvesant_town_heights(bundled):
    _, city, _ = bundled["nyc_stuy"]
    heights = np.array([b.height_m for b in city.buildings])
    # Stuyvesant Town and Peter Cooper Village are about 110 slabs of 12-14 storeys
    # (35-50 m); most NYC buildings carry a surveyed height tag
    assert np.sum((heights > 35) & (heights < 50)) >= 100
    assert city.metadata["heights_tagged"] > 0.8 * len(city.buildings)


@pytest.mark.slow
def test_a_bundled_cache_of_another_version_is_rebuilt_on_load(bundled, monkeypatch):
    import json

    from activescout.maps.city import CACHE_VERSION, META_FILE
    from activescout.maps.store import load_city

    built, city, _ = bundled["nyc_stuy"]
    monkeypatch.setenv("ACTIVESCOUT_MAPS_DIR", str(built.folder.parent))
    meta_path = built.folder / META_FILE
    meta = json.loads(meta_path.read_text())
    meta["cache_version"], meta["built_at"] = CACHE_VERSION - 1, "an older build"
    meta_path.write_text(json.dumps(meta))
    reloaded = load_city("nyc_stuy")
    rebuilt = json.loads(meta_path.read_text())
    assert rebuilt["cache_version"] == CACHE_VERSION and rebuilt["built_at"] != "an older build"
    assert len(reloaded.buildings) == len(city.buildings)


@pytest.mark.slow
def test_a_fetched_cache_of_another_version_is_refused_with_the_fix(bundled, tmp_path):
    import json

    from activescout.maps.city import CACHE_VERSION, META_FILE

    built, _, _ = bundled["philly_cc"]
    copy = tmp_path / "my_city"
    shutil.copytree(built.folder, copy)
    meta = json.loads((copy / META_FILE).read_text())
    meta["cache_version"] = CACHE_VERSION - 1
    (copy / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="fetch-map my_city --force"):
        load_city_dir(copy)
