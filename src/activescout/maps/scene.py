"""Scene parameters: the per-city facts an episode needs (grid, altitudes, start)."""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path


@dataclass(frozen=True)
class SceneParams:
    """Everything about a scene that is not geometry. Metres; x east, y north, z up."""

    name: str
    title: str
    origin_lat: float
    origin_lon: float
    grid_x_m: tuple[float, float]
    grid_y_m: tuple[float, float]
    grid_cells: tuple[int, int]  # (nx, ny)
    altitude_cap_m: float
    waypoint_altitude_m: tuple[float, float]
    survey_altitude_m: float
    survey_pitch_deg: float = -45.0
    start_m: tuple[float, float, float] = (0.0, 0.0, 100.0)
    target_altitude_m: float = 5.0
    target_size_m: float = 8.0
    source: str = ""

    def __post_init__(self) -> None:
        (x0, x1), (y0, y1), (nx, ny) = self.grid_x_m, self.grid_y_m, self.grid_cells
        if not (x1 > x0 and y1 > y0):
            raise ValueError(
                f"scene {self.name!r}: empty grid bounds x={self.grid_x_m} y={self.grid_y_m}"
            )
        if nx < 2 or ny < 2:
            raise ValueError(
                f"scene {self.name!r}: the grid needs at least 2 x 2 cells, got {nx} x {ny}"
            )
        lo, hi = self.waypoint_altitude_m
        if not 0 < lo <= hi <= self.altitude_cap_m:
            raise ValueError(
                f"scene {self.name!r}: waypoint altitudes {self.waypoint_altitude_m} must lie in "
                f"(0, altitude cap {self.altitude_cap_m}]"
            )

    def cell_altitude(self, override_m: float = 0.0) -> float:
        """Height (m) of the filter-cell points whose line of sight makes a cell seen:
        ``override_m`` where it is set (> 0), else the targets' altitude."""
        return override_m or self.target_altitude_m

    @property
    def cell_size_m(self) -> tuple[float, float]:
        (x0, x1), (y0, y1), (nx, ny) = self.grid_x_m, self.grid_y_m, self.grid_cells
        return ((x1 - x0) / nx, (y1 - y0) / ny)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SceneParams:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown scene parameters: {', '.join(sorted(unknown))}")
        tuples = {k: tuple(v) for k, v in data.items() if isinstance(v, list)}
        return cls(**{**data, **tuples})

    @classmethod
    def around(
        cls,
        name: str,
        origin_lat: float,
        origin_lon: float,
        bounds_m: tuple[float, float, float, float],
        tallest_m: float,
        cell_m: float = 16.0,
        source: str = "",
    ) -> SceneParams:
        """Defaults for a map the paper never saw: the grid covers the buildings' bounds
        with ~16 m cells (the paper's Philadelphia spacing) and the altitude cap sits at the
        tallest rooftop clamped to [30, 150] m, so that buildings still occlude the scout."""
        x0, y0, x1, y1 = bounds_m
        nx = max(2, round((x1 - x0) / cell_m))
        ny = max(2, round((y1 - y0) / cell_m))
        cap = float(min(150.0, max(30.0, tallest_m)))
        return cls(
            name=name,
            title=name,
            origin_lat=origin_lat,
            origin_lon=origin_lon,
            grid_x_m=(float(x0), float(x1)),
            grid_y_m=(float(y0), float(y1)),
            grid_cells=(int(nx), int(ny)),
            altitude_cap_m=cap,
            waypoint_altitude_m=(cap / 3.0, cap),
            survey_altitude_m=cap,
            start_m=(0.0, 0.0, cap / 2.0),
            target_altitude_m=1.0,
            source=source,
        )


def load_bundled_scenes(path: Path) -> dict[str, SceneParams]:
    """Read ``maps/scenes.toml``: one table per bundled scene."""
    with open(path, "rb") as f:
        tables = tomllib.load(f)
    return {name: SceneParams.from_dict({"name": name, **table}) for name, table in tables.items()}
