"""A sweep over any config field (``--vary`` / ``[vary]``) and the report's TE against it."""

import json

import numpy as np
import pandas as pd
import pytest
from PIL import Image
from typer.testing import CliRunner

from activescout.errors import UserError
from activescout.report.build import write_report
from activescout.report.runs import load_runs
from activescout.report.table import varied_fields
from activescout.sweep.grid import SweepSpec, load_sweep_file, parse_vary

BASE = dict(maps=("a",), policies=("gt-mi",), seeds=(72, 80), settings={"planning_steps": 2})


# -- the grid -----------------------------------------------------------------------------
def test_vary_flags_and_the_vary_table_are_one_code_path(tmp_path):
    flags = parse_vary(["scouts=1,2,3", "joint=greedy,independent", "lambda=1,10"])
    assert flags == {"scouts": (1, 2, 3), "joint": ("greedy", "independent"),
                     "lambda_": (1.0, 10.0)}  # parsed with each field's type
    path = tmp_path / "sweep.toml"
    path.write_text('[vary]\nscouts = [1, 2, 3]\njoint = ["greedy", "independent"]\n'
                    "lambda = [1, 10]\n")
    assert load_sweep_file(path)["vary"] == flags
    runs = SweepSpec(**BASE, vary=flags).runs()
    assert len(runs) == 2 * 3 * 2 * 2  # the cartesian product with the seeds
    assert len({r.name for r in runs}) == len(runs)
    first = runs[0]
    assert (first.config.scouts, first.config.joint, first.config.lambda_) == (1, "greedy", 1.0)
    assert "-scouts1-" in first.name and "-jointgreedy-" in first.name


@pytest.mark.parametrize("pairs, message", [
    (["scouts=1.5"], "'scouts' must be int, got 1.5"),
    (["scouts=abc"], "'scouts' must be int, got 'abc'"),
    (["scouts"], "malformed"),
    (["scouts=1,,2"], "empty value"),
    (["warp=1,2"], "unknown config key 'warp'"),
    (["seed=1,2"], "seed is an axis"),
])
def test_bad_vary_values_are_refused(pairs, message):
    with pytest.raises(UserError, match=message):
        parse_vary(pairs)


def test_a_value_the_config_refuses_is_refused_when_the_grid_is_built():
    with pytest.raises(UserError, match="--scouts must be positive, got 0"):
        SweepSpec(**BASE, vary=parse_vary(["scouts=1,0"])).runs()


@pytest.mark.parametrize("vary, message", [
    ("scouts=1,x", "'scouts' must be int, got 'x'"),
    ("scouts=0,1", "--scouts must be positive, got 0"),
])
def test_cli_sweep_refuses_bad_vary_values_before_any_folder(tmp_path, vary, message):
    from activescout.cli.main import app

    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["sweep", "--maps", "philly_cc", "--policies", "gt-mi",
                                      "--seeds", "1", "--vary", vary, "--out", str(out)])
    assert isinstance(result.exception, UserError), result.output
    assert message in str(result.exception) and "\n" not in str(result.exception)
    assert not out.exists()


# -- the report -----------------------------------------------------------------------------
def _write_run(root, map_name, joint, scouts, seed, error_m, **fields):
    """A run folder by hand: config.json, summary.json and a metrics.csv whose two
    targets keep the error ``error_m`` (TE mean = error_m) for 3 steps."""
    config = {"map": map_name, "policy": "gt-mi", "target_policy": "active", "seed": seed,
              "scouts": scouts, "joint": joint, "survey_images": 1, **fields}
    folder = root / f"{map_name}-{config['policy']}-{joint}-k{scouts}-s{seed}"
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"config": config}))
    (folder / "summary.json").write_text(json.dumps({"status": "complete", **config}))
    pd.DataFrame({"step": [0, 1, 2], "error_m_0": [error_m] * 3,
                  "error_m_1": [error_m] * 3}).to_csv(folder / "metrics.csv", index=False)


#: TE per (map, joint, scouts) over seeds 1 and 2
ERRORS = {("p", "greedy", 1): (100.0, 120.0), ("p", "greedy", 2): (60.0, 70.0),
          ("p", "independent", 1): (100.0, 120.0), ("p", "independent", 2): (80.0, 100.0),
          ("n", "greedy", 1): (50.0, 50.0), ("n", "greedy", 2): (30.0, 40.0)}


