"""A run in the Rerun viewer: the MCAP's channels plus what an MCAP cannot carry well.

The episode's MCAP already opens in Rerun on its own (``rerun episode.mcap``): its
Foxglove channels become images, point clouds and frame transforms. ``view`` adds, in one
recording:

- the city mesh (from the map cache), in the ``world`` frame;
- the metrics table as scalars: per-target tracking error (coloured like the report's
  figures), the mean error, the seen fraction and the NeRF's ``belief_*`` values;
- a blueprint: the scout camera, its depth, any other image channel (NeRF renders), a
  3-D scene of everything in the world frame (the filters, targets, candidates, mesh;
  each entity can be toggled in the viewer), and the tracking-error plot below.

Everything is on the MCAP importer's log-time timeline, read as a duration, so step
``t`` is at ``t`` seconds (``recording.mcap_log.STEP_NS``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from activescout.errors import UserError
from activescout.recording import run_folder as rf
from activescout.recording import topics
from activescout.recording.mcap_log import STEP_NS
from activescout.recording.topics import CAMERA_DEPTH, CAMERA_RGB
from activescout.report.runs import Run, load_run

APP_ID = "activescout"
# The importer's timelines; with timeline_type="duration_ns" all three read as durations.
TIMELINES = ("message_log_time", "message_publish_time", "timestamp")
TIMELINE = TIMELINES[0]
CITY_ENTITY = "/world/city"
METRICS_ENTITY = "/metrics"
IMAGE_SCHEMAS = ("foxglove.CompressedImage", "foxglove.RawImage")
_POSE_COLUMNS = ("InstancePoses3D:translations", "InstancePoses3D:quaternions")
HIDDEN = ("/__mcap_properties/**", "/__properties/**")
os.environ.setdefault("RERUN_ANALYTICS", "false")  # never phone home from a report tool


def save_rrd(run_dir: Path, out_path: Path, city=None) -> Path:
    """Convert a run (MCAP + metrics + city mesh + blueprint) into one .rrd file."""
    import rerun as rr

    run_dir, out_path = Path(run_dir), Path(out_path)
    mcap = _mcap_path(run_dir)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=run_dir.resolve().name)
    run = load_run(run_dir)
    rec.save(out_path, default_blueprint=blueprint(_image_topics(mcap), run))
    log_run(rec, run, mcap, city if city is not None else _city_or_none(run.map))
    rec.flush()
    rec.disconnect()
    return out_path


def open_in_viewer(run_dir: Path, web: bool = False, web_port: int = 9090) -> None:
    """Convert into a temporary .rrd and open it in the ``rerun`` viewer that ships with
    rerun-sdk (``--web``: serve the web viewer instead, for machines whose GL cannot run
    the native one)."""
    folder = Path(tempfile.mkdtemp(prefix="activescout-view-"))
    rrd = save_rrd(run_dir, folder / f"{Path(run_dir).resolve().name}.rrd")
    command = [rerun_binary(), str(rrd)]
    if web:
        command[1:1] = ["--serve-web", "--web-viewer-port", str(web_port)]
    subprocess.run(command, check=False)


def rerun_binary() -> str:
    """The viewer binary shipped in rerun-sdk's wheel (``rerun_cli/rerun``), not the
    ``rerun`` console script, which is a Python wrapper around it (killing the wrapper
    would leave the viewer running)."""
    try:
        import rerun_cli

        shipped = Path(rerun_cli.__file__).parent / "rerun"
        if shipped.exists():
            return str(shipped)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found:
        return found
    raise UserError("the `rerun` viewer binary was not found; install rerun-sdk (pip)")


def log_run(rec, run: Run, mcap: Path | None, city=None) -> None:
    """Everything of one run into a recording stream (a file, a viewer)."""
    # small and whole first: a viewer shows the city and the complete error plot while
    # it is still reading the images
    if city is not None:
        log_city(rec, city)
    log_metrics(rec, run)
    if mcap is not None:
        send_mcap(rec, mcap)


def send_mcap(rec, mcap: Path) -> None:
    """The MCAP's channels through Rerun's own importer (the same as `rerun mcap convert`);
    ``recover`` reads a log cut off by a crash up to its last complete chunk."""
    from rerun.chunk import McapReader

    reader = McapReader(mcap, timeline_type="duration_ns", recover=True)
    # The clouds carry an identity pose without a position, which the importer turns into
    # null InstancePoses3D translations that `rerun rrd verify` rejects: drop them (the
    # points are in the world frame already).
    rec.send_chunks(reader.stream().drop(components=list(_POSE_COLUMNS)))


def log_city(rec, city) -> None:
    import rerun as rr

    mesh = city.mesh
    colors = getattr(mesh.visual, "vertex_colors", None)
    rec.log(
        CITY_ENTITY,
        rr.Mesh3D(
            vertex_positions=np.asarray(mesh.vertices, dtype=np.float32),
            triangle_indices=np.asarray(mesh.faces, dtype=np.uint32),
            vertex_colors=None if colors is None else np.asarray(colors, dtype=np.uint8),
        ),
        rr.CoordinateFrame("world"),
        static=True,
    )


def log_metrics(rec, run: Run) -> None:
    """The metrics table as time series, one column per call (``send_columns``)."""
    import rerun as rr

    from activescout.report.plots import target_color

    m = run.metrics
    if m.empty:
        return
    seconds = m["step"].to_numpy(np.float64) * STEP_NS / 1e9
    series = {
        f"{METRICS_ENTITY}/error/target_{i}": (f"error_m_{i}", target_color(i))
        for i in run.target_ids
    }
    series[f"{METRICS_ENTITY}/error/mean"] = ("mean_error_m", (0.0, 0.0, 0.0))
    series[f"{METRICS_ENTITY}/seen_fraction"] = ("seen_fraction", (0.3, 0.3, 0.3))
    for column in m.columns:
        if column.startswith("belief_"):
            series[f"{METRICS_ENTITY}/belief/{column.removeprefix('belief_')}"] = (column, None)
    for entity, (column, color) in series.items():
        if column not in m.columns:
            continue
        values = m[column].to_numpy(np.float64)
        keep = np.isfinite(values)
        if not keep.any():
            continue
        style = {"names": column}
        if color is not None:
            style["colors"] = [int(255 * c) for c in color[:3]]
        rec.log(entity, rr.SeriesLines(**style), static=True)
        rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(name, duration=seconds[keep]) for name in TIMELINES],
            columns=rr.Scalars.columns(scalars=values[keep]),
        )


def blueprint(image_topics: list[str], run: Run | None = None):
    """Camera and depth (and other image channels) on the left, the 3-D scene on the
    right, the tracking error below; the timeline set to the control-step time."""
    import rerun.blueprint as rrb

    images = [
        rrb.Spatial2DView(origin=t, name=t.strip("/").replace("/", " "))
        for t in sorted(image_topics, key=lambda t: (t != CAMERA_RGB, t != CAMERA_DEPTH, t))
    ]
    span = _scene_span_m(run)
    scene = rrb.Spatial3DView(
        origin="/",
        name="scene (world frame)",
        contents=[
            "+ /**",
            f"- {METRICS_ENTITY}/**",
            *(f"- {h}" for h in HIDDEN),
            f"- {CAMERA_DEPTH}",
        ],
        spatial_information=rrb.SpatialInformation(target_frame="world", show_axes=True),
        eye_controls=rrb.EyeControls3D(
            position=(0.0, -1.2 * span, 0.9 * span),
            look_target=(0.0, 0.0, 0.0),
            eye_up=(0.0, 0.0, 1.0),
        ),
        overrides=_cloud_styles(run),
    )
    plot = rrb.TimeSeriesView(origin=f"{METRICS_ENTITY}/error", name="tracking error (m)")
    top = rrb.Horizontal(rrb.Vertical(*images), scene, column_shares=[1, 2]) if images else scene
    return rrb.Blueprint(
        rrb.Vertical(top, plot, row_shares=[3, 1]),
        time_panel(),
        collapse_panels=False,
    )


def time_panel():
    """The time panel on the control-step timeline, following the newest data where the
    SDK's blueprint can say so: ``TimePanel(play_state=...)`` up to rerun-sdk 0.44; from
    0.45 the play state belongs to the viewer (its control API), not to the blueprint."""
    import inspect

    import rerun.blueprint as rrb

    options = {"timeline": TIMELINE}
    if "play_state" in inspect.signature(rrb.TimePanel).parameters:
        options["play_state"] = "following"
    return rrb.TimePanel(**options)


def _cloud_styles(run: Run | None) -> dict:
    """Point sizes (metres) and colours for the MCAP's clouds, which carry neither: the
    targets in their report colours, the filters and the seen cells see-through."""
    import rerun as rr

    from activescout.report.plots import target_color

    n = run.n_targets if run is not None and run.n_targets else 4
    k = max(1.0, _scene_span_m(run) / 300.0)  # points stay visible over a whole city
    colors = [[int(255 * c) for c in target_color(i)[:3]] for i in range(n)]
    styles = {
        topics.TARGETS_TRUE: dict(radii=7.0 * k, colors=colors),
        topics.TARGETS_ESTIMATE: dict(radii=4.0 * k, colors=colors),
        topics.FILTERS: dict(radii=3.0 * k, colors=[[230, 40, 160, 150]]),
        topics.VISIBLE_CELLS: dict(radii=2.0 * k, colors=[[60, 200, 255, 70]]),
        topics.CANDIDATES: dict(radii=3.0 * k, colors=[[120, 120, 120]]),
        topics.GOAL: dict(radii=8.0 * k, colors=[[255, 50, 50]]),
        topics.TRAJECTORY: dict(radii=2.0 * k, colors=[[31, 79, 209]]),
    }
    return {path: rr.Points3D.from_fields(**style).visualizer() for path, style in styles.items()}


def _scene_span_m(run: Run | None) -> float:
    if run is None or run.metrics.empty:
        return 300.0
    xy = run.metrics[["x_m", "y_m"]].to_numpy()
    return float(max(100.0, np.abs(xy).max() * 2.0))


def _image_topics(mcap: Path) -> list[str]:
    from rerun.chunk import McapReader

    info = McapReader(mcap, recover=True).info()
    return [c.topic for c in info.channels if c.schema and c.schema.name in IMAGE_SCHEMAS]


def _mcap_path(run_dir: Path) -> Path:
    mcap = Path(run_dir) / rf.LOG
    if not mcap.is_file():
        raise UserError(f"{run_dir} has no {rf.LOG}; give a run folder made by `activescout run`")
    return mcap


def _city_or_none(name: str):
    from activescout.maps.store import built_maps, load_city

    return load_city(name) if name in built_maps() else None
