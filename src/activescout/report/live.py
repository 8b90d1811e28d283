"""`RerunLiveSink`: the episode streamed to a Rerun viewer while it runs (`run --live`).

It mirrors :class:`activescout.episode.recorder.EpisodeRecorder`'s interface
(``control_step(**)``, ``planning_step(...)``, ``warn``, ``close``) and logs under the
entity paths and frames that the MCAP importer gives a recorded run (``/scout/camera/rgb``
in frame ``camera_image_plane``, ``/tf`` world -> camera, ``/targets/true``, ...), plus the
``/metrics`` scalars of ``activescout view``, so one blueprint (``rerun_view.blueprint``)
lays out both. :class:`TeeRecorder` puts it next to the episode's own recorder::

    recorder = TeeRecorder(recorder, RerunLiveSink(city, intrinsics, address=...))

Rerun is imported only when a sink is made: a run without ``--live`` pays nothing.
Logging is asynchronous (the SDK batches and sends from its own thread).
"""

from __future__ import annotations

import contextlib

import numpy as np

from activescout.camera import Intrinsics, pose_to_matrix
from activescout.recording.mcap_log import GL_TO_OPTICAL, STEP_NS
from activescout.report.plots import target_color
from activescout.report.rerun_view import (
    APP_ID,
    CAMERA_DEPTH,
    CAMERA_RGB,
    METRICS_ENTITY,
    TIMELINES,
    blueprint,
    log_city,
)

FILTER_FLOOR = 1e-3  # filter cells below this fraction of their peak are not shown
IMAGE_PLANE = "camera_image_plane"


class RerunLiveSink:
    """Streams each step to a viewer: spawned (default) or at ``address``
    (``rerun+http://HOST:PORT/proxy``, e.g. a viewer started with ``rerun``)."""

    def __init__(
        self,
        city,
        intrinsics: Intrinsics,
        address: str | None = None,
        recording_id: str | None = None,
        spawn: bool = True,
        stream=None,
    ) -> None:
        import rerun as rr

        self.rr = rr
        self.grid = city.grid
        self.target_altitude_m = city.scene.target_altitude_m
        self.intrinsics = intrinsics
        self.rec = stream or rr.RecordingStream(APP_ID, recording_id=recording_id)
        layout = blueprint([CAMERA_RGB, CAMERA_DEPTH])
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

    # -- the EpisodeRecorder interface ----------------------------------------------
    def control_step(
        self,
        *,
        step,
        pose,
        rgb,
        depth_m,
        true_m,
        estimates_m,
        errors_m,
        visible,
        tracker,
        seen_fraction,
        **_,
    ) -> None:
        rr, rec = self.rr, self.rec
        self._time(step)
        c2w = pose_to_matrix(pose) @ GL_TO_OPTICAL
        rec.log(
            "/tf",
            rr.Transform3D(
                translation=c2w[:3, 3],
                mat3x3=c2w[:3, :3],
                parent_frame="world",
                child_frame="camera",
            ),
        )
        rec.log(
            "/scout/camera/calibration",
            rr.Pinhole(
                image_from_camera=self.intrinsics.matrix(),
                resolution=[self.intrinsics.width_px, self.intrinsics.height_px],
                parent_frame="camera",
                child_frame=IMAGE_PLANE,
            ),
        )
        if rgb is not None:
            rec.log(CAMERA_RGB, rr.Image(rgb), rr.CoordinateFrame(IMAGE_PLANE))
            rec.log(
                CAMERA_DEPTH, rr.DepthImage(depth_m, meter=1.0), rr.CoordinateFrame(IMAGE_PLANE)
            )
        ids = np.arange(len(true_m))
        colors = [target_color(int(i)) for i in ids]
        world = rr.CoordinateFrame("world")
        rec.log(
            "/targets/true", rr.Points3D(true_m, colors=colors, radii=4.0, class_ids=ids), world
        )
        est = np.column_stack([estimates_m, np.full(len(estimates_m), self.target_altitude_m)])
        rec.log("/targets/estimate", rr.Points3D(est, colors=colors, radii=2.5), world)
        weights = tracker.filter_weights()
        keep = weights >= FILTER_FLOOR * weights.max(axis=1, keepdims=True)
        rows, cells = np.nonzero(keep)
        rel = weights[rows, cells] / weights.max(axis=1)[rows]
        rec.log(
            "/tracking/filters",
            rr.Points3D(
                self.grid.points_at(0.0)[cells],
                radii=1.5,
                colors=_filter_colors(rows, tracker.row_target_ids, rel),
            ),
            world,
        )
        seen = self.grid.points_at(0.5)[np.asarray(visible, dtype=bool)]
        rec.log(
            "/tracking/visible_cells",
            rr.Points3D(seen, radii=1.0, colors=[(80, 200, 255, 90)]),
            world,
        )
        for i, e in enumerate(np.asarray(errors_m, dtype=np.float64)):
            rec.log(f"{METRICS_ENTITY}/error/target_{i}", rr.Scalars(e))
        rec.log(f"{METRICS_ENTITY}/error/mean", rr.Scalars(float(np.mean(errors_m))))
        rec.log(f"{METRICS_ENTITY}/seen_fraction", rr.Scalars(float(seen_fraction)))

    def planning_step(self, step, planning_step, plan, trajectory, belief_metrics, timings):
        rr, rec = self.rr, self.rec
        self._time(step)
        world = rr.CoordinateFrame("world")
        w, p, _ = plan.particles.shape
        chosen = np.repeat(np.arange(w) == plan.chosen, p)
        rec.log(
            "/planner/candidates",
            rr.Points3D(
                plan.particles.reshape(-1, 5)[:, :3],
                radii=np.where(chosen, 3.0, 1.5),
                colors=np.where(chosen[:, None], [[255, 60, 60]], [[160, 160, 160]]),
            ),
            world,
        )
        rec.log(
            "/planner/goal",
            rr.Points3D(plan.goal[None, :3], radii=5.0, colors=[(255, 60, 60)]),
            world,
        )
        rec.log(
            "/planner/trajectory",
            rr.LineStrips3D([trajectory.poses[:, :3]], colors=[(31, 79, 209)]),
            world,
        )
        for name, value in (belief_metrics or {}).items():
            if np.isfinite(value):
                rec.log(f"{METRICS_ENTITY}/belief/{name}", rr.Scalars(float(value)))

    def warn(self, step: int, message: str) -> None:
        self._time(step)
        self.rec.log("/log", self.rr.TextLog(message, level="WARN"))

    def close(self) -> None:
        self.rec.flush()

    def _time(self, step: int) -> None:
        seconds = step * STEP_NS / 1e9
        for name in TIMELINES:
            self.rec.set_time(name, duration=seconds)


