"""Time building a bundled map from its OSM extract, and loading the cached result.

    python bench/bench_maps.py [--map philly_cc] [--builds 1] [--loads 5]

Builds into a temporary maps folder (a copy of the extract and scenes.toml), so the
repository's maps/ is untouched. Prints the build time with its steps, the load time
(median of several loads of the cache) and the ratio load / build: the cache is what
makes `load_city(name)` cheap. Targets of issue 2 on a 2-core machine: build < 30 s,
load < 1 s.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

REPO_MAPS = Path(__file__).resolve().parents[1] / "maps"
BUILD_TARGET_S, LOAD_TARGET_S = 30.0, 1.0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--map", default="philly_cc")
    parser.add_argument("--builds", type=int, default=1)
    parser.add_argument("--loads", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-maps-") as tmp:
        root = Path(tmp)
        for name in ("philly_cc.osm.pbf", "nyc_stuy.osm.pbf", "scenes.toml"):
            shutil.copy(REPO_MAPS / name, root / name)
        os.environ["ACTIVESCOUT_MAPS_DIR"] = str(root)
        from activescout.maps.pipeline import fetch_bundled
        from activescout.maps.store import load_city

        builds, steps = [], []
        for _ in range(args.builds):
            marks: list[tuple[str, float]] = []
            start = time.perf_counter()
            built = fetch_bundled(args.map, force=True,
                                  progress=lambda s, m=marks: m.append((s, time.perf_counter())))
            end = time.perf_counter()
            if not builds or end - start < min(builds):  # report the steps of the best
                steps = [(s, (marks[i + 1][1] if i + 1 < len(marks) else end) - t)
                         for i, (s, t) in enumerate(marks)]
            builds.append(end - start)
        loads = []
        for _ in range(args.loads):
            start = time.perf_counter()
            city = load_city(args.map)
            loads.append(time.perf_counter() - start)
        build_s, load_s = min(builds), statistics.median(loads)
        meta = city.metadata
        print(f"map {args.map}: {meta['buildings']} buildings, {meta['triangles']} triangles, "
              f"grid {city.grid.nx} x {city.grid.ny}, cache "
              f"{sum(p.stat().st_size for p in built.folder.iterdir()) / 1e6:.1f} MB")
        print(f"build from {built.city.scene.source}: {build_s:.2f} s "
              f"(target < {BUILD_TARGET_S:.0f} s; best of {len(builds)})")
        for step, seconds in steps:
            print(f"    {seconds:6.2f} s  {step}")
        print(f"load cached map: {load_s * 1000:.0f} ms median of {len(loads)} "
              f"(min {min(loads) * 1000:.0f} ms; target < {LOAD_TARGET_S * 1000:.0f} ms)")
        print(f"ratio load / build: {load_s / build_s:.4f} (the cache is "
              f"{build_s / load_s:.0f}x faster than rebuilding)")
        _compare_extrusion(city.buildings)


def _compare_extrusion(buildings: list) -> None:
    """The numpy prisms of mesh.py against trimesh's extrude_polygon (the baseline the
    first version used), on the same footprints."""
    import numpy as np
    import trimesh

    from activescout.maps.mesh import prism_triangles

    start = time.perf_counter()
    ours = [prism_triangles(b) for b in buildings]
    ours_s = time.perf_counter() - start
    start = time.perf_counter()
    base = [trimesh.creation.extrude_polygon(b.footprint, max(b.height_m - b.min_height_m, 0.5))
            for b in buildings]
    _ = [m.face_normals for m in base]  # the baseline also needed normals to shade roofs
    base_s = time.perf_counter() - start
    same = sum(len(o) for o in ours) == sum(len(m.faces) for m in base)
    area = np.isclose(sum(trimesh.triangles.area(o).sum() for o in ours),
                      sum(m.area for m in base))
    print(f"extrusion of {len(buildings)} footprints: numpy prisms {ours_s:.2f} s, trimesh "
          f"extrude_polygon {base_s:.2f} s, ratio {base_s / ours_s:.1f}x "
          f"(same triangle count: {same}, same surface area: {bool(area)})")


if __name__ == "__main__":
    main()
