"""`activescout sweep`: grid, identity, resume, executors (local processes and Ray), failures.

Episodes are tiny (a synthetic city of boxes saved under a temporary maps folder, so
workers load it by name through ACTIVESCOUT_MAPS_DIR, which they inherit).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import SHORT_EPISODE, TINY_EPISODE
from typer.testing import CliRunner

from activescout.episode.config import EpisodeConfig
from activescout.errors import UserError
from activescout.maps import save_city
from activescout.maps.store import MAPS_ENV
from activescout.maps.synthetic import box_city
from activescout.recording import run_folder as rf
from activescout.sweep import (
    MANIFEST,
    InlineExecutor,
    LocalExecutor,
    SweepSpec,
    is_complete,
    load_sweep_file,
    parse_sets,
    report_function,
    report_sweep,
    run_sweep,
)
from activescout.sweep.worker import episode_runner

# conftest's short episode as sweep settings (the map and policy are the grid's)
TINY = {**{k: v for k, v in TINY_EPISODE.items() if k not in ("map", "policy")},
        **SHORT_EPISODE}
TINY_SETS = [arg for k, v in TINY.items() for arg in ("--set", f"{k}={v}")]
GRID = SweepSpec(maps=("tiny",), policies=("gt-mi", "gt-map"), seeds=(3, 4), settings=TINY)
PAIR = SweepSpec(maps=("tiny",), policies=("gt-mi",), seeds=(3, 4), settings=TINY)  # in GRID
TE = ("te_mean_m", "te_min_m", "te_max_m")


@pytest.fixture(scope="module")
def maps_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("maps")
    save_city(box_city([(-60, -60, -20, 60, 40), (40, -100, 100, -40, 30)], name="tiny"),
              folder / "tiny")
    previous = os.environ.get(MAPS_ENV)
    os.environ[MAPS_ENV] = str(folder)  # read by the workers, which inherit it
    yield folder
    if previous is None:
        os.environ.pop(MAPS_ENV)
    else:
        os.environ[MAPS_ENV] = previous


@pytest.fixture(scope="module")
def one_by_one(maps_dir, tmp_path_factory):
    """The grid's runs made one by one, in this process, with the plain runner."""
    root = tmp_path_factory.mktemp("direct")
    from activescout.episode.runner import run_episode

    return {run.name: run_episode(run.config, root / run.name) for run in GRID.runs()}