class TeeRecorder:
    """The episode's recorder plus extra sinks: every call goes to the recorder (whose
    attributes, e.g. ``warnings`` and ``steps_done``, it exposes), then to each sink. A
    sink that fails is dropped with a warning in the recording, never the run."""

    def __init__(self, recorder, *sinks) -> None:
        self._recorder = recorder
        self._sinks = list(sinks)

    def __getattr__(self, name):
        return getattr(self._recorder, name)

    def control_step(self, **kwargs) -> None:
        self._recorder.control_step(**kwargs)
        self._fan_out("control_step", kwargs["step"], (), kwargs)

    def planning_step(self, *args) -> None:
        self._recorder.planning_step(*args)
        self._fan_out("planning_step", args[0], args, {})

    def warn(self, step: int, message: str) -> None:
        self._recorder.warn(step, message)
        self._fan_out("warn", step, (step, message), {})

    def close(self) -> None:
        try:
            self._recorder.close()
        finally:
            for sink in self._sinks:
                with contextlib.suppress(Exception):  # a viewer gone away is no failure
                    sink.close()

    def _fan_out(self, method: str, step: int, args: tuple, kwargs: dict) -> None:
        for sink in list(self._sinks):
            try:
                getattr(sink, method)(*args, **kwargs)
            except Exception as exc:  # a live viewer must never break the recording
                self._sinks.remove(sink)
                self._recorder.warn(step, f"live sink {type(sink).__name__} dropped: {exc}")


def _filter_colors(rows: np.ndarray, row_target_ids, rel_weight: np.ndarray) -> np.ndarray:
    """Each filter's cells in its target's colour (the spare in grey), alpha by weight."""
    base = np.array(
        [(0.5, 0.5, 0.5) if t is None else target_color(int(t))[:3] for t in row_target_ids]
    )
    rgb = (255 * base[rows]).astype(np.uint8)
    alpha = (40 + 215 * np.clip(rel_weight, 0, 1)).astype(np.uint8)
    return np.column_stack([rgb, alpha])
