"""The episode log: an MCAP file of Foxglove protobuf messages.

Foxglove schemas (not custom ones) so that `rerun episode.mcap` and Foxglove show every
channel with no plug-in. Time is simulated time: control step ``t`` is logged at
``t * STEP_NS``, so two runs with one seed write identical messages.

The file is written as it goes: :meth:`EpisodeLog.end_step` closes the current chunk
and flushes it, so one chunk holds one control step (with the planning step that began
there) and a crash loses at most the step in progress. A hard kill (SIGKILL, power loss)
leaves the file without its summary and footer: streaming readers (:func:`read_log`,
Rerun's importer with recovery) still read it, the mcap library's default reader does
not until :mod:`activescout.recording.recover` rebuilds it. While a run writes its log
it holds an exclusive ``flock`` on the file (released by the kernel when the process
dies, however it dies), so recovery can tell a killed run from one still running.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema
from PIL import Image
from scipy.spatial.transform import Rotation

from activescout.camera import Intrinsics, pose_to_matrix
from activescout.recording import topics

STEP_NS = 1_000_000_000  # one control step = one second of simulated time
WORLD, CAMERA = "world", "camera"
# OpenGL camera (x right, y up, looking down -z) -> optical frame (x right, y down,
# looking down +z), the convention of image viewers and of CameraCalibration.
GL_TO_OPTICAL = np.diag([1.0, -1.0, -1.0, 1.0])
DEPTH_QUANTUM_M = 0.01  # depth is stored to the centimetre: finer than the depth buffer
# resolution at city ranges, and it lets zstd compress the float image several-fold.

# end_step closes every chunk; this size only splits a single step larger than it (NeRF
# renders and point clouds on top of a full-size camera stay well below).
CHUNK_LIMIT_BYTES = 64 << 20

_F32 = PackedElementField.FLOAT32


def open_writer(file) -> Writer:
    """The MCAP writer of every episode log (and of a recovered one): zstd chunks."""
    return Writer(file, compression=CompressionType.ZSTD, chunk_size=CHUNK_LIMIT_BYTES)


def lock_for_writing(file) -> None:
    """Mark ``file`` as being written by this process (see :func:`is_being_written`)."""
    try:
        import fcntl
    except ImportError:  # no flock here: recovery takes every log without a footer as cut
        return
    with contextlib.suppress(OSError):  # a file system without locks never stops a run
        fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


def is_being_written(path: Path) -> bool:
    """True while a live process holds the log's write lock (:func:`lock_for_writing`)."""
    try:
        import fcntl
    except ImportError:
        return False
    with open(path, "rb") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        except OSError:
            return False
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    return False


