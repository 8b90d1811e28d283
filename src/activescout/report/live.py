"""`RerunLiveSink`: the episode streamed to a Rerun viewer while it runs (`run --live`).

It is a :class:`activescout.recording.sink.Recorder`, as the run folder's recorder is,
and logs under the entity paths and frames that the MCAP importer gives a recorded run
(the topics of :mod:`activescout.recording.topics`: ``/scout/camera/rgb`` in frame
``camera_image_plane``, ``/tf`` world -> camera, ``/targets/true``, ...; with several
scouts every scout's position and heading, ``/scout/pose`` and ``/scout_k/pose``, its
goal and planned path, ``/planner/...`` and ``/scout_k/{goal,trajectory}``, each scout in
its own colour, and its camera images, ``/scout_k/camera/{rgb,depth}`` in frame
``scout_k_camera_image_plane``; the camera frustum is scout 0's, as in the MCAP), plus
the ``/metrics`` scalars of ``activescout view``, so one blueprint
(``rerun_view.blueprint``) lays out both. :class:`activescout.recording.sink.TeeRecorder`
puts it next to the episode's own recorder::

    recorder = TeeRecorder(recorder, RerunLiveSink(city, intrinsics, address=...))

Rerun is imported only when a sink is made: a run without ``--live`` pays nothing.
Logging is asynchronous (the SDK batches and sends from its own thread).
"""

from __future__ import annotations

import numpy as np

from activescout.camera import Intrinsics, pose_to_matrix
from activescout.recording import topics
from activescout.recording.mcap_log import GL_TO_OPTICAL, STEP_NS, image_frame
from activescout.recording.sink import ControlStep
from activescout.report.plots import scout_color, target_color
from activescout.report.rerun_view import (
    APP_ID,
    METRICS_ENTITY,
    TIMELINES,
    blueprint,
    log_city,
)

FILTER_FLOOR = 1e-3  # filter cells below this fraction of their peak are not shown


def image_plane(prefix: str) -> str:
    """The frame Rerun's MCAP importer gives the images under ``prefix``: the frame of
    the MCAP's images plus ``_image_plane`` (``camera_image_plane``)."""
    return f"{image_frame(prefix)}_image_plane"


IMAGE_PLANE = image_plane(topics.SCOUT_CAMERA)


