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

from activescout.errors import UserError
from activescout.targets import TARGET_POLICIES
from activescout.tracking import DEFAULT_KERNEL, KERNELS

SCOUT_POLICIES = ("gt-mi", "gt-map", "nerf-mi", "nerf-map")


@dataclass(frozen=True)
class EpisodeConfig:
    map: str = "philly_cc"
    policy: str = "nerf-mi"
    target_policy: str = "active"
    targets: int = 4
    seed: int = 88
    # protocol (paper, "Simulation Experiments")
    survey_images: int = 30
    planning_steps: int = 40
    control_steps: int = 30
    turn_steps: int = 10  # of each leg's control steps, those spent on the final yaw turn
    seen_reset_every: int = 10  # planning steps between resets of the active targets' buffer
    # sensing
    width_px: int = 320
    height_px: int = 320
    hfov_deg: float = 90.0
    detect_prob: float = 0.95
    false_alarm_prob: float = 1e-3
    # tracking
    kernel: str = DEFAULT_KERNEL
    # control steps between motion predictions of the filters: the ring kernel moves mass
    # two cells per application, targets walk one edge per step
    predict_every: int = 1
    # planning
    candidates: int = 10
    particles: int = 10
    lambda_: float = 10.0
    choice: str = ""  # "" = the policy's own rule: proportional for MI, argmax for MAP
    # resolution of the depth renders that decide which cells a view sees; 0 = the
    # simulator's default (sim.world.VISIBILITY_PX, chosen by its agreement with ray casts)
    visibility_px: int = 0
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
        _require(
            self.kernel in KERNELS,
            f"unknown motion kernel {self.kernel!r}; choose one of {', '.join(KERNELS)}",
        )
        for name in (
            "targets",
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
        ):
            _require(
                getattr(self, name) > 0,
                f"{_flag(name)} must be positive, got {getattr(self, name)}",
            )
        _require(
            0 < self.detect_prob <= 1, f"--detect-prob must be in (0, 1], got {self.detect_prob}"
        )
        _require(
            0 <= self.false_alarm_prob < self.detect_prob,
            "--false-alarm-prob must be in [0, detect-prob)",
        )
        _require(
            0 <= self.turn_steps < self.control_steps,
            f"turn_steps must be in [0, control_steps), got {self.turn_steps}",
        )
        _require(self.visibility_px >= 0, f"--visibility-px must be >= 0, got {self.visibility_px}")
        _require(self.nerf_steps >= 0, f"--nerf-steps must be >= 0, got {self.nerf_steps}")
        _require(
            self.pretrain_steps >= 0 and self.pretrain_nerf_steps >= 0,
            "--pretrain-steps and --pretrain-nerf-steps must be >= 0",
        )
        _require(
            not self.pretrain_steps or self.uses_nerf,
            f"--pretrain-steps pretrains a NeRF; policy {self.policy!r} has none: use "
            "nerf-mi or nerf-map",
        )
        _require(
            self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:"),
            f"unknown device {self.device!r}; use auto, cpu or cuda",
        )
        _require(self.lambda_ >= 0, f"--lambda must be non-negative, got {self.lambda_}")
        _require(self.precision in ("auto", "fp32", "bf16"),  # nerf.precision.PRECISIONS
                 f"unknown precision {self.precision!r}; choose auto, fp32 or bf16")

    @property
    def uses_nerf(self) -> bool:
        return self.policy.startswith("nerf")

    @property
    def objective(self) -> str:
        return "map" if self.policy.endswith("-map") else "mi"

    @property
    def total_steps(self) -> int:
        return self.survey_images + self.planning_steps * self.control_steps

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
    return "--" + name.replace("_", "-")
