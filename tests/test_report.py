"""`activescout report` / `view` / the live sink on real short episodes (two policies,
two seeds) recorded by the episode runner into a synthetic city."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import SHORT_EPISODE, tiny_episode
from PIL import Image
from typer.testing import CliRunner

from activescout.errors import UserError
from activescout.recording.metrics import tracking_error_summary
from activescout.recording.topics import (
    CAMERA_DEPTH,
    CAMERA_RGB,
    CANDIDATES,
    FILTERS,
    TARGETS_TRUE,
    TF,
)
from activescout.report.build import write_report
from activescout.report.runs import load_run, load_runs, method_label, paper_method
from activescout.report.table import paper_table, to_latex, to_markdown, with_paper

POLICIES, SEEDS = ("gt-mi", "gt-map"), (1, 2)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, small_city):
    from activescout.episode.runner import run_episode

    root = tmp_path_factory.mktemp("sweep")
    for policy in POLICIES:
        for seed in SEEDS:
            config = tiny_episode(policy=policy, seed=seed, **SHORT_EPISODE)
            run_episode(config, root / "runs" / policy / f"s{seed}", city=small_city)
    return root / "runs"


@pytest.fixture(scope="module")
def report(sweep, tmp_path_factory, small_city):
    out = tmp_path_factory.mktemp("report")
    return write_report([sweep], out, city_loader=lambda name: small_city)


def _recomputed(folder: Path) -> dict[str, float]:
    metrics = pd.read_csv(folder / "metrics.csv")
    errors = metrics[[c for c in metrics.columns if c.startswith("error_m_")]].to_numpy()
    return tracking_error_summary(errors)


@pytest.mark.slow
def test_table_numbers_equal_those_recomputed_from_the_metrics(sweep, report):
    table = report.table.set_index(["map", "method", "target_policy"])
    assert len(table) == 2
    for policy in POLICIES:
        row = table.loc[("boxes", policy, "active")]
        assert row["seeds"] == 2 and row["seed_list"] == "1 2"
        per_seed = [_recomputed(sweep / policy / f"s{seed}") for seed in SEEDS]
        for measure in ("te_mean_m", "te_min_m", "te_max_m"):
            values = np.array([s[measure] for s in per_seed])
            assert row[measure] == pytest.approx(values.mean(), rel=1e-12)
            assert row[f"{measure[:-2]}_std_m"] == pytest.approx(values.std(), rel=1e-12)
    # the runner's own summary agrees (one TE definition)
    run = load_run(sweep / "gt-mi" / "s1")
    assert run.tracking_error()["te_mean_m"] == pytest.approx(run.summary["te_mean_m"])
    # the written CSV carries the same numbers
    written = pd.read_csv(report.out_dir / "table.csv")
    assert written["te_mean_m"].to_numpy() == pytest.approx(report.table["te_mean_m"], rel=1e-5)


@pytest.mark.slow
def test_the_top500_table_takes_its_errors_from_the_top500_columns(sweep, tmp_path):
    report = write_report([sweep], tmp_path / "r", plots_per_run=False, estimator="top500")
    table = report.table.set_index(["map", "method", "target_policy"])
    metrics = [pd.read_csv(sweep / "gt-mi" / f"s{seed}" / "metrics.csv") for seed in SEEDS]
    columns = [c for c in metrics[0].columns if c.startswith("error_top500_m_")]
    expected = np.mean([tracking_error_summary(m[columns].to_numpy())["te_mean_m"]
                        for m in metrics])
    row = table.loc[("boxes", "gt-mi", "active")]
    assert row["estimator"] == "top500" and row["te_mean_m"] == pytest.approx(expected)
    assert "| boxes | gt-mi | active | top500 | 2 |" in report.markdown
    # the per-run table gives both
    assert {"mean_te_mean_m", "top500_te_mean_m", "median_te_mean_m"} <= set(
        report.per_run.columns)
    done = subprocess.run(
        [sys.executable, "-m", "activescout.cli.main", "report", str(sweep),
         "--out", str(tmp_path / "x"), "--estimator", "mode"],
        capture_output=True, text=True, cwd=Path(__file__).parents[1],
    )
    assert done.returncode == 2 and not (tmp_path / "x").exists()
    assert done.stderr.strip() == (
        "error: unknown estimator 'mode'; choose one of mean, top500, median")


@pytest.mark.slow
def test_files_exist_and_plots_are_real_images(report):
    out = report.out_dir
    for name in ("table.md", "table.csv", "table.tex", "runs.csv", "comparison.png"):
        assert (out / name).stat().st_size > 100, name
    assert r"\toprule" in (out / "table.tex").read_text()
    assert "| boxes | gt-mi | active | mean | 2 |" in (out / "table.md").read_text()
    pngs = sorted(out.rglob("*.png"))
    assert len(pngs) == 1 + 2 * len(POLICIES) * len(SEEDS)  # comparison + TE + trajectory
    for png in pngs:
        pixels = np.asarray(Image.open(png).convert("L"), dtype=np.float64)
        assert min(pixels.shape) > 250, png
        assert pixels.std() > 10, f"{png} looks blank"
        assert (png.with_suffix(".pdf")).read_bytes().startswith(b"%PDF"), png
    # the trajectory plot drew the buildings of the city it was given
    traj = np.asarray(Image.open(next(out.rglob("trajectory.png"))).convert("RGB"))
    grey = np.all(np.abs(traj.astype(int) - 0xB9) < 4, axis=-1)
    assert grey.mean() > 0.01


@pytest.mark.slow
def test_cut_off_run_is_reported_up_to_its_last_complete_step(sweep, tmp_path):
    """A run killed mid-step: no summary, metrics.csv ends in half a row, MCAP cut."""
    crashed = tmp_path / "crashed"
    shutil.copytree(sweep / "gt-mi" / "s1", crashed)
    (crashed / "summary.json").unlink()
    metrics = (crashed / "metrics.csv").read_bytes()
    lines = metrics.splitlines(keepends=True)
    kept = 1 + 9  # header + 9 complete steps
    (crashed / "metrics.csv").write_bytes(b"".join(lines[:kept]) + lines[kept][:40])
    mcap = (crashed / "episode.mcap").read_bytes()
    (crashed / "episode.mcap").write_bytes(mcap[: len(mcap) * 2 // 3])

    run = load_run(crashed)
    assert run.steps == 9 and run.status == "crashed"
    assert any("partial line" in w for w in run.warnings)
    assert any("last complete step (9 steps)" in w for w in run.warnings)
    full = pd.read_csv(sweep / "gt-mi" / "s1" / "metrics.csv")
    errors = full[[f"error_m_{i}" for i in run.target_ids]].to_numpy()[:9]
    assert run.tracking_error() == pytest.approx(tracking_error_summary(errors))
    result = write_report([crashed], tmp_path / "out", plots_per_run=True)
    assert result.per_run["steps"].tolist() == [9]
    assert any("no summary.json" in w for w in result.warnings)
    assert (tmp_path / "out" / "runs" / "crashed" / "tracking_error.png").exists()


def test_a_run_in_progress_reads_running_and_a_dead_one_crashed(tmp_path):
    """No summary.json either way: a live writer's lock on the log tells them apart."""
    from activescout.camera import Intrinsics
    from activescout.recording.mcap_log import EpisodeLog

    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "metrics.csv").write_text("step,error_m_0\n0,12.5\n1,10.0\n2,7")  # mid-row
    log = EpisodeLog(folder / "episode.mcap", Intrinsics(16, 12, 90.0))  # takes the lock
    run = load_run(folder)
    assert run.status == "running" and run.steps == 2
    assert [w for w in run.warnings if "still running" in w and "(2 steps)" in w]
    assert not [w for w in run.warnings if "partial line" in w or "killed" in w]
    log.close()  # the process that held the lock is gone: the same folder is a crash
    run = load_run(folder)
    assert run.status == "crashed"
    assert [w for w in run.warnings if "killed" in w]