class RerunLiveSink:
    """Streams each step to a viewer: spawned (default) or at ``address``
    (``rerun+http://HOST:PORT/proxy``, e.g. a viewer started with ``rerun``); the layout
    has an image view for each camera of ``n_scouts`` scouts."""

    def __init__(
        self,
        city,
        intrinsics: Intrinsics,
        address: str | None = None,
        recording_id: str | None = None,
        spawn: bool = True,
        stream=None,
        n_scouts: int = 1,
    ) -> None:
        import rerun as rr

        self.rr = rr
        self.grid = city.grid
        self.target_altitude_m = city.scene.target_altitude_m
        self.intrinsics = intrinsics
        self.rec = stream or rr.RecordingStream(APP_ID, recording_id=recording_id)
        layout = blueprint(image_topics(n_scouts))
        if stream is None:
            if address:
                self.rec.connect_grpc(address, default_blueprint=layout)
            elif spawn:
                self.rec.spawn(default_blueprint=layout)
        log_city(self.rec, city)
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for i in range(16):  # series styles up front: colours match the report's figures
            self.rec.log(
                f"{METRICS_ENTITY}/error/target_{i}",
                rr.SeriesLines(
                    colors=[int(255 * c) for c in target_color(i)], names=f"error_m_{i}"
                ),
                static=True,
            )

    # -- the Recorder protocol -------------------------------------------------------
    #: The live view shows the images the episode renders; it asks for none of its own.
    record_images = False

    def control_step(self, record: ControlStep) -> None:
        step = record.step
        rr, rec = self.rr, self.rec
        self._time(step)
        c2w = pose_to_matrix(record.pose) @ GL_TO_OPTICAL
        rec.log(
            topics.TF,
            rr.Transform3D(
                translation=c2w[:3, 3],
                mat3x3=c2w[:3, :3],
                parent_frame="world",
                child_frame="camera",
            ),
        )
        rec.log(
            topics.CAMERA_CALIBRATION,
            rr.Pinhole(
                image_from_camera=self.intrinsics.matrix(),
                resolution=[self.intrinsics.width_px, self.intrinsics.height_px],
                parent_frame="camera",
                child_frame=IMAGE_PLANE,
            ),
        )
        self._scout_poses(record)
        images = [(record.rgb, record.depth_m), *record.scout_images]
        for k, (rgb, depth_m) in enumerate(images):
            if rgb is not None:
                self._camera_images(topics.scout_camera(k), rgb, depth_m)
        ids = np.arange(len(record.true_m))
        colors = [target_color(int(i)) for i in ids]
        world = rr.CoordinateFrame("world")
        rec.log(
            topics.TARGETS_TRUE,
            rr.Points3D(record.true_m, colors=colors, radii=4.0, class_ids=ids),
            world,
        )
        est = np.column_stack(
            [record.estimates_m, np.full(len(record.estimates_m), self.target_altitude_m)]
        )
        rec.log(topics.TARGETS_ESTIMATE, rr.Points3D(est, colors=colors, radii=2.5), world)
        weights = record.filter_weights
        keep = weights >= FILTER_FLOOR * weights.max(axis=1, keepdims=True)
        rows, cells = np.nonzero(keep)
        rel = weights[rows, cells] / weights.max(axis=1)[rows]
        rec.log(
            topics.FILTERS,
            rr.Points3D(
                self.grid.points_at(0.0)[cells],
                radii=1.5,
                colors=_filter_colors(rows, record.filter_target_ids, rel),
            ),
            world,
        )
        seen = self.grid.points_at(0.5)[np.asarray(record.visible, dtype=bool)]
        rec.log(
            topics.VISIBLE_CELLS,
            rr.Points3D(seen, radii=1.0, colors=[(80, 200, 255, 90)]),
            world,
        )
        for i, e in enumerate(np.asarray(record.errors_m, dtype=np.float64)):
            rec.log(f"{METRICS_ENTITY}/error/target_{i}", rr.Scalars(e))
        rec.log(f"{METRICS_ENTITY}/error/mean", rr.Scalars(float(np.mean(record.errors_m))))
        rec.log(f"{METRICS_ENTITY}/seen_fraction", rr.Scalars(float(record.seen_fraction)))

    def planning_step(self, step, planning_step, plan, trajectory, belief_metrics, timings):
        rr, rec = self.rr, self.rec
        self._time(step)
        world = rr.CoordinateFrame("world")
        w, p, _ = plan.particles.shape
        chosen = np.repeat(np.arange(w) == plan.chosen, p)
        rec.log(
            topics.CANDIDATES,
            rr.Points3D(
                plan.particles.reshape(-1, 5)[:, :3],
                radii=np.where(chosen, 3.0, 1.5),
                colors=np.where(chosen[:, None], [[255, 60, 60]], [[160, 160, 160]]),
            ),
            world,
        )
        self._plan(0, plan, trajectory)
        for name, value in (belief_metrics or {}).items():
            if np.isfinite(value):
                rec.log(f"{METRICS_ENTITY}/belief/{name}", rr.Scalars(float(value)))

    def scout_plan(self, step: int, scout: int, plan, trajectory) -> None:
        """Scout ``scout`` >= 1: its goal and planned path (its candidates: planning.csv)."""
        self._time(step)
        self._plan(scout, plan, trajectory)

    def _plan(self, scout: int, plan, trajectory) -> None:
        rr = self.rr
        goal, path = ((topics.GOAL, topics.TRAJECTORY) if scout == 0 else
                      (topics.extra_scout(scout, "goal"), topics.extra_scout(scout, "trajectory")))
        world = rr.CoordinateFrame("world")
        self.rec.log(goal, rr.Points3D(plan.goal[None, :3], radii=5.0, colors=[(255, 60, 60)]),
                     world)
        self.rec.log(path, rr.LineStrips3D([trajectory.poses[:, :3]],
                                           colors=[_rgb(scout_color(scout))]), world)

    def _scout_poses(self, record: ControlStep) -> None:
        """Every scout's position and heading (yaw, pitch) as a point and a 20 m arrow."""
        rr = self.rr
        poses = np.atleast_2d(record.pose if record.scout_poses is None else record.scout_poses)
        heading = -pose_to_matrix(poses)[:, :3, 2]  # the OpenGL camera looks along -z
        world = rr.CoordinateFrame("world")
        for k, (pose, direction) in enumerate(zip(poses, heading, strict=True)):
            entity = topics.SCOUT_POSE if k == 0 else topics.extra_scout(k, "pose")
            color = [_rgb(scout_color(k))]
            self.rec.log(entity, rr.Points3D(pose[None, :3], radii=4.0, colors=color,
                                             labels=[f"scout {k}"]), world)
            self.rec.log(f"{entity}/heading", rr.Arrows3D(origins=pose[None, :3],
                                                         vectors=20.0 * direction[None],
                                                         colors=color), world)

    def _camera_images(self, prefix: str, rgb: np.ndarray, depth_m: np.ndarray) -> None:
        """RGB and depth under ``prefix`` in the frame the MCAP importer gives them."""
        rr = self.rr
        plane = rr.CoordinateFrame(image_plane(prefix))
        self.rec.log(f"{prefix}/rgb", rr.Image(rgb), plane)
        self.rec.log(f"{prefix}/depth", rr.DepthImage(depth_m, meter=1.0), plane)

    def belief_snapshot(self, step: int, pose: np.ndarray, snapshot: dict) -> None:
        """The belief's view (the NeRF's render, its solid voxels) is in the recording
        only: the live view shows what the scout sees."""

    def warn(self, step: int, message: str) -> None:
        self._time(step)
        self.rec.log(topics.LOG, self.rr.TextLog(message, level="WARN"))

    def close(self) -> None:
        self.rec.flush()

    def _time(self, step: int) -> None:
        seconds = step * STEP_NS / 1e9
        for name in TIMELINES:
            self.rec.set_time(name, duration=seconds)


def image_topics(n_scouts: int) -> list[str]:
    """The image entities of ``n_scouts`` scouts, as ``activescout view`` finds them in
    the MCAP: every scout's ``camera/rgb`` and ``camera/depth``."""
    return [f"{topics.scout_camera(k)}/{name}" for k in range(n_scouts)
            for name in ("rgb", "depth")]


def _rgb(color) -> tuple[int, int, int]:
    return tuple(int(255 * c) for c in color[:3])


def _filter_colors(rows: np.ndarray, row_target_ids, rel_weight: np.ndarray) -> np.ndarray:
    """Each filter's cells in its target's colour (the spare in grey), alpha by weight."""
    base = np.array(
        [(0.5, 0.5, 0.5) if t is None else target_color(int(t))[:3] for t in row_target_ids]
    )
    rgb = (255 * base[rows]).astype(np.uint8)
    alpha = (40 + 215 * np.clip(rel_weight, 0, 1)).astype(np.uint8)
    return np.column_stack([rgb, alpha])
