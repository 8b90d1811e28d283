"""`EpisodeConfig`: every knob of one episode, with the paper's values as defaults.

A config file (TOML or JSON) holds any subset of these fields by name; command-line
flags override it. Unknown keys and wrong types are refused with the field named.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from activescout.camera import Intrinsics
from activescout.episode.survey import SURVEYS
from activescout.errors import UserError
from activescout.planning.choose import CHOICE_RULES
from activescout.planning.objectives import OBJECTIVES
from activescout.planning.trajectory import CAMERA_SWEEPS
from activescout.sensing import (
    DEFAULT_DETECT_RULE,
    DETECT_RULES,
    FILTER_SEES,
    NERF_GROUNDS,
    NERF_OCCLUDERS,
    VISIBILITY_METHODS,
)
from activescout.targets import TARGET_POLICIES
from activescout.tracking import (
    DEFAULT_ESTIMATOR,
    DEFAULT_KERNEL,
    DEFAULT_MOTION_RULE,
    ESTIMATORS,
    FILTER_CELLS,
    KERNELS,
    MOTION_RULES,
    NEGATIVE_UPDATES,
    SPARE_PRIORS,
)

#: Scout policies: ``BELIEF-OBJECTIVE``, the belief it plans with (gt: the known map,
#: nerf: the online NeRF) and its objective (planning.objectives.OBJECTIVES).
SCOUT_POLICIES = ("gt-mi", "gt-map", "gt-var", "gt-err", "gt-random", "nerf-mi", "nerf-map",
                  "nerf-var", "nerf-err")
#: Scores of the mi / map objectives: ``exact`` (ours) or ``reference`` (the reference
#: code's, planning.objectives: reference-mi / reference-map).
OBJECTIVE_SCORES = ("exact", "reference")
#: When the seen buffer of the active targets is emptied (``seen_reset_every`` = 10):
#: ``before``: before planning steps 10, 20, 30, ahead of the targets' choice there;
#: ``reference``: after planning steps 0, 10, 20, 30 (``pipeline.py: step``), and the
#: targets' next choice still sees the buffer as it was (the reference refreshes its
#: list of unseen cells only at the next view).
SEEN_RESETS = ("before", "reference")
#: How several scouts plan (``scouts`` > 1; planning.planner.ScoutPlanner.plan_joint):
#: ``greedy``: in turn, each scoring its views by what they add to the views the scouts
#: before it chose; ``independent``: each alone against the same filters (the reference
#: code's ``num_agents`` loop).
JOINT_RULES = ("greedy", "independent")
#: The longest lookahead (``horizon``): each planning step of it multiplies the views the
#: planner scores by about the number of candidates.
MAX_HORIZON = 4
#: The filters the lookahead's later legs are scored against (``horizon_filters``):
#: ``current``, the filters as they are (open loop); ``predicted``, each leg's predicted
#: forward to its time by the motion model (stationary targets take no motion step).
HORIZON_FILTERS = ("current", "predicted")
#: How the planner counts the spare filter row (``spare_rows``; episode.loop).
SPARE_ROWS = ("one", "missing")


#: The fields ``activescout run`` also takes as flags, and each flag (cli/run.py; a test
#: keeps the two the same). Every field is also a key of a config file and of --set.
RUN_FLAGS = {
    **{name: "--" + name.replace("_", "-") for name in (
        "map", "policy", "target_policy", "targets", "scouts", "joint", "scout_separation_m",
        "seed", "planning_steps", "control_steps", "survey_images", "candidates",
        "particles", "detect_prob", "kernel", "motion_rule", "estimator", "detect_rule",
        "detect_range_m", "nerf_steps", "pretrain_steps", "pretrain_nerf_steps",
        "nerf_profile", "device", "precision")},
    "lambda_": "--lambda",
    "record_images": "--images",
}


@dataclass(frozen=True)
class EpisodeConfig:
    map: str = "philly_cc"
    policy: str = "nerf-mi"
    target_policy: str = "active"
    evasive_edges_per_step: int = 1  # speed of the "evasive" targets, graph edges per step
    targets: int = 4
    seed: int = 88
    # several scouts (episode.scouts): one filter bank takes all their views
    scouts: int = 1
    joint: str = "greedy"  # JOINT_RULES
    # least distance between two scouts: survey starts, waypoints, legs at every step
    scout_separation_m: float = 30.0
    # protocol (paper, "Simulation Experiments")
    survey_images: int = 30
    survey: str = "turn"  # episode.survey.SURVEYS: turn or reference
    planning_steps: int = 40
    control_steps: int = 30
    turn_steps: int = 10  # of each leg's control steps, those spent on the final yaw turn
    # planning.trajectory.CAMERA_SWEEPS: reference (the reference code's: the yaw sweeps a
    # full turn over the leg and the final views) or turn (a final turn only)
    camera_sweep: str = "reference"
    seen_reset_every: int = 10  # planning steps between resets of the active targets' buffer
    seen_reset: str = "before"  # when in the planning step (SEEN_RESETS)
    # sensing
    width_px: int = 320
    height_px: int = 320
    hfov_deg: float = 90.0
    detect_prob: float = 0.95
    false_alarm_prob: float = 1e-3
    # the reference's game: a target is an 8 px point sprite, detectable and seen to 1000 m
    detect_rule: str = DEFAULT_DETECT_RULE  # sensing.DETECT_RULES: sprite, point, pixels
    detect_range_m: float = 1000.0
    seen_range_m: float = 0.0  # cells count as seen this far; 0 = the detection range
    # the cells the filters' miss update counts as seen (sensing.FILTER_SEES): "point",
    # the 1 px cells (the reference's); "sprite", where a target's sprite is detectable
    filter_sees: str = "point"
    # the cells the planner scores a candidate as seeing (sensing.FILTER_SEES), gt-*
    # policies: "point", the 1 px cells; "sprite", the sensor's own (filter_sees=sprite
    # with it: the filters and the planner share one likelihood)
    planner_sees: str = "point"
    # height of the cell points whose line of sight decides what a view sees (the seen
    # cells, the scout's scoring); 0 = the targets' altitude. The reference's grid points
    # stand at its z_min, 1 m, on every map (philly_cc's targets at 5 m)
    cell_altitude_m: float = 0.0
    # tracking
    kernel: str = DEFAULT_KERNEL
    motion_rule: str = DEFAULT_MOTION_RULE  # tracking.MOTION_RULES
    # the estimate whose error the progress bar and summary show; metrics.csv has both
    estimator: str = DEFAULT_ESTIMATOR  # tracking.ESTIMATORS
    # tracking.NEGATIVE_UPDATES: bayes (exact) or reference (a shared Binomial draw)
    negative_update: str = "bayes"
    # stationary targets: filters skip the motion step (the reference does the same)
    predict_stationary: bool = False
    # control steps between motion predictions of the filters. The ring kernel spreads
    # mass by ~2.4 cells^2 per axis per application; every 10th step that is ~54 m rms per
    # planning step, the active targets' measured displacement (46-64 m rms on the bundled
    # cities; docs/design.md, "Motion rate"); every step (the paper's) is ~3x that.
    predict_every: int = 10
    # the filters also take the active targets' own move at each planning step (they
    # know the targets hide among the nearest cells the scout has not seen;
    # targets.ActiveHiding.transition), on top of the kernel's steps
    hiding_model: bool = False
    # planning
    candidates: int = 10
    # of the candidates, how many are drawn within aim_radius_m of cells where the
    # filters' entropy is (planning.candidates.entropy_aims); 0: all uniform, the paper
    aimed_candidates: int = 0
    aim_radius_m: float = 50.0
    particles: int = 10
    # weight of the detection term against the scene terms; the paper's is 10, at which
    # the scene terms moved nerf-mi's choice off the best detection early in the episode
    # and cost more error than they bought back (docs/results.md, the scene term); at
    # 1000 they break near-ties. Known-map policies have no scene term: no change there.
    lambda_: float = 1000.0
    # the spare filter row in the scores: "one" (it counts once), or "missing" (the number
    # of targets is known: once per target not found yet, not at all when all are found)
    spare_rows: str = "one"
    # the prior of the spare made when a target is found: "uniform" (the paper's: the
    # misses so far are forgotten) or "inherit" (the old spare's; tracking.tracker)
    spare_prior: str = "uniform"
    # where the filters put a target (tracking.FILTER_CELLS): "free" (every cell outside a
    # building, the paper's grid) or "walkable" (the cells targets are drawn on and walk:
    # maps.city.CityMap.walkable; no mass on courtyards sealed off by buildings)
    filter_cells: str = "free"
    objective_score: str = "exact"  # OBJECTIVE_SCORES
    # "" = the objective's own rule (planning.objectives.OBJECTIVES): argmax for the exact
    # objectives, the two-stage softmax for reference-mi; "proportional" is the paper's
    choice: str = ""
    choice_temperature: float = 1.0  # of the softmax choice rule
    # views scored on the way to a candidate too, as the camera sweep will take them
    # (0: its final turn only, the paper's rule)
    leg_views: int = 4
    # score against the filters predicted forward to the time of the scored views
    score_predicted: bool = False
    # planning steps a candidate is scored over: 1 = its own leg (myopic, the paper's);
    # H > 1 adds what a greedy rollout of H - 1 further legs through fresh candidates
    # would see (planning.planner.ScoutPlanner._ahead; docs/design.md, "Lookahead")
    horizon: int = 1
    # the filters the lookahead's later legs are scored against (HORIZON_FILTERS)
    horizon_filters: str = "current"
    # with horizon > 1: each planning step's candidates also hold the leg the previous
    # step's rollout planned after the one flown (receding horizon, warm-started)
    carry_plan: bool = False
    # with hiding_model: what a candidate's seen cells add to the filters' spatial width
    # (nats) in the targets' next move (they run from what was seen; planning.flight), per
    # nat of detection information, taken off its score. 0: views cost nothing (the paper)
    flight_cost: float = 0.0
    # also score every candidate's detection term over the true map, as gt-* would
    # (planning.csv ``detection_sum_true``): how far a NeRF scout's visibility is from
    # the truth. Read-only: it consumes no random draw, so the run is otherwise the same
    audit_true_map: bool = False
    # resolution of the depth renders that decide which cells a view sees; 0 = the
    # simulator's default (sim.world.VISIBILITY_PX, chosen by its agreement with ray casts)
    visibility_px: int = 0
    # line of sight to the cells: heightfield, or render (the references; sensing.py)
    visibility: str = "heightfield"
    # what hides a cell from the NeRF scout (sensing.NERF_OCCLUDERS): its observed
    # surfaces closed by one voxel, or grown by one (belief/nerf.py)
    nerf_occluders: str = "closed"
    # whether the NeRF scout's observed ground hides cells like any surface, or the
    # ground plane is known (sensing.NERF_GROUNDS; docs/results.md says why it matters)
    nerf_ground: str = "observed"
    n_yaws: int = 4
    # NeRF scout (nerf-mi / nerf-map)
    nerf_profile: str = "cpu-fast"
    nerf_steps: int = 0  # training steps after the survey and each planning step; 0 = profile's
    # the paper's offline variant: first a nerf-mi flight of this many planning steps
    # (its own survey, targets and seed), whose NeRF the episode then starts from
    pretrain_steps: int = 0
    pretrain_nerf_steps: int = 0  # training steps per phase of that flight; 0 = profile's
    device: str = "auto"  # auto, cpu or cuda
    precision: str = "auto"  # the NeRF MLP's: auto (per machine), fp32, bf16; nerf/precision.py
    scoring_px: int = 8  # of the ensemble renders that score candidates (bench_scene_scoring)
    nerf_render_px: int = 80  # resolution of the NeRF view recorded at each planning step
    # pixels per image of the belief PSNR after each phase (a metric only: the 20 newest
    # images, a seeded random subset of each; belief/nerf.py); 0: no PSNR
    psnr_pixels: int = 256
    # recording
    record_images: bool = True

    def __post_init__(self) -> None:
        _require(
            self.policy in SCOUT_POLICIES,
            f"unknown policy {self.policy!r}; choose one of {', '.join(SCOUT_POLICIES)}",
        )
        _require(
            self.target_policy in TARGET_POLICIES,
            f"unknown target policy {self.target_policy!r}; choose one of "
            f"{', '.join(TARGET_POLICIES)}",
        )
        for name, valid in (
            ("kernel", KERNELS),
            ("motion_rule", MOTION_RULES),
            ("estimator", ESTIMATORS),
            ("detect_rule", DETECT_RULES),
            ("seen_reset", SEEN_RESETS),
            ("objective_score", OBJECTIVE_SCORES),
            ("negative_update", NEGATIVE_UPDATES),
            ("camera_sweep", CAMERA_SWEEPS),
            ("survey", SURVEYS),
            ("visibility", VISIBILITY_METHODS),
            ("joint", JOINT_RULES),
            ("horizon_filters", HORIZON_FILTERS),
            ("spare_rows", SPARE_ROWS),
            ("spare_prior", SPARE_PRIORS),
            ("filter_cells", FILTER_CELLS),
            ("filter_sees", FILTER_SEES),
            ("planner_sees", FILTER_SEES),
            ("nerf_occluders", NERF_OCCLUDERS),
            ("nerf_ground", NERF_GROUNDS),
        ):
            _require(
                getattr(self, name) in valid,
                f"unknown {_flag(name)} {getattr(self, name)!r}; choose one of "
                f"{', '.join(valid)}",
            )
        _require(
            self.choice in ("", *CHOICE_RULES),
            f"unknown choice {self.choice!r}; choose one of {', '.join(CHOICE_RULES)} "
            "(or leave it empty for the objective's own)",
        )
        _require(self.filter_sees == "point" or self.detect_rule == "sprite",
                 "filter_sees=sprite needs detect_rule=sprite: the filters would expect "
                 "detections the sensor does not make")
        _require(self.planner_sees == "point" or self.detect_rule == "sprite",
                 "planner_sees=sprite needs detect_rule=sprite: the planner would score "
                 "detections the sensor does not make")
        _require(self.planner_sees == "point" or not self.uses_nerf,
                 f"planner_sees=sprite needs a gt-* policy, got {self.policy!r}: the NeRF "
                 "belief's visibility has the 1 px rule only")
        _require(not self.audit_true_map or OBJECTIVES[self.objective].needs_visibility,
                 f"audit_true_map needs a scout that scores views, got {self.policy!r} "
                 "(its draw is uniform: there is no score to audit)")
        _require(self.cell_altitude_m >= 0,
                 f"cell_altitude_m must be >= 0 (0: the targets' altitude), got "
                 f"{self.cell_altitude_m}")
        _require(self.choice_temperature > 0,
                 f"choice_temperature must be positive, got {self.choice_temperature}")
        _require(
            self.detect_range_m > 0 and self.seen_range_m >= 0,
            f"{_flag('detect_range_m')} must be positive and seen_range_m >= 0 "
            "(0: the detection range)",
        )
        for name in (
            "targets",
            "scouts",
            "survey_images",
            "planning_steps",
            "control_steps",
            "candidates",
            "particles",
            "width_px",
            "height_px",
            "n_yaws",
            "seen_reset_every",
            "predict_every",
            "evasive_edges_per_step",
            "scoring_px",
            "nerf_render_px",
        ):
            _require(
                getattr(self, name) > 0,
                f"{_flag(name)} must be positive, got {getattr(self, name)}",
            )
        _require(
            0 < self.detect_prob <= 1, f"{_flag('detect_prob')} must be in (0, 1], "
            f"got {self.detect_prob}"
        )
        _require(0 < self.hfov_deg < 180,
                 f"hfov_deg must be in (0, 180) degrees, got {self.hfov_deg}")
        _require(
            0 <= self.false_alarm_prob < self.detect_prob,
            "false_alarm_prob must be in [0, detect_prob)",
        )
        _require(
            0 <= self.turn_steps < self.control_steps,
            f"turn_steps must be in [0, control_steps), got {self.turn_steps}",
        )
        _require(self.scout_separation_m >= 0,
                 f"{_flag('scout_separation_m')} must be >= 0, got {self.scout_separation_m}")
        _require(not self.hiding_model or self.target_policy == "active",
                 f"hiding_model is the active targets' rule; use it with "
                 f"{_flag('target_policy')} active")
        _require(self.scouts == 1 or not self.pretrain_steps,
                 f"{_flag('pretrain_steps')} flies one scout; use it with {_flag('scouts')} 1")
        _require(0 <= self.aimed_candidates <= self.candidates,
                 f"aimed_candidates must be in [0, candidates = {self.candidates}], got "
                 f"{self.aimed_candidates}")
        _require(self.aim_radius_m > 0,
                 f"aim_radius_m must be positive, got {self.aim_radius_m}")
        _require(self.leg_views >= 0, f"leg_views must be >= 0, got {self.leg_views}")
        _require(1 <= self.horizon <= MAX_HORIZON,
                 f"horizon must be in [1, {MAX_HORIZON}] planning steps, got {self.horizon}")
        _require(not self.carry_plan or self.horizon > 1,
                 "carry_plan carries the lookahead's next leg; use it with horizon >= 2")
        _require(self.flight_cost >= 0, f"flight_cost must be >= 0, got {self.flight_cost}")
        _require(not self.flight_cost or self.hiding_model,
                 "flight_cost predicts the targets' move by their rule; use it with "
                 "hiding_model = true")
        _require(self.visibility_px >= 0, f"visibility_px must be >= 0, got {self.visibility_px}")
        _require(self.nerf_steps >= 0, f"{_flag('nerf_steps')} must be >= 0, got {self.nerf_steps}")
        _require(self.psnr_pixels >= 0, f"psnr_pixels must be >= 0, got {self.psnr_pixels}")
        _require(
            self.pretrain_steps >= 0 and self.pretrain_nerf_steps >= 0,
            f"{_flag('pretrain_steps')} and {_flag('pretrain_nerf_steps')} must be >= 0",
        )
        _require(
            not self.pretrain_steps or self.uses_nerf,
            f"{_flag('pretrain_steps')} pretrains a NeRF; policy {self.policy!r} has none: use "
            "nerf-mi or nerf-map",
        )
        _require(
            self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:"),
            f"unknown device {self.device!r}; use auto, cpu or cuda",
        )
        _require(self.lambda_ >= 0, f"{_flag('lambda_')} must be non-negative, got {self.lambda_}")
        _require(self.seed >= 0, f"{_flag('seed')} must be a non-negative integer, got {self.seed}")
        _require(self.precision in ("auto", "fp32", "bf16"),  # nerf.precision.PRECISIONS
                 f"unknown precision {self.precision!r}; choose auto, fp32 or bf16")
        _require(
            self.objective in OBJECTIVES,
            f"policy {self.policy!r} with objective_score {self.objective_score} needs "
            f"objective {self.objective!r}; known: {', '.join(OBJECTIVES)}",
        )
        # The map name is checked against the map store and the NeRF profile against
        # nerf.config.PROFILES by the runner (episode.runner, belief.factory), still
        # before the run folder: both need more than this module may import.

    @property
    def uses_nerf(self) -> bool:
        return self.policy.startswith("nerf")

    @property
    def objective(self) -> str:
        """The name of the policy's objective in planning.objectives.OBJECTIVES."""
        name = self.policy.split("-", 1)[1]
        if self.objective_score == "reference" and name in ("mi", "map"):
            return f"reference-{name}"
        return name

    @property
    def predicts(self) -> bool:
        """Whether the filters take motion steps at all."""
        return self.predict_stationary or self.target_policy != "stationary"

    def seen_reset_before(self, planning_step: int) -> bool:
        """Whether the seen buffer is emptied at the start of ``planning_step`` (after
        the targets' choice under ``reference``, before it under ``before``)."""
        k, every = planning_step, self.seen_reset_every
        if self.seen_reset == "reference":
            return k >= 1 and (k - 1) % every == 0
        return k > 0 and k % every == 0

    @property
    def scored_views_delay(self) -> int:
        """Motion steps from a planning step to the mean time of the views its candidates
        are scored on (the final turn; the whole leg with ``leg_views``), or 0 when the
        candidates are scored against the filters as they are."""
        if not (self.score_predicted and self.predicts):
            return 0
        return int(round(self._scored_views_after_steps / self.predict_every))

    @property
    def _scored_views_after_steps(self) -> float:
        """Control steps from a planning step to the mean time of the views its
        candidates are scored on: the middle of the leg with ``leg_views``, else the
        middle of the final turn."""
        return self.control_steps / 2 if self.leg_views else (
            self.control_steps - self.turn_steps / 2)

    @property
    def ahead_delays(self) -> tuple[int, ...]:
        """Motion steps from a planning step to the views of each later leg of the
        lookahead (``horizon_filters = "predicted"``); empty when the later legs take
        the filters as they are (open loop, or targets that take no motion step)."""
        if self.horizon <= 1 or self.horizon_filters != "predicted" or not self.predicts:
            return ()
        return tuple(  # the motion steps taken before the mean time of each leg's views
            int((self._scored_views_after_steps + d * self.control_steps)
                // self.predict_every)
            for d in range(1, self.horizon))

    @property
    def total_steps(self) -> int:
        return self.survey_images + self.planning_steps * self.control_steps

    @property
    def camera_intrinsics(self) -> Intrinsics:
        """The scout camera's: what it renders and records."""
        return Intrinsics(self.width_px, self.height_px, self.hfov_deg)

    def visibility_intrinsics(self, simulator_default: Intrinsics) -> Intrinsics:
        """Of the depth renders that decide which cells a view sees (detections, seen
        cells, the known map's visibility): ``visibility_px`` wide, else the simulator's."""
        if self.visibility_px:
            return self.camera_intrinsics.scaled(self.visibility_px)
        return simulator_default

    def resolved(self) -> EpisodeConfig:
        """This config with "the profile's" (0) NeRF steps and the "auto" precision spelled
        out: what a run records in config.json and what a sweep hashes, so that a profile
        change, or a machine that trains in another precision, is a new run."""
        if not self.uses_nerf:
            return self
        from activescout.nerf.config import get_profile
        from activescout.nerf.precision import resolve

        steps = get_profile(self.nerf_profile).steps_per_phase
        pretrain_steps = (self.pretrain_nerf_steps or steps) if self.pretrain_steps else None
        return self.override(nerf_steps=self.nerf_steps or steps,
                             pretrain_nerf_steps=pretrain_steps,
                             precision=resolve(self.precision, self.device))

    def identity(self) -> dict:
        """What makes two runs the same run, as the run's config.json holds it: the
        resolved config, and for a NeRF scout the contents of its profile under ``"nerf"``
        (a profile edited in code is a new run, never a reuse of folders trained with the
        old one)."""
        resolved = self.resolved()
        identity = {"config": resolved.to_dict()}
        if self.uses_nerf:
            from activescout.nerf.config import get_profile, with_precision

            profile = with_precision(get_profile(self.nerf_profile), resolved.precision)
            identity["nerf"] = profile.to_dict()
        return identity

    @property
    def pretrain_config(self) -> EpisodeConfig | None:
        """The offline variant's pretraining flight: MI flight over the NeRF, with a seed
        derived from this one (other targets, another survey), no pretraining of its own."""
        if not self.pretrain_steps:
            return None
        seed = int(np.random.SeedSequence([self.seed, 1]).generate_state(1)[0])
        return replace(
            self,
            policy="nerf-mi",
            planning_steps=self.pretrain_steps,
            nerf_steps=self.pretrain_nerf_steps,
            pretrain_steps=0,
            pretrain_nerf_steps=0,
            seed=seed,
        )

    def to_dict(self) -> dict:
        return asdict(self)

    def override(self, **changes) -> EpisodeConfig:
        """A copy with the given fields changed (``None`` values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


#: Presets shipped with the package: ``NAME.toml`` files of config fields.
PRESETS_DIR = Path(__file__).resolve().parents[1] / "data" / "presets"


def available_presets() -> list[str]:
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


def load_preset(name: str) -> dict:
    """A shipped preset's checked field values, or a UserError naming the presets."""
    if name not in available_presets():
        raise UserError(
            f"unknown preset {name!r}; choose one of {', '.join(available_presets())}"
        )
    return load_config_file(PRESETS_DIR / f"{name}.toml")


def load_config_file(path: Path) -> dict:
    """Read a TOML or JSON config file into checked field values."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"config file {path} does not exist")
    try:
        text = path.read_bytes()
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text.decode())
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"config file {path} is not valid TOML/JSON: {exc}") from exc
    return check_fields(data, where=str(path))


def check_fields(data: dict, where: str) -> dict:
    types_by_name = {f.name: f.type for f in fields(EpisodeConfig)}
    aliases = {"lambda": "lambda_"}
    checked = {}
    for key, value in data.items():
        name = aliases.get(key, key).replace("-", "_")
        if name not in types_by_name:
            raise UserError(
                f"{where}: unknown config key {key!r}; known keys: "
                f"{', '.join(sorted(types_by_name))}"
            )
        checked[name] = _coerce(name, value, types_by_name[name], where)
    return checked


def _coerce(name: str, value, annotation, where: str):
    expected = {"int": int, "float": float, "str": str, "bool": bool}[str(annotation)]
    ok = isinstance(value, expected) and not (expected is int and isinstance(value, bool))
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not ok:
        raise UserError(f"{where}: {name!r} must be {expected.__name__}, got {value!r}")
    return value


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise UserError(message)


def _flag(name: str) -> str:
    """How an error names a field: by its flag where ``run`` has one, else by its key."""
    return RUN_FLAGS.get(name, name)