@pytest.mark.parametrize("written", ["nothing", "header"])
@pytest.mark.slow
def test_a_run_with_no_complete_step_counts_as_no_seed(sweep, tmp_path, small_city, written):
    """A run before its first step (or in an offline run's pretraining flight): its
    metrics.csv is empty or holds the header only. It is listed, warned about, drawn
    nowhere, and no seed of the table's row (which would count it with a NaN spread)."""
    runs = tmp_path / "runs"
    shutil.copytree(sweep / "gt-mi" / "s1", runs / "s1")
    started = runs / "s2"
    shutil.copytree(sweep / "gt-mi" / "s2", started)
    (started / "summary.json").unlink()
    header = (started / "metrics.csv").read_bytes().splitlines(keepends=True)[0]
    (started / "metrics.csv").write_bytes(header if written == "header" else b"")
    result = write_report([runs], tmp_path / "out", city_loader=lambda name: small_city)
    assert len(result.per_run) == 2
    assert (tmp_path / "out" / "runs" / "s1" / "tracking_error.png").exists()
    assert not (tmp_path / "out" / "runs" / "s2").exists()
    row = result.table.set_index("method").loc["gt-mi"]
    assert row["seeds"] == 1 and not pd.isna(row["te_mean_std_m"])
    assert row["te_mean_m"] == pytest.approx(load_run(runs / "s1").tracking_error()["te_mean_m"])
    assert any("s2: no complete step yet" in w for w in result.warnings)


