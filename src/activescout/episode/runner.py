"""`run_episode`: one episode into one run folder, safe against errors and Ctrl-C."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from activescout.belief.base import SceneBelief
from activescout.belief.factory import make_belief
from activescout.camera import DEPTH_KIND, SKY_DEPTH_M
from activescout.episode.config import EpisodeConfig
from activescout.episode.loop import Episode, ProgressFn, world_for
from activescout.episode.recorder import EpisodeRecorder
from activescout.episode.scouts import survey_starts
from activescout.errors import UserError
from activescout.maps import CityMap, load_city
from activescout.recording import run_folder as rf
from activescout.recording.mcap_log import EpisodeLog
from activescout.recording.metrics import tracking_error_summary
from activescout.recording.sink import TeeRecorder

PRETRAIN_PREFIX = "pretrain_"  # the offline variant's pretraining flight, beside the run


def run_episode(
    config: EpisodeConfig,
    run_dir: Path,
    force: bool = False,
    progress: ProgressFn | None = None,
    city: CityMap | None = None,
    live: bool = False,
    live_address: str | None = None,
) -> dict:
    """Run one episode, recording into ``run_dir``; returns the summary.

    Everything that can be checked is checked before the folder is created, so bad
    input leaves nothing behind. Once running, an error or Ctrl-C still closes the log
    (a valid MCAP with every completed step) and writes a summary saying what happened.
    ``city`` overrides the map named in the config (tests pass a synthetic city).
    ``live`` also streams the run to a Rerun viewer (spawned, or at ``live_address``).
    """
    city = city or _load_map(config.map)
    world = world_for(config, city)
    belief = make_belief(config, world)
    # several scouts: refuse a map without room for their survey starts before the folder
    starts_m = survey_starts(city.scene, world, config.scouts, config.scout_separation_m)
    run_dir = rf.prepare_run_dir(run_dir, force)
    rf.write_json(run_dir / rf.CONFIG, _resolved_config(config))
    if config.uses_nerf:
        from activescout.nerf.precision import describe

        print(describe(_machine(config)), file=sys.stderr)  # the run's first line
    recorder = _recorder(run_dir, "", config, city, belief)
    if live:
        from activescout.report.live import RerunLiveSink  # rerun: on use only

        sink = RerunLiveSink(city, config.camera_intrinsics, address=live_address,
                             recording_id=run_dir.name, n_scouts=config.scouts)
        recorder = TeeRecorder(recorder, sink)
    pre = config.pretrain_config
    offset = pre.total_steps if pre else 0
    main_progress = None
    if progress:
        def main_progress(step: int, total: int, te: float) -> None:
            progress(offset + step, offset + total, te)
    episode = Episode(config, world, belief, recorder, progress=main_progress, starts_m=starts_m)
    started, status, error = time.perf_counter(), "failed", ""
    try:
        if pre:
            _pretrain(pre, city, belief, run_dir, progress, offset + config.total_steps)
        episode.run()
        belief.save(run_dir)
        status = "complete"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        recorder.close()
        summary = _summary(episode, recorder, status, error, time.perf_counter() - started)
        rf.write_json(run_dir / rf.SUMMARY, summary)
    return summary


def _recorder(run_dir: Path, prefix: str, config: EpisodeConfig, city: CityMap,
              belief: SceneBelief) -> EpisodeRecorder:
    return EpisodeRecorder(
        EpisodeLog(run_dir / f"{prefix}{rf.LOG}", config.camera_intrinsics),
        rf.CsvTable(run_dir / f"{prefix}{rf.METRICS}"),
        rf.CsvTable(run_dir / f"{prefix}{rf.PLANNING}"),
        city.grid,
        city.scene.target_altitude_m,
        config.record_images,
        belief_metrics=belief.metric_names,
    )


def _pretrain(pre: EpisodeConfig, city: CityMap, belief: SceneBelief, run_dir: Path,
              progress: ProgressFn | None, grand_total: int) -> None:
    """The offline variant: fly ``pre`` (MI over the same NeRF, its own seed and training
    steps per phase) and keep what the NeRF learned. Recorded beside the run as
    ``pretrain_*`` files (a recording of its own, not a run: reports do not count it);
    its NeRF is saved as ``pretrain_nerf.pt``."""
    world = world_for(pre, city)
    flight = make_belief(pre, world, continues=belief)
    recorder = _recorder(run_dir, PRETRAIN_PREFIX, pre, city, flight)
    bar = (lambda step, _total, te: progress(step, grand_total, te)) if progress else None
    try:
        Episode(pre, world, flight, recorder, progress=bar).run()
    finally:
        recorder.close()
    flight.save(run_dir, prefix=PRETRAIN_PREFIX)


def _load_map(name: str) -> CityMap:
    try:
        return load_city(name)
    except KeyError as exc:
        raise UserError(str(exc.args[0])) from exc


def _resolved_config(config: EpisodeConfig) -> dict:
    resolved = {
        **config.identity(),
        "depth": {"kind": DEPTH_KIND, "sky_m": SKY_DEPTH_M},
        "versions": rf.package_versions(),
    }
    if config.uses_nerf:
        resolved["machine"] = _machine(config)
    return resolved


def _machine(config: EpisodeConfig) -> dict:
    """A NeRF scout's precision, why it was chosen, and the CPU it runs on."""
    from activescout.nerf.precision import machine_record  # torch: NeRF scouts only

    return machine_record(config.precision, config.device)


def _summary(
    episode: Episode, recorder: EpisodeRecorder, status: str, error: str, seconds: float
) -> dict:
    errors = np.array(episode.state.errors_m)
    summary = {
        "status": status,
        "steps": int(recorder.steps_done),
        "planned_steps": episode.config.total_steps,
        "wall_s": seconds,
        "map": episode.config.map,
        "policy": episode.config.policy,
        "target_policy": episode.config.target_policy,
        "seed": episode.config.seed,
        "targets": episode.config.targets,
        "warnings": recorder.warnings,
    }
    if error:
        summary["error"] = error
    if errors.size:
        summary.update(tracking_error_summary(errors))
    return summary