@pytest.fixture(scope="module")
def local_sweep(maps_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweeps") / "local"
    return sweep_and_close(LocalExecutor(workers=2), GRID, out)


def sweep_and_close(executor, spec, out: Path):
    """``run_sweep`` on an executor made for it, closed after (its workers end)."""
    try:
        return run_sweep(spec, out, executor)
    finally:
        executor.close()


def assert_same_metrics(summaries: dict, expected: dict) -> None:
    assert set(summaries) == set(expected)
    for name, summary in summaries.items():
        assert summary["status"] == "complete", (name, summary.get("error"))
        assert summary["steps"] == expected[name]["steps"]
        for key in TE:
            assert summary[key] == pytest.approx(expected[name][key], rel=1e-9), (name, key)


# ---------- the grid and run identity ----------


def test_grid_names_carry_the_axes_and_a_hash_of_the_whole_config():
    runs = SweepSpec(maps=("a", "b"), policies=("gt-mi", "gt-map"), seeds=(72, 80),
                     settings=TINY).runs()
    assert len(runs) == 8 and len({r.name for r in runs}) == 8
    assert runs[0].name.startswith("a-gt-mi-active-s72-")
    assert runs[0].name.endswith(runs[0].config_hash) and len(runs[0].config_hash) == 8
    # any setting changes the hash, so two configs never share a folder
    other = SweepSpec(maps=("a",), policies=("gt-mi",), seeds=(72,),
                      settings={**TINY, "lambda_": 3.0}).runs()[0]
    assert other.name != runs[0].name and other.config_hash != runs[0].config_hash
    varied = SweepSpec(maps=("a",), policies=("gt-mi",), seeds=(72,), settings=TINY,
                       vary={"lambda_": (1.0, 10.0)}).runs()
    assert [r.config.lambda_ for r in varied] == [1.0, 10.0]
    assert "-lambda1.0-" in varied[0].name


def test_set_values_and_sweep_file(tmp_path):
    assert parse_sets(["planning_steps=2", "kernel=gaussian", "lambda=3", "record_images=false"]
                      ) == {"planning_steps": 2, "kernel": "gaussian", "lambda_": 3.0,
                            "record_images": False}
    path = tmp_path / "sweep.toml"
    path.write_text('maps = ["tiny"]\npolicies = ["gt-mi", "gt-map"]\nseeds = [72, 80]\n'
                    '[settings]\nplanning_steps = 2\n[vary]\nlambda = [1, 10]\n')
    spec = SweepSpec(**load_sweep_file(path))
    assert spec.seeds == (72, 80) and spec.settings == {"planning_steps": 2}
    assert spec.vary == {"lambda_": (1.0, 10.0)} and len(spec.runs()) == 8


@pytest.mark.parametrize(
    "args, message",
    [
        (["--maps", "atlantis", "--policies", "gt-mi", "--seeds", "1"], "unknown map 'atlantis'"),
        (["--maps", "tiny", "--policies", "gt-mi,warp", "--seeds", "1"], "unknown policy 'warp'"),
        (["--maps", "tiny", "--policies", "gt-mi", "--seeds", "1",
          "--target-policy", "dance"], "unknown target policy 'dance'"),
        (["--maps", "tiny", "--policies", "gt-mi"], "the sweep has no seeds"),
        (["--maps", "tiny", "--policies", "", "--seeds", "1"], "empty item"),
        (["--maps", "tiny", "--policies", "gt-mi", "--seeds", "1,x"], "must be integers"),
        (["--maps", "tiny", "--policies", "gt-mi", "--seeds", "1", "--set", "planning_steps"],
         "malformed"),
        (["--maps", "tiny", "--policies", "gt-mi", "--seeds", "1", "--set", "warp=9"],
         "unknown config key 'warp'"),
        (["--maps", "tiny", "--policies", "gt-mi", "--seeds", "1", "--set", "targets=many"],
         "'targets' must be int"),
        (["--maps", "tiny", "--policies", "gt-mi", "--seeds", "1", "--set", "seed=5"],
         "seed is an axis"),
        (["--maps", "tiny", "--policies", "gt-mi", "--seeds", "1", "--set", "targets=0"],
         "--targets must be positive"),
        (["--file", "FILE"], "unknown key 'sedes'"),
    ],
)
def test_bad_input_is_one_clear_line_and_writes_nothing(maps_dir, tmp_path, args, message):
    from activescout.cli.main import app

    sweep_file = tmp_path / "bad.toml"
    sweep_file.write_text('maps = ["tiny"]\npolicies = ["gt-mi"]\nsedes = [1]\n')
    out = tmp_path / "out"
    args = [str(sweep_file) if a == "FILE" else a for a in args]
    result = CliRunner().invoke(app, ["sweep", *args, "--out", str(out)])
    assert isinstance(result.exception, UserError), result.output
    assert message in str(result.exception) and "\n" not in str(result.exception)
    assert not out.exists()


@pytest.mark.slow
def test_cli_runs_a_sweep_file_with_set_overrides(maps_dir, one_by_one, tmp_path):
    from activescout.cli.main import app

    path = tmp_path / "sweep.toml"
    settings = "".join(f"{k} = {v}\n" for k, v in {**TINY, "planning_steps": 9}.items())
    path.write_text(f'maps = ["tiny"]\npolicies = ["gt-mi"]\nseeds = [3]\n[settings]\n{settings}')
    out = tmp_path / "cli"
    result = CliRunner().invoke(app, ["sweep", "--file", str(path), "--set", "planning_steps=2",
                                      "--executor", "inline", "--out", str(out)])
    assert result.exit_code == 0, result.output
    name = GRID.runs()[0].name  # the --set won over the file: the same config as in GRID
    manifest = json.loads((out / MANIFEST).read_text())
    assert list(manifest["runs"]) == [name] and manifest["status"] == "complete"
    assert manifest["runs"][name]["te_mean_m"] == pytest.approx(one_by_one[name]["te_mean_m"])
    assert str(out) in result.output
    if report_function() is not None:
        assert (out / "report" / "table.md").is_file()


# ---------- executors give the same runs as one by one ----------


@pytest.mark.slow
def test_local_processes_give_the_same_metrics_as_runs_one_by_one(local_sweep, one_by_one):
    assert local_sweep.counts.done == 4 and local_sweep.counts.failed == 0
    assert_same_metrics(local_sweep.summaries, one_by_one)
    manifest = json.loads((local_sweep.out_dir / MANIFEST).read_text())
    assert manifest["status"] == "complete" and manifest["executor"]["slots"] == 2
    assert {r["status"] for r in manifest["runs"].values()} == {"complete"}
    for run in GRID.runs():  # the folder holds exactly that config
        assert is_complete(local_sweep.out_dir / run.name, run.config_hash)


@pytest.mark.slow
def test_ray_gives_the_same_metrics_as_runs_one_by_one(maps_dir, one_by_one, tmp_path):
    pytest.importorskip("ray")
    from activescout.sweep import RayExecutor

    executor = RayExecutor(num_cpus=2)
    try:
        assert executor.slots == 2
        result = run_sweep(GRID, tmp_path / "ray", executor)
    finally:
        executor.close()
    assert_same_metrics(result.summaries, one_by_one)


@pytest.mark.slow
def test_report_is_made_on_the_sweep(local_sweep):
    if report_function() is None:
        pytest.skip("activescout.report is not built yet")
    made = report_sweep(local_sweep)
    assert made.out_dir == local_sweep.out_dir / "report"
    assert "gt-mi" in made.markdown and "gt-map" in made.markdown


# ---------- resume ----------


@pytest.mark.slow
def test_interrupted_sweep_resumes_with_only_the_missing_runs(maps_dir, one_by_one, tmp_path):
    """Ctrl-C a real `activescout sweep` after its first run, then rerun it."""
    out = tmp_path / "cut"
    # Enough runs that the signal cannot arrive after the last: a tiny ground-truth run
    # renders nothing and can take less than the poll below.
    cut = SweepSpec(maps=("tiny",), policies=("gt-mi", "gt-map"), seeds=tuple(range(3, 23)),
                    settings=TINY)
    cmd = [sys.executable, "-m", "activescout.cli.main", "sweep", "--maps", "tiny", "--policies",
           "gt-mi,gt-map", "--seeds", ",".join(map(str, cut.seeds)), *TINY_SETS,
           "--workers", "1", "--no-report", "--out", str(out)]
    # The sweep takes Ctrl-C as Python's KeyboardInterrupt, which Python does not arm in a
    # process that starts with SIGINT ignored, as everything started in the background by
    # a non-interactive shell does (a CI script under nohup ... &): arm it as a terminal would.
    process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               cwd=Path(__file__).parents[1],
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    first = _wait_for_first_complete(out, process, cut)
    process.send_signal(signal.SIGINT)  # what Ctrl-C sends
    output = process.communicate(timeout=60)[0].decode()
    assert process.returncode != 0, output
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted", output
    statuses = {n: r["status"] for n, r in manifest["runs"].items()}
    assert statuses[first.name] == "complete"
    # the run in flight (if the signal found one started) says so; none is left "running"
    assert set(statuses.values()) <= {"complete", "interrupted", "pending"}, statuses
    # a tiny run can end in the instant the signal takes to arrive: count, don't assume 1
    complete = list(statuses.values()).count("complete")
    assert 1 <= complete < len(statuses), statuses
    (out / first.name / "kept").write_text("")  # marks a folder that must be skipped

    # a run killed hard has no summary: it must be rerun too
    result = sweep_and_close(LocalExecutor(workers=2), cut, out)
    assert (result.counts.skipped, result.counts.done) == (complete, len(statuses) - complete)
    assert (out / first.name / "kept").exists()
    assert_same_metrics({n: s for n, s in result.summaries.items() if n in one_by_one},
                        one_by_one)
    assert json.loads((out / MANIFEST).read_text())["status"] == "complete"


def test_a_ctrl_c_between_a_runs_end_and_its_record_leaves_it_complete(
        maps_dir, tmp_path, monkeypatch):
    """The race the real Ctrl-C above can hit: the run's folder is complete, the sweep
    has not recorded it yet. The manifest must say what the folder says."""
    from activescout.sweep import driver

    real_record = driver._record
    calls = []

    def interrupted_first_record(*args):
        calls.append(args)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real_record(*args)

    monkeypatch.setattr(driver, "_record", interrupted_first_record)
    runs = GRID.runs()
    out = tmp_path / "race"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(GRID, out, InlineExecutor(runner=fake_runner), runs=runs)
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted"
    statuses = [manifest["runs"][run.name]["status"] for run in runs]
    assert statuses == ["complete", "pending", "pending", "pending"]
    assert manifest["runs"][runs[0].name]["te_mean_m"] == float(runs[0].config.seed)

    monkeypatch.setattr(driver, "_record", real_record)
    result = run_sweep(GRID, out, InlineExecutor(runner=fake_runner), runs=runs)
    assert (result.counts.skipped, result.counts.done) == (1, 3)


def _wait_for_first_complete(out: Path, process: subprocess.Popen, spec: SweepSpec = GRID,
                             timeout_s: float = 120):
    deadline = time.monotonic() + timeout_s
    runs = spec.runs()  # once: hashing every config each poll starves a busy CPU's poll
    while time.monotonic() < deadline:
        assert process.poll() is None, process.stdout.read().decode()
        for run in runs:
            if is_complete(out / run.name, run.config_hash):
                return run
        time.sleep(0.05)
    process.kill()
    raise AssertionError("no run completed")


def test_a_folder_of_another_config_or_a_cut_run_is_replaced_not_mixed(maps_dir, tmp_path):
    runs = GRID.runs()
    out = tmp_path / "mixed"
    result = run_sweep(GRID, out, InlineExecutor(runner=fake_runner), runs=runs)
    assert result.counts.done == 4
    # 1: same name, different config inside; 2: killed hard (no summary); others complete
    other = json.loads((out / runs[1].name / rf.CONFIG).read_text())
    other["config"]["lambda_"] = 99.0
    (out / runs[1].name / rf.CONFIG).write_text(json.dumps(other))
    (out / runs[2].name / rf.SUMMARY).unlink()
    (out / runs[2].name / "partial").write_text("")
    result = run_sweep(GRID, out, InlineExecutor(runner=fake_runner), runs=runs)
    assert (result.counts.skipped, result.counts.done) == (2, 2)
    assert is_complete(out / runs[1].name, runs[1].config_hash)
    assert not (out / runs[2].name / "partial").exists()


# ---------- failures ----------


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_the_others_finish(maps_dir, one_by_one, tmp_path):
    out = tmp_path / "failing"
    result = sweep_and_close(LocalExecutor(workers=2, runner=failing_for_seed_4), PAIR, out)
    assert (result.counts.done, result.counts.failed) == (1, 1)
    for name, summary in result.summaries.items():
        if "-s4-" in name:
            assert summary["status"] == "failed"
            assert summary["error"] == "RuntimeError: rotor fell off"
            assert "rotor fell off" in (out / name / "error.txt").read_text()
            assert json.loads((out / name / rf.SUMMARY).read_text())["status"] == "failed"
        else:
            assert summary[TE[0]] == pytest.approx(one_by_one[name][TE[0]], rel=1e-9)
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "incomplete"
    assert [r["status"] for r in manifest["runs"].values()] == ["complete", "failed"]


@pytest.mark.slow
def test_a_worker_that_dies_hard_is_recorded_failed_and_the_pool_recovers(maps_dir, tmp_path):
    out = tmp_path / "dying"
    result = sweep_and_close(LocalExecutor(workers=1, runner=dying_for_seed_3), PAIR, out)
    assert (result.counts.done, result.counts.failed) == (1, 1)
    failed = [s for s in result.summaries.values() if s["status"] == "failed"]
    assert all("BrokenProcessPool" in s["error"] for s in failed)
    assert "exited with 3" in failed[0]["error"]  # which worker died, and how


# Runners injected through the executor (module level, so spawned workers import them).


def fake_runner(config: EpisodeConfig, run_dir: Path) -> dict:
    rf.prepare_run_dir(run_dir, force=True)
    rf.write_json(run_dir / rf.CONFIG, config.identity())
    summary = {"status": "complete", "steps": 1, "te_mean_m": float(config.seed)}
    rf.write_json(run_dir / rf.SUMMARY, summary)
    return summary


def failing_for_seed_4(config: EpisodeConfig, run_dir: Path) -> dict:
    if config.seed == 4:
        raise RuntimeError("rotor fell off")
    return episode_runner(config, run_dir)


def dying_for_seed_3(config: EpisodeConfig, run_dir: Path) -> dict:
    if config.seed == 3:
        os._exit(3)
    return fake_runner(config, run_dir)


def test_a_nerf_runs_identity_spells_out_the_profiles_steps():
    """`nerf_steps = 0` means the profile's: the hash is of the resolved config (what the
    run's config.json holds), so a profile change is a new run and resume finds it."""
    from activescout.nerf import get_profile
    from activescout.sweep.grid import identity_hash, make_run

    implicit = EpisodeConfig(policy="nerf-mi", nerf_profile="tiny")
    explicit = implicit.override(nerf_steps=get_profile("tiny").steps_per_phase)
    assert make_run(implicit).config_hash == make_run(explicit).config_hash
    assert make_run(implicit).config_hash != make_run(implicit.override(nerf_steps=7)).config_hash
    assert make_run(implicit).config_hash == identity_hash(implicit.identity())


def test_a_profile_edited_in_code_is_a_new_run_not_a_resume(monkeypatch, tmp_path):
    """Same config, same profile name, other profile contents: another hash, and the
    folder made with the old contents is not taken as complete."""
    import dataclasses

    from activescout.nerf import config as nerf_config
    from activescout.sweep.grid import make_run

    config = EpisodeConfig(policy="nerf-mi", nerf_profile="tiny")
    before = make_run(config)
    run_dir = tmp_path / before.name
    run_dir.mkdir()
    rf.write_json(run_dir / rf.CONFIG, config.identity())
    rf.write_json(run_dir / rf.SUMMARY, {"status": "complete"})
    assert is_complete(run_dir, before.config_hash)
    # the profile as the run trains it: its MLP in the precision the config resolves to
    trained = nerf_config.with_precision(nerf_config.get_profile("tiny"),
                                         config.resolved().precision)
    assert config.identity()["nerf"] == trained.to_dict()

    tiny = nerf_config.PROFILES["tiny"]
    edited = dataclasses.replace(tiny, trainer=dataclasses.replace(tiny.trainer, lr=0.5))
    monkeypatch.setitem(nerf_config.PROFILES, "tiny", edited)
    after = make_run(config)
    assert after.config_hash != before.config_hash
    assert not is_complete(run_dir, after.config_hash)
    # a ground-truth scout has no profile: its identity is the config alone
    assert "nerf" not in EpisodeConfig(policy="gt-mi").identity()
