"""The live Rerun view (report/live.py) on a few synthetic steps of two scouts: no episode,
a second or so. What it logs is read back from the recording it writes."""

from types import SimpleNamespace

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import McapReader, RrdReader

from activescout.camera import Intrinsics
from activescout.recording import topics
from activescout.recording.mcap_log import EpisodeLog
from activescout.recording.sink import ControlStep
from activescout.report.rerun_view import METRICS_ENTITY

INTRINSICS = Intrinsics(8, 6, 90.0)
POSES = np.array([[0.0, 0.0, 100.0, 0.0, -45.0], [60.0, 0.0, 100.0, 90.0, -45.0]])
STEPS = 2


def _images(k: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Scout k's (rgb, depth_m) at ``step``: a flat picture its own, so a mix-up shows."""
    h, w = INTRINSICS.height_px, INTRINSICS.width_px
    rgb = np.full((h, w, 3), 40 * k + step, dtype=np.uint8)
    return rgb, np.full((h, w), 10.0 * (k + 1) + step, dtype=np.float32)


def _control_step(step: int, n_cells: int) -> ControlStep:
    rgb, depth_m = _images(0, step)
    weights = np.full((3, n_cells), 1.0 / n_cells)
    weights[0, step] = 1.0  # a peak, so the floor keeps one cell of filter 0
    return ControlStep(
        step=step, planning_step=0, pose=POSES[0], rgb=rgb, depth_m=depth_m,
        true_m=np.array([[0.0, 0.0, 1.0], [10.0, 5.0, 1.0]]),
        estimates_m=np.array([[1.0, 0.0], [10.0, 3.0]]), errors_m=np.array([1.0, 2.0]),
        detections=[], visible=np.arange(n_cells) < 5, filter_weights=weights,
        filter_target_ids=[0, 1, None], seen_fraction=0.25, timings={},
        scout_poses=POSES, scout_images=[_images(1, step)],
    )


def _plan(pose: np.ndarray):
    particles = np.broadcast_to(pose, (3, 2, 5)).copy()
    trajectory = SimpleNamespace(poses=np.linspace(pose, pose + [30, 0, 0, 0, 0], 4))
    return SimpleNamespace(particles=particles, chosen=1, goal=pose + [30, 0, 0, 0, 0]), trajectory


@pytest.fixture
def live_rrd(tmp_path, small_city):
    """What the sink logs of two scouts' steps, by entity (:func:`_by_entity`)."""
    from activescout.report.live import RerunLiveSink

    stream = rr.RecordingStream("activescout-test", recording_id="live-fast")
    stream.save(tmp_path / "live.rrd")
    sink = RerunLiveSink(small_city, INTRINSICS, stream=stream, n_scouts=2)
    n_cells = small_city.grid.n_cells
    for step in range(STEPS):
        if step == 0:
            sink.planning_step(step, 0, *_plan(POSES[0]), {"loss": 0.5}, {})
            sink.scout_plan(step, 1, *_plan(POSES[1]))
        sink.control_step(_control_step(step, n_cells))
    sink.warn(1, "a warning")
    sink.close()
    stream.disconnect()
    return _by_entity(RrdReader(tmp_path / "live.rrd").stream())


def _by_entity(stream) -> dict[str, dict[str, list]]:
    """Every entity's components, each as the list of its logged rows (static or not)."""
    out: dict[str, dict[str, list]] = {}
    for chunk in stream.to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:  # Archetype:component, not a time or row-id column
                out.setdefault(chunk.entity_path, {}).setdefault(name, []).extend(
                    batch.column(name).to_pylist())
    return out


def test_the_live_view_shows_both_scouts_images_poses_filters_and_errors(live_rrd, small_city):
    extra = topics.extra_scout
    for entity, component in [
        (topics.CAMERA_RGB, "Image:buffer"),
        (topics.CAMERA_DEPTH, "DepthImage:buffer"),
        (extra(1, "camera/rgb"), "Image:buffer"),
        (extra(1, "camera/depth"), "DepthImage:buffer"),
        (topics.SCOUT_POSE, "Points3D:positions"),
        (extra(1, "pose"), "Points3D:positions"),
        (f"{extra(1, 'pose')}/heading", "Arrows3D:vectors"),
        (topics.TF, "Transform3D:translation"),
        (topics.FILTERS, "Points3D:positions"),
        (topics.TARGETS_TRUE, "Points3D:positions"),
        (topics.TARGETS_ESTIMATE, "Points3D:positions"),
        (f"{METRICS_ENTITY}/error/target_0", "Scalars:scalars"),
        (f"{METRICS_ENTITY}/error/target_1", "Scalars:scalars"),
        (f"{METRICS_ENTITY}/error/mean", "Scalars:scalars"),
    ]:
        rows = live_rrd.get(entity, {}).get(component, [])
        assert len(rows) == STEPS, (entity, component, len(rows))
    for entity in (topics.GOAL, topics.TRAJECTORY, extra(1, "goal"), extra(1, "trajectory"),
                   topics.CANDIDATES, f"{METRICS_ENTITY}/belief/loss", topics.LOG):
        assert entity in live_rrd, entity
    # each scout's own picture under its own name, step by step
    for k in (0, 1):
        rgb = live_rrd[f"{topics.scout_camera(k)}/rgb"]["Image:buffer"]
        assert [row[0][0] for row in rgb] == [_images(k, s)[0][0, 0, 0] for s in range(STEPS)]
    errors = live_rrd[f"{METRICS_ENTITY}/error/mean"]["Scalars:scalars"]
    assert errors == [[1.5], [1.5]]
    # the filters: every cell of the two flat rows (one a target's, one the spare), the
    # peak alone of the other
    n_points = [len(row) for row in live_rrd[topics.FILTERS]["Points3D:positions"]]
    assert n_points == [2 * small_city.grid.n_cells + 1] * STEPS
    assert [len(row) for row in live_rrd[topics.VISIBLE_CELLS]["Points3D:positions"]] == [5, 5]


def test_the_live_view_names_and_frames_images_as_view_imports_the_mcap(live_rrd, tmp_path):
    """Every image entity and its frame are those Rerun's importer gives the MCAP of the
    same two scouts (what `activescout view` shows), and the live layout lists them."""
    from activescout.report.live import image_topics

    log = EpisodeLog(tmp_path / "episode.mcap", INTRINSICS)
    for step in range(STEPS):
        for k, pose in enumerate(POSES):
            log.camera(step, pose, *_images(k, step), prefix=topics.scout_camera(k))
        log.end_step()
    log.close()
    reader = McapReader(tmp_path / "episode.mcap", timeline_type="duration_ns", recover=True)
    imported = _by_entity(reader.stream())

    def frames(by_entity):
        return {entity: components["CoordinateFrame:frame"][0]
                for entity, components in by_entity.items()
                if "/camera/" in entity and "CoordinateFrame:frame" in components}

    assert frames(live_rrd) == frames(imported)
    assert frames(live_rrd)[topics.extra_scout(1, "camera/rgb")] == ["scout_1_camera_image_plane"]
    assert sorted(image_topics(2)) == sorted(frames(imported))
    assert image_topics(1) == [topics.CAMERA_RGB, topics.CAMERA_DEPTH]  # one scout: as ever
