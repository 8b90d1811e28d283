import numpy as np
import pytest
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from activescout.camera import Intrinsics
from activescout.recording.mcap_log import EpisodeLog, read_log
from activescout.recording.metrics import all_found_step, tracking_error_summary
from activescout.recording.topics import (
    CAMERA_CALIBRATION,
    CAMERA_DEPTH,
    CAMERA_RGB,
    SCOUT_POSE,
    TARGETS_TRUE,
    TF,
)


def write_steps(path, n_steps, close=True):
    log = EpisodeLog(path, Intrinsics(16, 12, 90.0))
    rng = np.random.default_rng(0)
    for step in range(n_steps):
        rgb = rng.integers(0, 255, (12, 16, 3), dtype=np.uint8)
        depth = rng.uniform(0, 100, (12, 16)).astype(np.float32)
        log.camera(step, np.array([0, 0, 50, 10.0 * step, -45]), rgb, depth)
        log.points(TARGETS_TRUE, step, rng.uniform(size=(3, 3)), {"target": np.arange(3)})
        log.end_step()
    if close:
        log.close()
    return log


def messages(path, reader_cls=None):
    with open(path, "rb") as f:
        reader = (
            reader_cls(f, decoder_factories=[DecoderFactory()])
            if reader_cls
            else make_reader(f, decoder_factories=[DecoderFactory()])
        )
        return [(c.topic, m.log_time, msg) for _, c, m, msg in reader.iter_decoded_messages()]


def test_log_reads_back_with_expected_counts_and_content(tmp_path):
    path = tmp_path / "episode.mcap"
    write_steps(path, 3)
    got = messages(path)
    topics = [t for t, _, _ in got]
    for topic in (
        CAMERA_RGB,
        CAMERA_DEPTH,
        CAMERA_CALIBRATION,
        TF,
        SCOUT_POSE,
        TARGETS_TRUE,
    ):
        assert topics.count(topic) == 3, topic
    depth = next(m for t, _, m in got if t == CAMERA_DEPTH)
    assert depth.DESCRIPTOR.full_name == RawImage.DESCRIPTOR.full_name
    assert depth.encoding == "32FC1"
    image = np.frombuffer(depth.data, dtype="<f4").reshape(depth.height, depth.width)
    assert image.max() <= 100.0 and image.min() >= 0.0
    cloud = next(m for t, _, m in got if t == TARGETS_TRUE)
    assert cloud.DESCRIPTOR.full_name == PointCloud.DESCRIPTOR.full_name
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "target"]
    assert sorted({lt for _, lt, _ in got}) == [0, 1_000_000_000, 2_000_000_000]


def test_log_cut_off_mid_run_keeps_every_completed_step(tmp_path):
    """A crash during step 3 (no summary, no footer) still leaves steps 0-2 readable."""
    path = tmp_path / "episode.mcap"
    log = write_steps(path, 3, close=False)
    log.camera(3, np.zeros(5), np.zeros((12, 16, 3), np.uint8), np.zeros((12, 16), np.float32))
    # the process dies here: step 3 was never flushed, the file never finished
    got, complete = read_log(path)
    assert not complete
    assert [t for t, *_ in got].count(CAMERA_RGB) == 3


def test_each_control_step_is_one_chunk_flushed_at_its_end(tmp_path):
    """What a hard kill can lose is the step in progress: step ``t`` is on disk, whole, in
    a chunk of its own once ``end_step`` returns."""
    path = tmp_path / "episode.mcap"
    log = write_steps(path, 3, close=False)
    on_disk = path.stat().st_size
    log.close()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.chunk_count == 3
    assert [(c.message_start_time, c.message_end_time) for c in summary.chunk_indexes] == [
        (t * 1_000_000_000, t * 1_000_000_000) for t in range(3)
    ]
    assert max(c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes) <= on_disk


def test_tracking_error_summary_definitions():
    errors = np.array([[10.0, 100.0], [20.0, 300.0], [0.0, 200.0]])
    s = tracking_error_summary(errors)
    assert s["te_mean_m"] == pytest.approx((10 + 200) / 2)
    assert s["te_min_m"] == pytest.approx((0 + 100) / 2)
    assert s["te_max_m"] == pytest.approx((20 + 300) / 2)


def test_all_found_step_is_where_every_error_stays_below_the_threshold():
    errors = np.array([[50.0, 90.0], [10.0, 90.0], [30.0, 5.0], [10.0, 5.0], [3.0, 1.0]])
    assert all_found_step(errors, 20.0) == 3
    assert all_found_step(errors[:3], 20.0) is None  # still lost at the end
    assert all_found_step(np.zeros((4, 2)), 20.0) == 0


class _Calls:
    """A recorder that notes each call of the Recorder protocol (and can fail on one)."""

    record_images = True

    def __init__(self, fail_on: str = "") -> None:
        self.calls: list[tuple] = []
        self.fail_on = fail_on
        self.warnings: list[str] = []
        self.steps_done = 0

    def _note(self, name, *args):
        if name == self.fail_on:
            raise ConnectionError("viewer gone")
        self.calls.append((name, *args))

    def control_step(self, record):
        self._note("control_step", record.step)
        self.steps_done = record.step + 1

    def planning_step(self, step, planning_step, plan, trajectory, belief_metrics, timings):
        self._note("planning_step", step, planning_step)

    def belief_snapshot(self, step, pose, snapshot):
        self._note("belief_snapshot", step)

    def warn(self, step, message):
        self._note("warn", step)
        self.warnings.append(message)

    def close(self):
        self._note("close")


def _control_step(step: int):
    from activescout.recording.sink import ControlStep

    return ControlStep(step=step, planning_step=-1, pose=np.zeros(5), rgb=None, depth_m=None,
                       true_m=np.zeros((1, 3)), estimates_m=np.zeros((1, 2)),
                       errors_m=np.zeros(1), detections=[], visible=np.zeros(4, bool),
                       filter_weights=np.full((2, 4), 0.25), filter_target_ids=[0, None],
                       seen_fraction=0.0, timings={})


def test_the_tee_forwards_every_call_and_drops_a_sink_that_fails():
    from activescout.recording.sink import TeeRecorder

    recorder, good, bad = _Calls(), _Calls(), _Calls(fail_on="planning_step")
    tee = TeeRecorder(recorder, good, bad)
    tee.control_step(_control_step(0))
    tee.planning_step(1, 0, None, None, {}, {})
    tee.belief_snapshot(1, np.zeros(5), {})
    tee.control_step(_control_step(1))
    tee.close()
    # the recorder saw everything, then the sink's drop as a warning of its own
    assert recorder.calls == [("control_step", 0), ("planning_step", 1, 0), ("warn", 1),
                              ("belief_snapshot", 1), ("control_step", 1), ("close",)]
    assert good.calls == [("control_step", 0), ("planning_step", 1, 0),
                          ("belief_snapshot", 1), ("control_step", 1), ("close",)]
    assert bad.calls == [("control_step", 0)]  # dropped at its failure, closed no more
    assert tee.warnings == ["live sink _Calls dropped: viewer gone"]
    assert tee.steps_done == 2 and tee.record_images
