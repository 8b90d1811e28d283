"""Unit tests of the map pieces: projection, height tags, extrusion, grid mask, graph."""

import numpy as np
import pytest
import scipy.sparse.csgraph as csgraph
from shapely.geometry import Polygon, box

from activescout.maps.city import Building
from activescout.maps.heights import (
    DEFAULT_HEIGHT_M,
    LEVEL_HEIGHT_M,
    building_height,
    parse_length_m,
    parse_levels,
)
from activescout.maps.mesh import extrude
from activescout.maps.projection import LocalProjection, enu_m
from activescout.maps.synthetic import box_city

# --- projection ---------------------------------------------------------------------------


@pytest.mark.parametrize("origin", [(39.95175, -75.16705), (40.73275, -73.97710),
                                    (-33.87, 151.21), (0.0, 179.999), (64.1, -21.9)])
def test_projection_round_trip(origin):
    proj = LocalProjection(*origin)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-3000, 3000, size=(1000, 2))
    lat, lon = proj.to_latlon(xy[:, 0], xy[:, 1])
    x, y = proj.to_local(lat, lon)
    np.testing.assert_allclose(np.c_[x, y], xy, atol=1e-6)
    assert np.all(np.abs(lon) <= 180.0)


def test_projection_axes_and_scale():
    proj = LocalProjection(39.95175, -75.16705)
    x, y = proj.to_local(39.95175 + 0.001, -75.16705)  # north
    assert abs(x) < 1e-9 and 110.0 < y < 112.0  # ~111 m per millidegree of latitude
    x, y = proj.to_local(39.95175, -75.16705 + 0.001)  # east
    assert abs(y) < 1e-9 and 84.0 < x < 86.0  # shrunk by cos(40 deg)


def test_projection_agrees_with_tangent_plane_within_a_few_km():
    proj = LocalProjection(39.95175, -75.16705)
    ang = np.linspace(0, 2 * np.pi, 37)
    for dist_m, tol_m in ((1000.0, 0.1), (2000.0, 0.3)):
        xy = dist_m * np.c_[np.cos(ang), np.sin(ang)]
        lat, lon = proj.to_latlon(xy[:, 0], xy[:, 1])
        enu = enu_m(lat, lon, proj.origin_lat, proj.origin_lon)
        assert np.abs(enu[:, :2] - xy).max() < tol_m


# --- heights ------------------------------------------------------------------------------


@pytest.mark.parametrize("text, metres, repaired", [
    ("20", 20.0, False), ("20 m", 20.0, False), ("20m", 20.0, False), ("7.5", 7.5, False),
    ("65'", 65 * 0.3048, False), ("12.5ft", 12.5 * 0.3048, False),
    ("10'6\"", 10 * 0.3048 + 6 * 0.0254, False),
    ("approx 20m", 20.0, True), ("12,5", 12.5, True), ("ca. 30 m", 30.0, True),
])
def test_parse_length(text, metres, repaired):
    value = parse_length_m(text)
    assert value is not None
    assert value.metres == pytest.approx(metres)
    assert value.repaired is repaired


@pytest.mark.parametrize("text", ["abc", "", "-3", "0", "1e5", "5000", None])
def test_parse_length_rejects(text):
    assert parse_length_m(text) is None


def test_parse_levels():
    assert parse_levels("12") == (12.0, False)
    assert parse_levels("28;1") == (28.0, True)
    assert parse_levels("many") is None


def test_height_precedence_and_sources():
    h = building_height({"height": "30", "building:levels": "4"})
    assert (h.height_m, h.source) == (30.0, "height")
    h = building_height({"building:height": "65'"})
    assert h.height_m == pytest.approx(19.812) and h.source == "height"
    h = building_height({"building:levels": "4", "roof:levels": "1"})
    assert (h.height_m, h.source) == (5 * LEVEL_HEIGHT_M, "levels")
    h = building_height({"building:levels": "4", "building:min_level": "2"})
    assert (h.height_m, h.min_height_m) == (12.0, 6.0)
    h = building_height({"building": "yes"})
    assert (h.height_m, h.source, h.repaired, h.ignored) == (DEFAULT_HEIGHT_M, "default", 0, 0)


