"""Recovery of an episode log cut off by a hard kill (recording/recover.py): a real
SIGKILL of a running episode, cuts at every kind of offset, and the CLI's contract."""

from __future__ import annotations

import io
import os
import re
import signal
import struct
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_EPISODE
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image
from typer.testing import CliRunner

from activescout.camera import Intrinsics
from activescout.errors import UserError
from activescout.recording.mcap_log import STEP_NS, EpisodeLog, is_being_written, read_log
from activescout.recording.recover import (
    PARTIAL_SUFFIX,
    cut_logs,
    is_complete,
    recover_log,
    recover_run,
)
from activescout.recording.topics import (
    CAMERA_DEPTH,
    CAMERA_RGB,
    CANDIDATES,
    FILTERS,
    SCOUT_POSE,
    TARGETS_ESTIMATE,
    TARGETS_TRUE,
    TF,
)

ROOT = Path(__file__).parents[1]
CHUNK_OPCODE = 0x06
# A long episode on the synthetic city, run in a child process that the test kills.
EPISODE = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from conftest import BOXES, tiny_episode
from activescout.episode.runner import run_episode
from activescout.maps.synthetic import box_city
config = tiny_episode(planning_steps=40, control_steps=5, seed=3)
run_episode(config, Path(sys.argv[1]), city=box_city(BOXES))
"""
STEP_TOPICS = (CAMERA_RGB, CAMERA_DEPTH, TF, SCOUT_POSE,
               TARGETS_TRUE, TARGETS_ESTIMATE, FILTERS)
SURVEY_STEPS = TINY_EPISODE["survey_images"]  # the first planning step is at this step
KILL_AFTER_ROWS = SURVEY_STEPS + 2


def complete_rows(metrics: Path) -> int:
    """Rows of metrics.csv that end in a newline (a kill may leave half a row)."""
    return max(0, metrics.read_bytes().count(b"\n") - 1) if metrics.exists() else 0


def kill_when(command: list[str], metrics: Path, rows: int, timeout_s: float = 300.0) -> int:
    """Start ``command``, SIGKILL it once ``metrics`` has ``rows`` complete rows; the rows
    it had when it died."""
    child = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout_s
    try:
        while complete_rows(metrics) < rows:
            assert child.poll() is None, child.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the episode did not get going in time"
            time.sleep(0.02)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    return complete_rows(metrics)


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("killed") / "run"
    code = EPISODE.format(tests=str(ROOT / "tests"))
    rows = kill_when([sys.executable, "-c", code, str(run)], run / "metrics.csv",
                     KILL_AFTER_ROWS)
    return run, rows


def by_step(path: Path) -> dict[str, dict[int, object]]:
    """Decoded messages through the mcap library's default (seeking) reader."""
    out: dict[str, dict[int, object]] = defaultdict(dict)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out[channel.topic][message.log_time // STEP_NS] = decoded
    return out


def rrd_steps(rrd: Path) -> dict[str, set[int]]:
    """Per entity, the control steps (message log time) an .rrd holds rows at."""
    from rerun.chunk import RrdReader

    steps: dict[str, set[int]] = defaultdict(set)
    for chunk in RrdReader(rrd).stream().to_chunks():
        if chunk.is_static or "message_log_time" not in chunk.timeline_names:
            continue
        times = chunk.to_record_batch().column("message_log_time").cast("int64")
        steps[chunk.entity_path].update(int(t) // STEP_NS for t in times.to_pylist())
    return steps


@pytest.mark.slow
def test_a_sigkilled_episode_is_recovered_with_every_completed_step(killed_run, tmp_path):
    from activescout.report.rerun_view import rerun_binary

    run, rows = killed_run
    log = run / "episode.mcap"
    assert not (run / "summary.json").exists() and not is_complete(log)
    with open(log, "rb") as f, pytest.raises(Exception):  # noqa: B017 - what the user met
        list(make_reader(f).iter_messages())
    assert cut_logs(run) == [log]
    streamed, complete = read_log(log)
    assert not complete

    done = subprocess.run([sys.executable, "-m", "activescout.cli.main", "recover", str(run)],
                          cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert len(done.stdout.strip().splitlines()) == 1
    steps = int(re.search(r"recovered (\d+) control steps", done.stdout).group(1))
    # the log is flushed before the step's metrics row: it may hold one step more
    assert steps in (rows, rows + 1), (steps, rows)
    partial = run / f"episode.mcap{PARTIAL_SUFFIX}"
    assert partial.exists() and is_complete(log)

    got = by_step(log)
    for topic in STEP_TOPICS:
        assert sorted(got[topic]) == list(range(steps)), topic
    for step in range(steps):
        rgb = np.asarray(Image.open(io.BytesIO(got[CAMERA_RGB][step].data)))
        assert rgb.shape == (64, 64, 3)
        depth = got[CAMERA_DEPTH][step]
        assert (depth.width, depth.height, len(depth.data)) == (64, 64, 64 * 64 * 4)
        cloud = got[TARGETS_TRUE][step]
        assert len(cloud.data) == cloud.point_stride * 4  # four targets
        assert got[TF][step].parent_frame_id == "world"
    assert sorted(got[CANDIDATES]) == [SURVEY_STEPS]  # the first planning step
    # exactly the messages a streaming reader sees in the cut-off original
    original, _ = read_log(partial)
    rebuilt, complete = read_log(log)
    assert complete
    assert [(t, ns, m.SerializeToString()) for t, ns, m in rebuilt] == [
        (t, ns, m.SerializeToString()) for t, ns, m in original
    ]
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == len(original)
    assert summary.statistics.chunk_count == steps  # one chunk per control step

    rrd = tmp_path / "recovered.rrd"
    convert = subprocess.run(
        [rerun_binary(), "mcap", "convert", str(log), "-o", str(rrd)],
        capture_output=True, text=True,
    )
    assert convert.returncode == 0, convert.stderr[-2000:]
    seen = rrd_steps(rrd)
    for topic in STEP_TOPICS:
        assert seen[topic] == set(range(steps)), topic

    kept = partial.read_bytes()
    again = subprocess.run([sys.executable, "-m", "activescout.cli.main", "recover", str(run)],
                           cwd=ROOT, capture_output=True, text=True)
    assert again.returncode == 0 and "nothing to recover" in again.stdout
    assert partial.read_bytes() == kept


def write_log(path: Path, n_steps: int) -> EpisodeLog:
    """An episode log of ``n_steps`` flushed steps, left open (as a kill leaves it)."""
    log = EpisodeLog(path, Intrinsics(16, 12, 90.0))
    rng = np.random.default_rng(0)
    for step in range(n_steps):
        rgb = rng.integers(0, 255, (12, 16, 3), dtype=np.uint8)
        log.camera(step, np.array([0, 0, 50, 10.0 * step, -45]), rgb,
                   rng.uniform(0, 100, (12, 16)).astype(np.float32))
        log.points(TARGETS_TRUE, step, rng.uniform(size=(3, 3)), {"target": np.arange(3)})
        log.end_step()
    return log


def chunk_ends(data: bytes) -> list[int]:
    """Byte offsets where each chunk record of an MCAP ends (its framing, read here)."""
    ends, offset = [], 8
    while offset + 9 <= len(data):
        opcode, length = data[offset], struct.unpack_from("<Q", data, offset + 1)[0]
        offset += 9 + length
        if opcode == CHUNK_OPCODE:
            ends.append(offset)
    return ends


def test_a_cut_anywhere_keeps_every_whole_chunk_and_nothing_else(tmp_path):
    """Cuts inside the header, in a chunk's length field, its data, its message index,
    exactly at a chunk's end: the rebuilt file holds the whole chunks' steps, complete."""
    source = tmp_path / "full.mcap"
    log = write_log(source, 4)
    data = source.read_bytes()
    log.close()
    ends = chunk_ends(data)
    assert len(ends) == 4 and ends[-1] <= len(data)
    cuts = sorted({9, 20, *np.linspace(max(8, ends[0] - 400), len(data), 40).astype(int).tolist(),
                   *ends, *(e - 1 for e in ends), *(e + 5 for e in ends)})
    for cut in cuts:
        cut_file = tmp_path / f"cut{cut}" / "episode.mcap"
        cut_file.parent.mkdir()
        cut_file.write_bytes(data[:cut])
        recovery = recover_log(cut_file)
        whole = sum(end <= cut for end in ends)
        assert recovery.steps == whole, cut
        assert recovery.messages == 6 * whole, cut  # 5 camera + 1 cloud
        got = by_step(cut_file)
        for topic in (CAMERA_RGB, TF, TARGETS_TRUE):
            assert sorted(got.get(topic, {})) == list(range(whole)), (cut, topic)
        assert cut_file.with_name("episode.mcap.partial").read_bytes() == data[:cut]


def test_a_complete_log_and_a_running_one_are_left_alone(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    log = write_log(run / "episode.mcap", 2)
    # the writer's lock: a running episode is no crash
    assert is_being_written(run / "episode.mcap")
    assert cut_logs(run) == []
    with pytest.raises(UserError, match="still being written"):
        recover_run(run)
    log.close()
    assert not is_being_written(run / "episode.mcap") and is_complete(run / "episode.mcap")
    assert recover_run(run) == [] and not (run / "episode.mcap.partial").exists()


def test_a_log_killed_before_its_first_step_recovers_empty(tmp_path):
    path = tmp_path / "episode.mcap"
    EpisodeLog(path, Intrinsics(16, 12, 90.0))._file.close()  # dies before end_step
    assert path.stat().st_size > 8  # the header was flushed at the start
    recovery = recover_log(path)
    assert (recovery.steps, recovery.messages, recovery.last_step) == (0, 0, None)
    assert by_step(path) == {}


def test_recover_of_a_pretraining_flight_too(tmp_path):
    """Every cut-off log of the folder (the offline variant's pretrain_episode.mcap)."""
    run = tmp_path / "run"
    run.mkdir()
    for name, steps in (("pretrain_episode.mcap", 3), ("episode.mcap", 2)):
        write_log(run / "full.mcap", steps)._file.close()
        (run / "full.mcap").rename(run / name)
    result = CliRunner().invoke(_app(), ["recover", str(run)])
    assert result.exit_code == 0, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 2
    assert "episode.mcap: recovered 2 control steps" in lines[0]
    assert "pretrain_episode.mcap: recovered 3 control steps" in lines[1]


@pytest.mark.parametrize("case", ["no folder", "no magic", "no log"])
def test_cli_recover_bad_input_is_one_error_line(cli, tmp_path, case):
    run = tmp_path / "run"
    if case != "no folder":
        run.mkdir()
    if case == "no magic":
        (run / "episode.mcap").write_bytes(b"step,x_m\n0,1\n")
    code, lines = cli("recover", run)
    assert code == 2
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    expected = {"no folder": "does not exist", "no magic": "no MCAP magic",
                "no log": "has no episode.mcap"}[case]
    assert expected in lines[0]
    if case == "no magic":  # nothing written or renamed
        assert sorted(p.name for p in run.iterdir()) == ["episode.mcap"]


def _app():
    from activescout.cli.main import app

    return app