class EpisodeLog:
    """Typed writers for each channel of an episode; one instance per run."""

    def __init__(self, path: Path, intrinsics: Intrinsics) -> None:
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
        lock_for_writing(self._file)
        self._writer = open_writer(self._file)
        self._writer.start(profile="", library="activescout")
        self._file.flush()  # the magic and header on disk: a log killed before its first
        # step is an empty log, not an empty file
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.intrinsics = intrinsics
        self.counts: dict[str, int] = {}

    # -- plumbing ---------------------------------------------------------------------
    def write(self, topic: str, message, step: int) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            name = type(message).DESCRIPTOR.full_name
            if name not in self._schemas:
                self._schemas[name] = register_schema(self._writer, type(message))
            channel = self._writer.register_channel(
                topic, MessageEncoding.Protobuf, self._schemas[name]
            )
            self._channels[topic] = channel
        t_ns = step * STEP_NS
        self._writer.add_message(
            channel, t_ns, message.SerializeToString(), t_ns, sequence=self.counts.get(topic, 0)
        )
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def end_step(self) -> None:
        """Close the chunk in progress and push it to disk: the step is now durable."""
        self._writer.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._writer.finish()
            self._file.close()

    # -- channels ---------------------------------------------------------------------
    def camera(
        self,
        step: int,
        pose: np.ndarray,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        prefix: str = topics.SCOUT_CAMERA,
    ) -> None:
        """RGB (PNG), z-depth (32FC1, metres; 0 = sky); for the scout's own camera also
        its calibration and frame. Other image sources (the NeRF's renders, at their own
        resolution) get a frame of their own so viewers do not project them through the
        scout camera's calibration."""
        stamp = _stamp(step)
        own_camera = prefix == topics.SCOUT_CAMERA
        frame = image_frame(prefix)
        self.write(
            f"{prefix}/rgb",
            CompressedImage(timestamp=stamp, frame_id=frame, data=_png(rgb), format="png"),
            step,
        )
        depth = (np.round(depth_m / DEPTH_QUANTUM_M) * DEPTH_QUANTUM_M).astype("<f4")
        h, w = depth.shape
        self.write(
            f"{prefix}/depth",
            RawImage(
                timestamp=stamp,
                frame_id=frame,
                width=w,
                height=h,
                encoding="32FC1",
                step=4 * w,
                data=depth.tobytes(),
            ),
            step,
        )
        if own_camera:
            self.write(f"{prefix}/calibration", self._calibration(stamp), step)
            self.transform(step, pose)

    def transform(self, step: int, pose: np.ndarray) -> None:
        c2w = pose_to_matrix(pose) @ GL_TO_OPTICAL
        stamp = _stamp(step)
        self.write(
            topics.TF,
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD,
                child_frame_id=CAMERA,
                translation=_vec(c2w[:3, 3]),
                rotation=_quat(c2w[:3, :3]),
            ),
            step,
        )
        self.pose(topics.SCOUT_POSE, step, pose)

    def pose(self, topic: str, step: int, pose: np.ndarray) -> None:
        """The camera pose (5,) as a PoseInFrame in the world frame (optical axes)."""
        c2w = pose_to_matrix(pose) @ GL_TO_OPTICAL
        self.write(
            topic,
            PoseInFrame(
                timestamp=_stamp(step),
                frame_id=WORLD,
                pose={"position": _vec(c2w[:3, 3]), "orientation": _quat(c2w[:3, :3])},
            ),
            step,
        )

    def points(
        self, topic: str, step: int, xyz_m: np.ndarray, fields: dict[str, np.ndarray] | None = None
    ) -> None:
        """A point cloud in the world frame with extra float32 fields per point."""
        xyz_m = np.asarray(xyz_m, dtype=np.float32).reshape(-1, 3)
        columns = {"x": xyz_m[:, 0], "y": xyz_m[:, 1], "z": xyz_m[:, 2], **(fields or {})}
        packed = np.column_stack([np.asarray(c, dtype=np.float32) for c in columns.values()])
        self.write(
            topic,
            PointCloud(
                timestamp=_stamp(step),
                frame_id=WORLD,
                pose={"position": {}, "orientation": {"w": 1.0}},  # full pose: viewers need both
                point_stride=4 * len(columns),
                fields=[
                    PackedElementField(name=n, offset=4 * i, type=_F32)
                    for i, n in enumerate(columns)
                ],
                data=np.ascontiguousarray(packed, dtype="<f4").tobytes(),
            ),
            step,
        )

    def text(self, step: int, message: str, level: int = Log.INFO, name: str = "episode") -> None:
        self.write(
            topics.LOG, Log(timestamp=_stamp(step), level=level, message=message, name=name), step
        )

    def _calibration(self, stamp: Timestamp) -> CameraCalibration:
        k = self.intrinsics.matrix()
        p = np.column_stack([k, np.zeros(3)])
        return CameraCalibration(
            timestamp=stamp,
            frame_id=CAMERA,
            width=self.intrinsics.width_px,
            height=self.intrinsics.height_px,
            distortion_model="",
            K=k.ravel().tolist(),
            R=np.eye(3).ravel().tolist(),
            P=p.ravel().tolist(),
        )


def image_frame(prefix: str) -> str:
    """The frame of the images under ``prefix``: ``camera`` for the scout's own camera
    (the frame of its calibration and ``/tf``), else the prefix as one name
    (``/scout_1/camera`` -> ``scout_1_camera``, ``/nerf`` -> ``nerf``)."""
    return CAMERA if prefix == topics.SCOUT_CAMERA else prefix.strip("/").replace("/", "_")


def _stamp(step: int) -> Timestamp:
    return Timestamp(
        seconds=step * STEP_NS // 1_000_000_000, nanos=(step * STEP_NS) % 1_000_000_000
    )


def _vec(v: np.ndarray) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(rotation: np.ndarray) -> dict:
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _png(rgb: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(buffer, format="PNG", compress_level=1)
    return buffer.getvalue()


def read_log(path: Path, topics: list[str] | None = None) -> tuple[list[tuple], bool]:
    """Decoded messages of a log, in file order, as ``(topic, log_time_ns, message)``.

    Also reads a log cut off by a crash: it returns every message before the cut and
    ``complete=False`` (second item) instead of raising."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from mcap_protobuf.decoder import DecoderFactory

    out, complete = [], True
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
        try:
            for _, channel, message, decoded in reader.iter_decoded_messages(
                topics=topics, log_time_order=False
            ):
                out.append((channel.topic, message.log_time, decoded))
        except (McapError, EOFError, ValueError):
            complete = False
    return out, complete