@pytest.fixture(scope="module")
def varied_report(tmp_path_factory):
    """One report of the ERRORS runs, shared: writing its figures is most of its cost."""
    root = tmp_path_factory.mktemp("varied")
    for (map_name, joint, scouts), errors in ERRORS.items():
        for seed, error_m in zip((1, 2), errors, strict=True):
            _write_run(root / "sweep", map_name, joint, scouts, seed, error_m)
    return write_report([root / "sweep"], root / "report", plots_per_run=False), root


def test_the_varied_table_is_te_mean_and_std_over_seeds_per_value(varied_report):
    report, tmp_path = varied_report
    assert varied_fields(report.runs) == ["joint", "scouts"]
    table = pd.read_csv(tmp_path / "report" / "varied.csv")
    assert list(table.columns[:5]) == ["map", "method", "target_policy", "joint", "scouts"]
    assert len(table) == len(ERRORS)
    for (map_name, joint, scouts), errors in ERRORS.items():
        row = table[(table["map"] == map_name) & (table["joint"] == joint)
                    & (table["scouts"] == scouts)].iloc[0]
        assert row["te_mean_m"] == pytest.approx(np.mean(errors))
        assert row["te_mean_std_m"] == pytest.approx(np.std(errors))
        assert row["seeds"] == 2
    markdown = (tmp_path / "report" / "varied.md").read_text()
    assert "| p | gt-mi | active | greedy | 2 | 2 | 65.000 ± 5.000 |" in markdown
    assert "| p | gt-mi | active | independent | 2 | 2 | 90.000 ± 10.000 |" in markdown
    assert "TE against joint, scouts" in report.markdown and markdown in report.markdown
    # Table II keeps the varied values apart in its method labels; runs.csv has the fields
    table_2 = pd.read_csv(tmp_path / "report" / "table.csv")
    assert len(table_2) == len(ERRORS)
    row = table_2[table_2["method"] == "gt-mi [joint=independent scouts=2]"].iloc[0]
    assert (row["map"], row["seeds"], row["te_mean_m"]) == ("p", 2, pytest.approx(90.0))
    per_run = pd.read_csv(tmp_path / "report" / "runs.csv")
    assert {"joint", "scouts"} <= set(per_run.columns)
    assert set(per_run["method"]) == {"gt-mi"}


def test_the_varied_plot_has_one_panel_per_map(varied_report):
    report, tmp_path = varied_report
    png = tmp_path / "report" / "te_vs_scouts.png"
    assert png in report.files
    with Image.open(png) as image:
        width, height = image.size
    assert width > 1.5 * height  # two panels side by side
    assert np.asarray(Image.open(png).convert("L")).std() > 10  # not a blank canvas


def test_the_varied_plot_has_one_legend_below_the_panels_naming_every_line():
    import matplotlib.pyplot as plt

    from activescout.report.plots import varied_figure

    table = pd.DataFrame(
        [dict(map=m, method="gt-mi", target_policy=t, joint="greedy", scouts=k,
              te_mean_m=100.0 / k, te_mean_std_m=5.0)
         for m in ("n", "p") for t in ("active", "random-walk") for k in (1, 2)])
    fig = varied_figure(table, "scouts", ["joint"])
    assert [ax.get_legend() for ax in fig.axes] == [None, None]  # none hides a point
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [
        "gt-mi, joint=greedy", "gt-mi, random-walk targets, joint=greedy"]
    fig.canvas.draw()
    legend_top = legend.get_window_extent().y1
    assert all(legend_top <= ax.get_tightbbox().y0 for ax in fig.axes)
    plt.close(fig)


def test_scouts_alone_varied_still_names_the_joint_mode(tmp_path):
    for scouts, error_m in ((1, 90.0), (2, 60.0)):
        _write_run(tmp_path / "sweep", "p", "greedy", scouts, 1, error_m)
    runs = load_runs([tmp_path / "sweep"])
    assert varied_fields(runs) == ["joint", "scouts"]


def test_runs_of_one_config_have_no_varied_table(tmp_path):
    for seed in (1, 2):
        _write_run(tmp_path / "sweep", "p", "greedy", 1, seed, 50.0)
        # a NeRF run records its training steps and precision, a known-map run none:
        # fields that differ between Table II rows only
        _write_run(tmp_path / "sweep", "p", "greedy", 1, seed, 40.0, policy="nerf-mi",
                   nerf_steps=100, precision="fp32")
    report = write_report([tmp_path / "sweep"], tmp_path / "report", plots_per_run=False)
    assert not (tmp_path / "report" / "varied.csv").exists()
    assert "TE against" not in report.markdown