@pytest.mark.slow
def test_folder_without_runs_is_a_clear_error(tmp_path):
    with pytest.raises(UserError, match="no runs found"):
        load_runs([tmp_path])
    done = subprocess.run(
        [sys.executable, "-m", "activescout.cli.main", "report", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=Path(__file__).parents[1],
    )
    assert done.returncode == 2
    assert "error: no runs found" in done.stderr


@pytest.mark.slow
def test_cli_report_prints_the_table_and_compares_with_the_paper(sweep, tmp_path):
    from activescout.cli.main import app

    result = CliRunner().invoke(
        app, ["report", str(sweep), "--out", str(tmp_path), "--compare-paper", "--no-plots"]
    )
    assert result.exit_code == 0, result.output
    assert "4 runs; 6 files written" in result.output  # the table is above, sized to the tty
    markdown = (tmp_path / "table.md").read_text()
    assert "paper TE mean (m)" in markdown and "| boxes | gt-map | active | mean | 2 |" in markdown


def test_paper_table_and_comparison():
    paper = paper_table()
    assert len(paper) == 10 and set(paper["map"]) == {"philly_cc", "nyc_stuy"}
    gt_mi = paper.set_index(["map", "method"]).loc[("philly_cc", "gt-mi")]
    assert gt_mi["te_mean_m"] == 124.671 and gt_mi["te_max_std_m"] == 92.670
    ours = pd.DataFrame(
        [
            {
                "map": "philly_cc",
                "method": "gt-mi",
                "target_policy": "active",
                "seeds": 3,
                "te_mean_m": 100.0,
                "te_mean_std_m": 1.0,
                "te_min_m": 1.0,
                "te_min_std_m": 0.1,
                "te_max_m": 500.0,
                "te_max_std_m": 9.0,
            }
        ]
    )
    both = with_paper(ours)
    assert len(both) == 5  # our row joined, the other four Philly methods alongside
    row = both.set_index("method").loc["gt-mi"]
    assert row["paper_te_mean_m"] == 124.671 and row["te_mean_m"] == 100.0
    latex = to_latex(both)
    assert r"124.671 $\pm$ 20.088" in latex and r"100.000 $\pm$ 1.000" in latex


def test_the_paper_pairs_our_nerf_variants_by_role_whatever_the_profile():
    def config(**fields):
        return {"policy": "nerf-mi", "nerf_profile": "cpu-fast", **fields}

    assert paper_method({"policy": "gt-mi"}) == "GTmap+MI"
    assert paper_method({"policy": "gt-random"}) is None  # not in the paper's table
    assert paper_method(config(nerf_steps=100)) == "NeRF:4k+MI"  # cpu-fast's full training
    assert paper_method(config(nerf_steps=50)) == "NeRF:2k+MI"
    assert paper_method(config(nerf_steps=30)) is None
    assert paper_method(config(nerf_steps=50, pretrain_steps=40)) == "offlineNeRF+MI"
    assert paper_method(config(nerf_steps=4000, nerf_profile="paper")) == "NeRF:4k+MI"
    assert paper_method({"policy": "nerf-var", "nerf_steps": 100}) is None
    ours = pd.DataFrame([
        {"map": "nyc_stuy", "method": m, "target_policy": "active", "seeds": 3,
         "te_mean_m": te, "te_mean_std_m": 1.0, "te_min_m": 1.0, "te_min_std_m": 0.1,
         "te_max_m": 500.0, "te_max_std_m": 9.0, "paper_method": pm}
        for m, te, pm in [("nerf-mi:0.1k", 74.2, "NeRF:4k+MI"), ("nerf-mi:0.05k", 74.2,
                          "NeRF:2k+MI"), ("gt-random", 90.0, None)]
    ])
    both = with_paper(ours).set_index("method")
    assert both.loc["nerf-mi:0.1k", "paper_te_mean_m"] == 145.057
    assert both.loc["nerf-mi:0.05k", "paper_te_mean_m"] == 144.363
    assert pd.isna(both.loc["gt-random", "paper_te_mean_m"])
    # the paper's rows nobody stands for are kept under the paper's labels, ours empty
    assert {"gt-mi", "gt-map", "nerf-mi:offline (paper)"} <= set(both.index)
    assert "nerf-mi:4k (paper)" not in both.index and len(both) == 6
    assert ("| nyc_stuy | nerf-mi:0.1k | active | - | 3 | 74.200 ± 1.000 | 1.000 ± 0.100 | "
            "500.000 ± 9.000 | NeRF:4k+MI | 145.057 ± 34.356 |") in to_markdown(with_paper(ours))


def test_method_labels():
    assert method_label({"policy": "gt-mi"}) == "gt-mi"
    assert method_label({"policy": "nerf-mi", "nerf_steps": 2000}) == "nerf-mi:2k"
    assert method_label({"policy": "nerf-mi", "nerf_steps": 4000}) == "nerf-mi:4k"
    assert method_label({"policy": "nerf-mi", "pretrain_steps": 40}) == "nerf-mi:offline"
    # two profiles never share a row; the default one goes unnamed
    assert method_label({"policy": "nerf-mi", "nerf_steps": 100,
                         "nerf_profile": "cpu-fast"}) == "nerf-mi:0.1k"
    assert method_label({"policy": "nerf-mi", "nerf_steps": 100,
                         "nerf_profile": "cpu-fine"}) == "nerf-mi:0.1k (cpu-fine)"
    assert method_label({"policy": "nerf-map", "nerf_steps": 4000,
                         "nerf_profile": "paper"}) == "nerf-map:4k (paper)"
    # the paper's NeRF rows sit next to runs of our `paper` profile
    methods = set(paper_table()["method"])
    assert {"nerf-mi:4k (paper)", "nerf-mi:2k (paper)", "nerf-mi:offline (paper)"} <= methods


def _archetypes(rrd: Path) -> tuple[set[str], set[str]]:
    from rerun.chunk import RrdReader

    schema = RrdReader(rrd).stream().collect().schema()
    return set(schema.archetypes()), set(schema.entity_paths())


@pytest.mark.slow
def test_view_save_writes_an_rrd_rerun_loads_back(sweep, tmp_path, small_city):
    from activescout.report.rerun_view import rerun_binary, save_rrd

    rrd = save_rrd(sweep / "gt-mi" / "s2", tmp_path / "run.rrd", city=small_city)
    archetypes, entities = _archetypes(rrd)
    for name in (
        "EncodedImage",
        "Image",
        "Points3D",
        "Transform3D",
        "Pinhole",
        "Mesh3D",
        "Scalars",
    ):
        assert f"rerun.archetypes.{name}" in archetypes, name
    for entity in (
        CAMERA_RGB,
        CAMERA_DEPTH,
        TF,
        FILTERS,
        TARGETS_TRUE,
        "/world/city",
        "/metrics/error/target_0",
    ):
        assert entity in entities, entity
    verify = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(rrd)], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stderr[-2000:]


