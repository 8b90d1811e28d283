import json
from collections import Counter

import numpy as np
import pandas as pd
import pytest
from conftest import SHORT_EPISODE

from activescout.episode.runner import run_episode
from activescout.errors import UserError
from activescout.recording.mcap_log import read_log
from activescout.recording.topics import CAMERA_RGB, PLAN_TOPICS, STEP_TOPICS
from activescout.tracking import FILTER_CELLS


@pytest.mark.slow
def test_short_episode_writes_every_channel_per_step(tmp_path, small_city, tiny_config):
    summary = run_episode(tiny_config, tmp_path / "run", city=small_city)
    steps = tiny_config.total_steps
    assert summary["status"] == "complete" and summary["steps"] == steps
    messages, complete = read_log(tmp_path / "run" / "episode.mcap")
    assert complete
    counts = Counter(topic for topic, *_ in messages)
    for topic in STEP_TOPICS:
        assert counts[topic] == steps, topic
    for topic in PLAN_TOPICS:
        assert counts[topic] == tiny_config.planning_steps, topic
    metrics = pd.read_csv(tmp_path / "run" / "metrics.csv")
    assert len(metrics) == steps
    assert (metrics["phase"] == "survey").sum() == tiny_config.survey_images
    planning = pd.read_csv(tmp_path / "run" / "planning.csv")
    assert len(planning) == tiny_config.planning_steps * tiny_config.candidates
    assert planning.groupby("planning_step")["chosen"].sum().eq(1).all()
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["config"]["seed"] == tiny_config.seed and config["depth"]["kind"] == "z-depth"
    errors = metrics[[f"error_m_{i}" for i in range(tiny_config.targets)]].to_numpy()
    assert summary["te_mean_m"] == pytest.approx(errors.mean(axis=0).mean())


@pytest.mark.slow
def test_same_seed_same_tables_other_seed_differs(tmp_path, small_city, tiny_config):
    tables = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        run_episode(tiny_config.override(seed=seed), tmp_path / name, city=small_city)
        table = pd.read_csv(tmp_path / name / "metrics.csv")
        tables.append(table.drop(columns=[c for c in table.columns if c.startswith("time_")]))
    pd.testing.assert_frame_equal(tables[0], tables[1])
    assert not tables[0].equals(tables[2])


@pytest.mark.slow
def test_scout_never_flies_inside_buildings(tmp_path, small_city, tiny_config):
    run_episode(tiny_config.override(planning_steps=5), tmp_path / "run", city=small_city)
    metrics = pd.read_csv(tmp_path / "run" / "metrics.csv")
    positions = metrics[["x_m", "y_m", "z_m"]].to_numpy()
    assert not small_city.inside_building(positions).any()


def test_interrupt_leaves_a_readable_recording_of_completed_steps(
    tmp_path, small_city, tiny_config
):
    def stop_at_12(step, total, te):
        if step == 12:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_episode(tiny_config, tmp_path / "run", city=small_city, progress=stop_at_12)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["steps"] == 12
    messages, complete = read_log(tmp_path / "run" / "episode.mcap")
    assert complete  # closed properly on the way out
    assert Counter(t for t, *_ in messages)[CAMERA_RGB] == 12
    assert len(pd.read_csv(tmp_path / "run" / "metrics.csv")) == 12


def test_existing_run_folder_is_refused_unless_forced(tmp_path, small_city, tiny_config):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    with pytest.raises(UserError, match="exists already"):
        run_episode(tiny_config, folder, city=small_city)
    assert (folder / "keep.txt").exists()
    run_episode(tiny_config.override(planning_steps=1), folder, force=True, city=small_city)
    assert not (folder / "keep.txt").exists()


