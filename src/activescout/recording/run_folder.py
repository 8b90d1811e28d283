"""One run = one folder: config, metrics tables written row by row, the MCAP log, a summary.

Files:
- ``config.json``: the resolved config (every field, defaults included), seed, versions.
- ``metrics.csv``: one row per control step, flushed as written.
- ``planning.csv``: one row per candidate of each scout per planning step (scores, terms).
- ``episode.mcap``: the log (see :mod:`activescout.recording.mcap_log`).
- ``summary.json``: TE mean / min / max and the run's status (``complete``,
  ``interrupted`` or ``failed``), written at the end, also after an error or Ctrl-C.
"""

from __future__ import annotations

import csv
import json
import platform
import shutil
from datetime import datetime
from importlib import metadata
from pathlib import Path

from activescout.errors import UserError

CONFIG, METRICS, PLANNING, LOG, SUMMARY = (
    "config.json",
    "metrics.csv",
    "planning.csv",
    "episode.mcap",
    "summary.json",
)
VERSIONED_PACKAGES = (
    "activescout",
    "numpy",
    "torch",
    "pyrender",
    "trimesh",
    "rotorpy",
    "mcap",
    "foxglove-schemas-protobuf",
    "osmium",
    "scipy",
)


def default_run_dir(root: Path, map_name: str, policy: str, target_policy: str, seed: int) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(root) / f"{map_name}-{policy}-{target_policy}-s{seed}-{stamp}"


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def prepare_run_dir(path: Path, force: bool) -> Path:
    """Refuse an existing run folder unless ``force`` (then it is replaced)."""
    path = Path(path)
    if path.exists():
        if not force:
            raise UserError(
                f"run folder {path} exists already; choose another --run-dir or "
                f"pass --force to replace it"
            )
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


class CsvTable:
    """A CSV file written one row at a time and flushed, so a crash keeps every row."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._writer: csv.DictWriter | None = None

    def write(self, row: dict) -> None:
        if self._writer is None:
            self._writer = csv.DictWriter(self._file, fieldnames=list(row))
            self._writer.writeheader()
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def write_json(path: Path, data: dict) -> None:
    tmp = Path(path).with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float))
    tmp.replace(path)