@pytest.mark.slow
def test_cli_view_save_on_a_cut_off_run(sweep, tmp_path):
    from activescout.cli.main import app

    crashed = tmp_path / "crashed"
    shutil.copytree(sweep / "gt-map" / "s1", crashed)
    mcap = (crashed / "episode.mcap").read_bytes()
    (crashed / "episode.mcap").write_bytes(mcap[: len(mcap) // 2])
    out = tmp_path / "cut.rrd"
    result = CliRunner().invoke(app, ["view", str(crashed), "--save", str(out)])
    assert result.exit_code == 0, result.output
    # the cut-off log is rebuilt first (one line), its original kept
    assert "episode.mcap: recovered" in result.output and "control steps" in result.output
    assert (crashed / "episode.mcap.partial").read_bytes() == mcap[: len(mcap) // 2]
    archetypes, _ = _archetypes(out)
    assert {"rerun.archetypes.EncodedImage", "rerun.archetypes.Transform3D"} <= archetypes


@pytest.mark.slow
def test_cli_report_recovers_a_cut_off_log(sweep, tmp_path):
    from activescout.cli.main import app

    crashed = tmp_path / "runs" / "crashed"
    shutil.copytree(sweep / "gt-mi" / "s2", crashed)
    mcap = (crashed / "episode.mcap").read_bytes()
    (crashed / "episode.mcap").write_bytes(mcap[: len(mcap) * 3 // 4])
    result = CliRunner().invoke(
        app, ["report", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--no-plots"]
    )
    assert result.exit_code == 0, result.output
    assert "crashed/episode.mcap: recovered" in result.output
    assert (crashed / "episode.mcap.partial").exists()


@pytest.mark.slow
def test_live_sink_streams_an_episode_without_changing_it(sweep, tmp_path, small_city, monkeypatch):
    """Wired as the lead will: the runner's recorder wrapped in a TeeRecorder."""
    import rerun as rr

    from activescout.camera import Intrinsics
    from activescout.episode import runner
    from activescout.recording.sink import TeeRecorder
    from activescout.report.live import RerunLiveSink

    config = tiny_episode(policy="gt-mi", seed=1, **SHORT_EPISODE)
    stream = rr.RecordingStream("activescout-test", recording_id="live")
    stream.save(tmp_path / "live.rrd")
    sink = RerunLiveSink(small_city, Intrinsics(64, 64, 90.0), stream=stream)
    original = runner.EpisodeRecorder
    monkeypatch.setattr(
        runner, "EpisodeRecorder", lambda *a, **k: TeeRecorder(original(*a, **k), sink)
    )
    summary = runner.run_episode(config, tmp_path / "run", city=small_city)
    stream.flush()
    stream.disconnect()
    # the same seed without the sink recorded the same episode
    assert summary["te_mean_m"] == pytest.approx(
        load_run(sweep / "gt-mi" / "s1").summary["te_mean_m"]
    )
    archetypes, entities = _archetypes(tmp_path / "live.rrd")
    for name in (
        "Image",
        "DepthImage",
        "Points3D",
        "Transform3D",
        "Pinhole",
        "Mesh3D",
        "Scalars",
        "LineStrips3D",
    ):
        assert f"rerun.archetypes.{name}" in archetypes, name
    assert {CAMERA_RGB, FILTERS, CANDIDATES} <= entities


def _listening(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


# the server's own .rrd ends without Rerun's footer when it is stopped; it reads whole
@pytest.mark.filterwarnings("ignore:RRD file has no footer")
@pytest.mark.slow  # end to end: a real Rerun server process (~3 s of CPU, and its start)
def test_run_live_streams_to_a_viewer_server(tmp_path, small_city):
    """`run --live --live-address`: the episode reaches a real Rerun server over gRPC (a
    headless `rerun --save` on loopback, standing in for a viewer)."""
    import signal
    import socket
    import time

    from activescout.episode.runner import run_episode
    from activescout.report.rerun_view import rerun_binary

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    received = tmp_path / "received.rrd"
    server = subprocess.Popen(
        [rerun_binary(), "--bind", "127.0.0.1", "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120  # the server's first start can be slow on a busy CPU
        while not _listening(port):
            assert server.poll() is None, server.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the rerun server did not start"
            time.sleep(0.1)
        config = tiny_episode(policy="gt-mi", seed=1, **SHORT_EPISODE)
        summary = run_episode(config, tmp_path / "run", city=small_city, live=True,
                              live_address=f"rerun+http://127.0.0.1:{port}/proxy")
    finally:
        server.send_signal(signal.SIGINT)  # Ctrl-C: the server writes what it has, ends
        try:
            server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            server.kill()  # the assertions below then say what did not arrive
            server.wait()
        server.stderr.close()
    assert summary["status"] == "complete" and summary["warnings"] == []
    archetypes, entities = _archetypes(received)
    for name in ("Image", "DepthImage", "Points3D", "Transform3D", "Mesh3D", "Scalars"):
        assert f"rerun.archetypes.{name}" in archetypes, name
    assert {CAMERA_RGB, FILTERS, "/world/city"} <= entities
