"""Run folders into pandas: find them, read them, survive crashed and partial runs.

A run folder is any folder with a ``metrics.csv`` (recording/README.md). Runs are found
recursively under each path given. A run killed hard has no ``summary.json`` and may end
in a partial CSV line: it is read up to its last complete step, with a warning, and its
tracking error is recomputed from the metrics table (never taken from the summary, so
that complete and partial runs are measured the same way). A run still in progress has
no summary either; it is told from a dead one by its log's write lock
(``mcap_log.is_being_written``), which the kernel drops however its process ends.
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from activescout.episode.config import EpisodeConfig
from activescout.errors import UserError
from activescout.recording import run_folder as rf
from activescout.recording.mcap_log import is_being_written
from activescout.recording.metrics import tracking_error_summary

ERROR_COLUMN = re.compile(r"^error_m_(\d+)$")


@dataclass
class Run:
    """One recorded episode, read back."""

    path: Path
    config: dict  # EpisodeConfig fields
    summary: dict | None  # None: the run never wrote one (killed hard, or still running)
    metrics: pd.DataFrame  # one row per complete control step
    planning: pd.DataFrame  # one row per candidate per planning step (may be empty)
    warnings: list[str] = field(default_factory=list)
    running: bool = False  # no summary yet and a live process writes its log

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def map(self) -> str:
        return str(self._field("map"))

    @property
    def policy(self) -> str:
        return str(self._field("policy"))

    @property
    def method(self) -> str:
        return method_label(self.config)

    @property
    def target_policy(self) -> str:
        return str(self._field("target_policy"))

    @property
    def seed(self) -> int:
        return int(self._field("seed"))

    @property
    def status(self) -> str:
        if self.summary:
            return self.summary.get("status", "unknown")
        return "running" if self.running else "crashed"

    @property
    def steps(self) -> int:
        return len(self.metrics)

    @property
    def survey_steps(self) -> int:
        return int(self.config.get("survey_images", 0))

    @property
    def n_targets(self) -> int:
        return len(self.target_ids)

    @property
    def target_ids(self) -> list[int]:
        return sorted(int(m.group(1)) for c in self.metrics.columns if (m := ERROR_COLUMN.match(c)))

    @property
    def estimator(self) -> str:
        """The estimator of the run's own ``error_m_{i}`` columns (its config's)."""
        return str(self.config.get("estimator", "mean"))

    def errors_m(self, estimator: str | None = None) -> np.ndarray:
        """(steps, targets) planar tracking error e_it of ``estimator`` (default: the
        run's own); NaN where the run did not record that estimator."""
        if estimator is None or estimator == self.estimator:
            columns = [f"error_m_{i}" for i in self.target_ids]
        else:
            columns = [f"error_{estimator}_m_{i}" for i in self.target_ids]
        if not all(c in self.metrics for c in columns):
            return np.full((self.steps, self.n_targets), np.nan)
        return self.metrics[columns].to_numpy(np.float64)

    def tracking_error(self, estimator: str | None = None) -> dict[str, float]:
        """TE mean / min / max of this run (the one definition, recording.metrics) by
        ``estimator`` (default: the run's own)."""
        errors = self.errors_m(estimator) if self.steps and self.n_targets else np.zeros(0)
        if errors.size == 0 or np.isnan(errors).any():
            return {"te_mean_m": np.nan, "te_min_m": np.nan, "te_max_m": np.nan}
        return tracking_error_summary(errors)

    def psnr_mean_db(self) -> float:
        """PSNR on the 20 most recent images, averaged over the phases that scored it
        (the paper's Figure 7 metric as one number per run); NaN without a NeRF."""
        if "belief_psnr_db" not in self.psnr_columns():
            return np.nan
        return float(self.metrics["belief_psnr_db"].mean())

    def psnr_columns(self) -> list[str]:
        """``belief_psnr*`` columns with at least one value: present for NeRF runs."""
        return [
            c
            for c in self.metrics.columns
            if c.startswith("belief_psnr") and self.metrics[c].notna().any()
        ]

    def _field(self, name: str):
        if self.summary and name in self.summary:
            return self.summary[name]
        return self.config.get(name, "?")


DEFAULT_NERF_PROFILE = EpisodeConfig.nerf_profile


def method_label(config: dict) -> str:
    """The method a run used, as the table names it: the scout policy, plus the NeRF
    variant when the config names one (``nerf_steps`` training steps per phase,
    ``pretrain_steps`` > 0 for the offline-pretrained NeRF) and the NeRF profile when it
    is not the default one, so runs of two profiles never share a row: e.g.
    ``nerf-mi:0.1k`` (cpu-fast), ``nerf-mi:0.1k (cpu-fine)``, ``nerf-mi:4k (paper)``."""
    policy = str(config.get("policy", "?"))
    if not policy.startswith("nerf"):
        return policy
    label = policy
    steps = config.get("nerf_steps")
    if config.get("pretrain_steps"):
        label = f"{policy}:offline"
    elif isinstance(steps, int | float) and steps > 0:
        label = f"{policy}:{steps / 1000:g}k"
    profile = config.get("nerf_profile", DEFAULT_NERF_PROFILE)
    return label if profile == DEFAULT_NERF_PROFILE else f"{label} ({profile})"


#: The paper's Table II methods (``paper_method`` in data/paper_table2.csv) by policy.
PAPER_KNOWN_MAP = {"gt-mi": "GTmap+MI", "gt-map": "GTmap+MAP"}
PAPER_NERF = {"full": "NeRF:4k+MI", "half": "NeRF:2k+MI", "offline": "offlineNeRF+MI"}


def paper_method(config: dict) -> str | None:
    """The paper's Table II method a run stands for, or None: the known-map MI and MAP
    scouts, and for nerf-mi the paper's three NeRF variants by their role, whatever the
    profile: full training (the profile's steps per phase; the paper's 4k), half of it
    (2k) and the offline-pretrained NeRF. So a ``cpu-fast`` nerf-mi at its 100 steps a
    phase sits beside the paper's NeRF:4k+MI, as ``paper`` at 4000 does."""
    policy = str(config.get("policy", "?"))
    if policy != "nerf-mi":
        return PAPER_KNOWN_MAP.get(policy)
    if config.get("pretrain_steps"):
        return PAPER_NERF["offline"]
    from activescout.nerf.config import get_profile  # no torch: a table of dataclasses

    try:
        full = get_profile(str(config.get("nerf_profile", DEFAULT_NERF_PROFILE))).steps_per_phase
    except UserError:  # a profile this version does not ship: no role to pair
        return None
    steps = config.get("nerf_steps") or full
    roles = {full: "full", full / 2: "half"}
    return PAPER_NERF.get(roles.get(steps, ""))


def find_runs(paths: list[Path]) -> list[Path]:
    """Run folders at or below each path, sorted, without duplicates."""
    found: dict[Path, None] = {}
    for path in map(Path, paths):
        if not path.exists():
            raise UserError(f"{path} does not exist; give run folders or a folder of runs")
        if (path / rf.METRICS).is_file():
            found[path.resolve()] = None
            continue
        for metrics in sorted(path.rglob(rf.METRICS)):
            found[metrics.parent.resolve()] = None
    return list(found)


def load_runs(paths: list[Path]) -> list[Run]:
    """Every run at or below ``paths``; a clear error when there is none."""
    folders = find_runs(paths)
    if not folders:
        shown = ", ".join(str(p) for p in paths)
        raise UserError(
            f"no runs found in {shown} (a run folder holds {rf.METRICS}); "
            f"record one with `activescout run`"
        )
    return [load_run(folder) for folder in folders]


def load_run(path: Path) -> Run:
    path = Path(path)
    warnings: list[str] = []
    config = _read_json(path / rf.CONFIG, warnings).get("config", {})
    summary = _read_json(path / rf.SUMMARY, warnings) or None
    running = summary is None and (path / rf.LOG).is_file() and is_being_written(path / rf.LOG)
    metrics, cut = read_table(path / rf.METRICS)
    planning = read_table(path / rf.PLANNING)[0] if (path / rf.PLANNING).exists() else None
    if cut and not running:  # a live writer may be mid-row
        warnings.append(f"{path.name}: metrics.csv ends in a partial line (dropped)")
    if metrics.empty:
        why = ("still running (an offline run flies its pretraining first)" if running
               else "killed before its first step")
        warnings.append(f"{path.name}: no complete step yet ({why}); left out of the table")
    elif running:
        warnings.append(f"{path.name}: still running; reported up to its last complete "
                        f"step ({len(metrics)} steps)")
    elif summary is None:
        warnings.append(
            f"{path.name}: no summary.json (the run was killed?); "
            f"reported up to its last complete step ({len(metrics)} steps)"
        )
    elif summary.get("status") != "complete":
        warnings.append(
            f"{path.name}: run {summary.get('status', 'unknown')} after {len(metrics)} of "
            f"{summary.get('planned_steps', '?')} steps; reported up to its last complete step"
        )
    if not config and summary is None:
        warnings.append(f"{path.name}: no config.json either; map/policy/seed unknown")
    return Run(
        path=path,
        config=config,
        summary=summary,
        metrics=metrics,
        planning=planning if planning is not None else pd.DataFrame(),
        warnings=warnings,
        running=running,
    )


def read_table(path: Path) -> tuple[pd.DataFrame, bool]:
    """A CSV written row by row, read up to its last complete line.

    Returns the table and whether a partial last line was dropped. A line is complete
    when its newline was written (CsvTable writes and flushes whole rows, so a hard kill
    can only cut the last one)."""
    data = Path(path).read_bytes()
    cut = False
    if data and not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]
        cut = True
    if not data.strip():
        return pd.DataFrame(), cut
    # "detected" holds space-separated target ids: text, not numbers
    table = pd.read_csv(io.BytesIO(data), dtype={"detected": str}, low_memory=False)
    if "detected" in table.columns:
        table["detected"] = table["detected"].fillna("")
    return table, cut


def _read_json(path: Path, warnings: list[str]) -> dict:
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except ValueError as exc:
        warnings.append(f"{path.parent.name}: {path.name} is unreadable ({exc})")
        return {}