def test_height_messy_values_are_repaired_or_ignored_never_raise():
    h = building_height({"height": "approx 20m", "min_height": "5"})
    assert (h.height_m, h.min_height_m, h.source, h.repaired) == (20.0, 5.0, "height", 1)
    h = building_height({"height": "tall", "building:levels": "3"})
    assert (h.height_m, h.source, h.ignored) == (9.0, "levels", 1)
    h = building_height({"height": "10", "min_height": "15"})  # bottom above top
    assert h.height_m > h.min_height_m == 15.0 and h.repaired == 1
    h = building_height({"min_height": "50"})  # a raised part with no height of its own
    assert (h.min_height_m, h.height_m, h.source) == (50.0, 50.0 + DEFAULT_HEIGHT_M, "default")


# --- extrusion ----------------------------------------------------------------------------


def test_extrude_box_volume_and_bounds():
    prism = extrude(Building(box(10, 20, 30, 50), height_m=12.0, min_height_m=2.0))
    assert prism.is_watertight
    assert prism.volume == pytest.approx(20 * 30 * 10)
    np.testing.assert_allclose(prism.bounds, [[10, 20, 2], [30, 50, 12]])


def test_extrude_courtyard_with_hole():
    outer = [(0, 0), (40, 0), (40, 30), (0, 30)]
    hole = [(10, 10), (30, 10), (30, 20), (10, 20)]
    prism = extrude(Building(Polygon(outer, [hole]), height_m=15.0))
    assert prism.is_watertight
    assert prism.volume == pytest.approx((40 * 30 - 20 * 10) * 15)
    np.testing.assert_allclose(prism.bounds, [[0, 0, 0], [40, 30, 15]])
    # the courtyard is open: no roof triangle covers its centre
    roof = prism.triangles[prism.face_normals[:, 2] > 0.9]
    centres = roof.mean(axis=1)
    assert not np.any((np.abs(centres[:, 0] - 20) < 9) & (np.abs(centres[:, 1] - 15) < 4))


# --- grid, graph, free space --------------------------------------------------------------


@pytest.fixture(scope="module")
def city():
    # one 40 x 40 m block, 30 m tall, and a 10 x 10 m one, 60 m tall, on a 40 x 40 grid of 10 m
    return box_city([(-20, -20, 20, 20, 30.0), (100, 100, 110, 110, 60.0)])


def test_grid_mask_marks_cells_inside_buildings(city):
    grid = city.grid
    inside = grid.cell_of(np.array([[0.0, 0.0], [105.0, 105.0], [-15.0, 15.0]]))
    assert grid.inside_building[inside].all()
    outside = grid.cell_of(np.array([[50.0, 50.0], [-150.0, 0.0]]))
    assert not grid.inside_building[outside].any()
    # 4 x 4 cells of 10 m for the 40 m block, 1 cell for the small one
    assert grid.inside_building.sum() == 16 + 1
    centres = grid.centres_m[grid.inside_building]
    assert np.all((np.abs(centres).max(axis=1) < 20) | (centres.min(axis=1) > 100))


def test_graph_has_no_edge_into_buildings(city):
    graph = city.graph.tocoo()
    blocked = city.grid.inside_building
    assert len(graph.data) > 0
    assert not blocked[graph.row].any() and not blocked[graph.col].any()
    assert np.all((graph.data > 9.99) & (graph.data < 14.15))  # 10 m and 10 sqrt(2) m
    # the free cells are one connected region: targets can walk round the blocks
    free = np.flatnonzero(~blocked)
    n_parts, labels = csgraph.connected_components(city.graph[free][:, free], directed=False)
    assert n_parts == 1


def test_is_free(city):
    points = np.array([
        [0.0, 0.0, 10.0],     # inside the 30 m block
        [0.0, 0.0, 35.0],     # above it
        [50.0, 50.0, 10.0],   # open street
        [50.0, 50.0, 130.0],  # above the 120 m altitude cap
        [105.0, 105.0, 59.0],  # inside the tower
        [50.0, 50.0, -1.0],   # under ground
    ])
    np.testing.assert_array_equal(city.is_free(points),
                                  [False, True, True, False, False, False])
    assert not city.is_free(np.array([0.0, 0.0, 32.0]), clearance_m=5.0)
    assert city.segment_free(np.array([-50.0, 0.0, 40.0]), np.array([50.0, 0.0, 40.0]))
    assert not city.segment_free(np.array([-50.0, 0.0, 20.0]), np.array([50.0, 0.0, 20.0]))
