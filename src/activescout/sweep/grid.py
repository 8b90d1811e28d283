"""The grid of a sweep: axes (maps x policies x target policies x seeds x any varied field)
over base settings, expanded into runs that each have a name and a config hash.

Everything here is checked before anything is written: unknown names, empty axes,
malformed ``--set`` values and unknown sweep-file keys raise one `UserError` line.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from activescout.episode.config import SCOUT_POLICIES, EpisodeConfig, check_fields
from activescout.errors import UserError
from activescout.targets import TARGET_POLICIES

# The axes every sweep has; any other config field can be varied through `vary`.
AXES = ("maps", "policies", "target_policies", "seeds")
AXIS_FIELD = {"maps": "map", "policies": "policy", "target_policies": "target_policy",
              "seeds": "seed"}
FILE_KEYS = (*AXES, "settings", "vary")
HASH_CHARS = 8


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid: its folder name (readable part + config hash) and config."""

    name: str
    config_hash: str
    config: EpisodeConfig

    def to_dict(self) -> dict:
        c = self.config
        return {"name": self.name, "config_hash": self.config_hash, "map": c.map,
                "policy": c.policy, "target_policy": c.target_policy, "seed": c.seed}


@dataclass(frozen=True)
class SweepSpec:
    """Axes of the grid and the base settings every run shares.

    ``settings``: `EpisodeConfig` fields (checked) applied to every run.
    ``vary``: extra axes, field name -> values (e.g. ``{"lambda_": (1.0, 10.0)}``).
    """

    maps: tuple[str, ...]
    policies: tuple[str, ...]
    seeds: tuple[int, ...]
    target_policies: tuple[str, ...] = ("active",)
    settings: dict = field(default_factory=dict)
    vary: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"maps": list(self.maps), "policies": list(self.policies),
                "target_policies": list(self.target_policies), "seeds": list(self.seeds),
                "settings": dict(self.settings),
                "vary": {k: list(v) for k, v in self.vary.items()}}

    def runs(self, known_maps: list[str] | None = None) -> list[RunSpec]:
        """Every combination, checked: unknown names and bad values raise `UserError`."""
        self._check(known_maps)
        varied = list(self.vary)
        runs = []
        for map_name, policy, target_policy, seed, *values in itertools.product(
            self.maps, self.policies, self.target_policies, self.seeds,
            *(self.vary[k] for k in varied),
        ):
            changes = dict(zip(varied, values, strict=True))
            config = EpisodeConfig(**{**self.settings, **changes, "map": map_name,
                                      "policy": policy, "target_policy": target_policy,
                                      "seed": seed})
            runs.append(make_run(config, changes))
        return runs

    def _check(self, known_maps: list[str] | None) -> None:
        for axis in AXES:
            if not getattr(self, axis):
                raise UserError(f"the sweep has no {axis}; give at least one (--{_flag(axis)})")
        _check_names("policy", self.policies, SCOUT_POLICIES)
        _check_names("target policy", self.target_policies, tuple(TARGET_POLICIES))
        if known_maps is not None:
            _check_names("map", self.maps, tuple(known_maps),
                         hint=" (build one with `activescout fetch-map`)")
        for name, values in self.vary.items():
            if not values:
                raise UserError(f"vary.{name} is empty; give at least one value")


def make_run(config: EpisodeConfig, varied: dict | None = None) -> RunSpec:
    digest = identity_hash(config.identity())  # as the run's config.json has it
    parts = [config.map, config.policy, config.target_policy, f"s{config.seed}"]
    parts += [f"{_short(k)}{_value_text(v)}" for k, v in (varied or {}).items()]
    return RunSpec(name="-".join(parts + [digest]), config_hash=digest, config=config)


def identity_hash(identity: dict) -> str:
    """Short hash of a run's identity (`EpisodeConfig.identity`: the fully resolved
    config, every field, defaults included, and a NeRF scout's profile), so that two
    different runs never share a folder; stable across processes and machines."""
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_CHARS]


def recorded_identity(config_json: dict) -> dict:
    """The identity a run's config.json records (see `EpisodeConfig.identity`)."""
    return {key: config_json[key] for key in ("config", "nerf") if key in config_json}


def parse_list(text: str | None, what: str, kind: type = str) -> tuple | None:
    """``"a,b, c"`` -> ``("a", "b", "c")`` (order kept, duplicates dropped)."""
    if text is None:
        return None
    items = [t.strip() for t in text.split(",")]
    if not all(items):
        raise UserError(f"--{what} {text!r} has an empty item; give names separated by commas")
    if kind is int:
        try:
            items = [int(t) for t in items]
        except ValueError as exc:
            raise UserError(f"--{what} {text!r} must be integers separated by commas") from exc
    return tuple(dict.fromkeys(items))