def test_unknown_map_names_the_available_ones_and_writes_nothing(tmp_path, tiny_config):
    with pytest.raises(UserError, match="unknown map 'atlantis'.*philly_cc"):
        run_episode(tiny_config.override(map="atlantis"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_tracking_improves_on_stationary_targets(tmp_path, small_city, tiny_config):
    config = tiny_config.override(target_policy="stationary", planning_steps=4)
    run_episode(config, tmp_path / "run", city=small_city)
    metrics = pd.read_csv(tmp_path / "run" / "metrics.csv")
    errors = metrics[[f"error_m_{i}" for i in range(config.targets)]].to_numpy()
    assert np.median(errors[-1]) < 0.5 * np.median(errors[0])


@pytest.mark.parametrize("estimator", ["mean", "top500"])
def test_metrics_record_both_estimators_and_the_summary_uses_the_configs(
    tmp_path, small_city, tiny_config, estimator
):
    config = tiny_config.override(estimator=estimator, **SHORT_EPISODE)
    summary = run_episode(config, tmp_path / "run", city=small_city)
    metrics = pd.read_csv(tmp_path / "run" / "metrics.csv")
    ids = range(config.targets)
    own = metrics[[f"error_m_{i}" for i in ids]].to_numpy()
    by = {name: metrics[[f"error_{name}_m_{i}" for i in ids]].to_numpy()
          for name in ("mean", "top500")}
    np.testing.assert_array_equal(own, by[estimator])
    assert not np.allclose(by["mean"], by["top500"])
    assert summary["te_mean_m"] == pytest.approx(own.mean(axis=0).mean())
    est = metrics[[f"est_{estimator}_x_{i}" for i in ids]].to_numpy()
    np.testing.assert_array_equal(est, metrics[[f"est_x_{i}" for i in ids]].to_numpy())


def test_stationary_targets_skip_the_motion_step_unless_asked(tmp_path, small_city, tiny_config):
    """Without a motion step a found target's filter stays collapsed on it; with one
    it spreads out again between detections."""
    spread = {}
    for predict in (False, True):
        config = tiny_config.override(target_policy="stationary", predict_stationary=predict,
                                      **SHORT_EPISODE)
        run_episode(config, tmp_path / f"p{predict}", city=small_city)
        metrics = pd.read_csv(tmp_path / f"p{predict}" / "metrics.csv")
        spread[predict] = metrics[[f"error_m_{i}" for i in range(config.targets)]].to_numpy()
    assert not np.array_equal(spread[False], spread[True])


def test_reference_survey_climbs_spinning_then_turns_at_the_survey_pitch(small_city):
    from activescout.episode.survey import reference_survey_poses

    scene = small_city.scene
    top = np.array([0.0, 0.0, scene.survey_altitude_m])
    poses = reference_survey_poses(top, scene, 30, np.random.default_rng(0), small_city)
    climb, turn = poses[:19], poses[19:]
    assert len(turn) == 11 and small_city.is_free(poses[:, :3]).all()
    assert np.all(np.diff(climb[:, 2]) >= 0) and climb[-1, 2] == pytest.approx(top[2])
    assert climb[0, 4] == 0.0 and climb[-1, 4] == pytest.approx(scene.survey_pitch_deg)
    assert np.ptp(np.unwrap(np.deg2rad(climb[:, 3]))) == pytest.approx(2 * np.pi)
    assert np.all(turn[:, 2] == top[2]) and turn[-1, 4] == scene.survey_pitch_deg
    assert np.all(np.abs(turn[:, 4] - scene.survey_pitch_deg) <= 10.0)


@pytest.mark.parametrize("option, table", [(dict(hiding_model=True), "errors"),
                                           (dict(filter_sees="sprite"), "errors"),
                                           (dict(spare_rows="missing"), "scores"),
                                           (dict(spare_prior="inherit"), "errors"),
                                           (dict(planner_sees="sprite"), "scores"),
                                           (dict(cell_altitude_m=0.5), "scores"),
                                           (dict(aimed_candidates=2), "scores"),
                                           (dict(horizon=2), "scores")])
def test_filter_and_planner_options_change_the_run(tmp_path, small_city, tiny_config, option,
                                                   table):
    """The targets' own rule, the sprite's cells in the miss update, and a fresh spare
    that keeps the misses so far move the filters (the errors change); counting the
    spare per missing target, or cells tested nearer the ground than the targets stand,
    or candidates aimed at the filters' entropy, or a lookahead, changes the MI scores
    the planner records."""
    tables = {}
    for name, extra in (("default", {}), ("option", option)):
        run_episode(tiny_config.override(**extra), tmp_path / name, city=small_city)
        tables[name] = {
            "errors": pd.read_csv(tmp_path / name / "metrics.csv").filter(like="error_m_"),
            "scores": pd.read_csv(tmp_path / name / "planning.csv")["score"]}
    assert not tables["option"][table].equals(tables["default"][table])


def test_filters_on_the_walkable_cells_change_the_run_where_a_courtyard_is_sealed(
        tmp_path, courtyard_city, tiny_config):
    """``filter_cells=walkable`` takes the sealed courtyard's share out of every prior,
    so the errors move; an unknown value is refused with the choices named."""
    errors = {}
    for cells in FILTER_CELLS:
        run_episode(tiny_config.override(filter_cells=cells), tmp_path / cells,
                    city=courtyard_city)
        errors[cells] = pd.read_csv(tmp_path / cells / "metrics.csv").filter(like="error_m_")
    assert not errors["walkable"].equals(errors["free"])
    with pytest.raises(UserError, match="unknown filter_cells 'roofs'; choose one of free, "
                                        "walkable"):
        tiny_config.override(filter_cells="roofs")


def test_the_true_map_audit_records_the_scores_gt_would_give_and_changes_nothing(
        tmp_path, small_city, tiny_config):
    """For a gt-* scout the audit scores the same candidates over the same map, so its
    column equals the scout's own; the run itself (errors, scores) is unchanged."""
    tables = {}
    for name, audit in (("plain", False), ("audited", True)):
        run_episode(tiny_config.override(audit_true_map=audit), tmp_path / name,
                    city=small_city)
        tables[name] = {"errors": pd.read_csv(tmp_path / name / "metrics.csv").filter(like="error"),
                        "planning": pd.read_csv(tmp_path / name / "planning.csv")}
    pd.testing.assert_frame_equal(tables["plain"]["errors"], tables["audited"]["errors"])
    plain, audited = tables["plain"]["planning"], tables["audited"]["planning"]
    assert "detection_sum_true" not in plain.columns
    pd.testing.assert_frame_equal(plain, audited.drop(columns="detection_sum_true"))
    np.testing.assert_allclose(audited["detection_sum_true"], audited["detection_sum"],
                               rtol=1e-12)
    assert audited["detection_sum"].max() > 0


def test_the_audit_is_refused_for_a_scout_that_scores_nothing(tiny_config):
    with pytest.raises(UserError, match="audit_true_map needs a scout that scores views"):
        tiny_config.override(policy="gt-random", audit_true_map=True)


def test_a_known_map_scout_does_not_depend_on_the_scene_weight(tmp_path, small_city,
                                                                tiny_config):
    # a known map has no scene terms: lambda scales every score alike and argmax keeps
    # the choice, so the runs of the default and of the paper's lambda are the same
    tables = []
    for name, lambda_ in (("default", tiny_config.lambda_), ("paper", 10.0), ("low", 0.01)):
        run_episode(tiny_config.override(lambda_=lambda_), tmp_path / name, city=small_city)
        table = pd.read_csv(tmp_path / name / "planning.csv")
        tables.append(table[["planning_step", "candidate", "chosen", "detection_sum"]])
    assert tiny_config.lambda_ != 10.0
    pd.testing.assert_frame_equal(tables[0], tables[1])
    pd.testing.assert_frame_equal(tables[0], tables[2])


def test_a_carried_plan_adds_the_rollouts_next_leg_to_each_later_step(
        monkeypatch, tmp_path, small_city, tiny_config):
    from activescout.planning.planner import ScoutPlanner

    plan_joint, calls = ScoutPlanner.plan_joint, []

    def recorded(self, *args, **kwargs):  # (the leg carried in, the legs planned next)
        plans = plan_joint(self, *args, **kwargs)
        calls.append((kwargs["carried"], [plan.next_leg for plan in plans]))
        return plans

    monkeypatch.setattr(ScoutPlanner, "plan_joint", recorded)
    planning = {}
    for carry in (False, True):
        calls.clear()
        config = tiny_config.override(horizon=2, carry_plan=carry, planning_steps=3)
        run_episode(config, tmp_path / str(carry), city=small_city)
        planning[carry] = pd.read_csv(tmp_path / str(carry) / "planning.csv")
    assert calls[0][0] is None  # each step carries in the leg the one before planned next
    for (_, planned), (carried, _) in zip(calls[:-1], calls[1:], strict=True):
        np.testing.assert_array_equal(carried, np.stack(planned))
    counts = planning[True].groupby("planning_step").size().tolist()
    assert counts == [tiny_config.candidates] + [tiny_config.candidates + 1] * 2
    assert planning[False].groupby("planning_step").size().tolist() == [tiny_config.candidates] * 3
    first = [table[table.planning_step == 0] for table in planning.values()]
    pd.testing.assert_frame_equal(*first)  # nothing to carry yet: the same first step


def test_the_lookahead_scores_its_later_legs_against_the_predicted_filters(
        tmp_path, small_city, tiny_config):
    planning = {}
    for rule in ("current", "predicted"):
        config = tiny_config.override(horizon=2, horizon_filters=rule, planning_steps=1)
        run_episode(config, tmp_path / rule, city=small_city)
        planning[rule] = pd.read_csv(tmp_path / rule / "planning.csv")
    current, predicted = planning["current"], planning["predicted"]
    # the same candidates and first legs, the later leg scored against other filters
    pd.testing.assert_series_equal(current["detection_sum"], predicted["detection_sum"])
    assert not np.allclose(current["detection_sum_ahead"], predicted["detection_sum_ahead"])


def test_the_flight_cost_is_scored_until_the_targets_choose_no_more(tmp_path, small_city,
                                                                    tiny_config):
    config = tiny_config.override(hiding_model=True, flight_cost=0.5, planning_steps=4,
                                  seen_reset_every=2)
    run_episode(config, tmp_path / "run", city=small_city)
    planning = pd.read_csv(tmp_path / "run" / "planning.csv")
    costed = planning.groupby("planning_step")["flight_cost"].apply(lambda c: c.notna().all())
    # step 1's views are wiped before the targets choose at step 2; step 3 is the last
    assert costed.tolist() == [True, False, True, False]
    rows = planning[planning.flight_cost.notna()]
    assert rows.flight_cost.abs().max() > 0
    np.testing.assert_allclose(
        rows.score, config.lambda_ * (rows.detection_sum - 0.5 * rows.flight_cost))
    for _, step in planning.groupby("planning_step"):
        assert step.score.idxmax() == step[step.chosen == 1].index[0]