def parse_sets(pairs: list[str] | None) -> dict:
    """``["planning_steps=2", "kernel=gaussian"]`` -> checked config fields.

    Values are read as TOML (``2``, ``0.5``, ``true``, ``"x"``); a bare word that is not
    TOML is taken as a string, so ``kernel=gaussian`` works without quotes.
    """
    raw = {}
    for pair in pairs or []:
        key, text = _key_and_text(pair, "--set", "key=value")
        raw[key] = _toml_value(text)
    settings = check_fields(raw, where="--set")
    _refuse_axes(settings, "--set")
    return settings


def _key_and_text(pair: str, flag: str, usage: str) -> tuple[str, str]:
    """``"key = text"`` -> (key, text), both stripped; a pair without both is refused."""
    key, sep, text = pair.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or not key or not text:
        raise UserError(f"{flag} {pair!r} is malformed; write {flag} {usage}")
    return key, text


def load_sweep_file(path: Path) -> dict:
    """Read a sweep file (TOML) into `SweepSpec` keyword arguments, checked."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"sweep file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"sweep file {path} is not valid TOML: {exc}") from exc
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        raise UserError(f"{path}: unknown key {unknown[0]!r}; known keys: {', '.join(FILE_KEYS)}")
    spec = {}
    for axis in AXES:
        if axis in data:
            spec[axis] = _file_list(path, axis, data[axis], int if axis == "seeds" else str)
    settings = _file_table(path, "settings", data.get("settings", {}))
    spec["settings"] = check_fields(settings, where=f"{path} [settings]")
    _refuse_axes(spec["settings"], f"{path} [settings]")
    raw_vary = _file_table(path, "vary", data.get("vary", {}))
    for key, values in raw_vary.items():
        if not isinstance(values, list):
            raise UserError(f"{path}: vary.{key} must be a list of values")
    spec["vary"] = check_vary(raw_vary, f"{path} [vary]")
    return spec


def parse_vary(pairs: list[str] | None) -> dict:
    """``["scouts=1,2,3", "joint=greedy,independent"]`` -> checked extra axes, as a
    sweep file's ``[vary]`` table gives them (:func:`check_vary`). Each value is read
    as a ``--set`` value is (TOML, else a bare word)."""
    raw = {}
    for pair in pairs or []:
        key, text = _key_and_text(pair, "--vary", "key=value1,value2")
        items = [t.strip() for t in text.split(",")]
        if not all(items):
            raise UserError(f"--vary {pair!r} has an empty value; separate values by commas")
        raw[key] = [_toml_value(t) for t in items]
    return check_vary(raw, "--vary")


def check_vary(raw: dict, where: str) -> dict:
    """Field name -> values (tuple, order kept, duplicates dropped), every value of the
    field's type (``check_fields``); the sweep's own axes refused. Values the config
    itself refuses (``scouts = 0``) are refused when the grid builds its configs
    (``SweepSpec.runs``), before any run folder."""
    vary = {}
    for key, values in raw.items():
        checked = [check_fields({key: v}, where=where) for v in values]
        if not checked:
            raise UserError(f"{where}: {key} has no values; give at least one")
        name = next(iter(checked[0]))
        vary[name] = tuple(dict.fromkeys(c[name] for c in checked))
    _refuse_axes(vary, where)
    return vary


def _check_names(what: str, names: tuple, known: tuple, hint: str = "") -> None:
    for name in names:
        if name not in known:
            raise UserError(f"unknown {what} {name!r}; choose from {', '.join(known) or 'none'}"
                            f"{hint}")


def _refuse_axes(values: dict, where: str) -> None:
    for axis, name in AXIS_FIELD.items():
        if name in values:
            raise UserError(f"{where}: {name} is an axis of the sweep; list it with "
                            f"--{_flag(axis)} (or `{axis} = [...]` in the sweep file)")


def _file_list(path: Path, key: str, value, kind: type) -> tuple:
    if not isinstance(value, list) or not all(
        isinstance(v, kind) and not isinstance(v, bool) for v in value
    ):
        raise UserError(f"{path}: {key} must be a list of {kind.__name__}s, got {value!r}")
    return tuple(dict.fromkeys(value))


def _file_table(path: Path, key: str, value) -> dict:
    if not isinstance(value, dict):
        raise UserError(f"{path}: {key} must be a table ([{key}])")
    return value


def _toml_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _flag(axis: str) -> str:
    return "target-policy" if axis == "target_policies" else axis


def _short(name: str) -> str:
    return name.rstrip("_").replace("_", "")


def _value_text(value) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]", "_", str(value))
