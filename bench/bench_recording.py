"""Time the episode log's writing (a chunk flushed per control step) and its recovery.

    python bench/bench_recording.py [--steps 200] [--px 320] [--cells 8000]

Writes ``--steps`` control steps of what `EpisodeRecorder.control_step` logs (an RGB
image, z-depth, calibration, pose, four targets, a filter cloud of ``--cells`` points,
the visible cells) three ways, in one run:

- the baseline: the same messages through an ``EpisodeLog`` whose chunks close only by
  size (4 MiB) and that never calls ``end_step``, so a hard kill loses every step since
  the last full chunk;
- ``EpisodeLog`` as an episode uses it: ``end_step`` closes and flushes a chunk per step;
- recovery (``recover_log``) of that log cut in the middle of its last chunk, as a
  SIGKILL leaves it.

Prints ms per step, the ratio against the baseline and the file sizes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from activescout.camera import Intrinsics
from activescout.recording import mcap_log
from activescout.recording.mcap_log import EpisodeLog
from activescout.recording.recover import recover_log


def scene(px: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """A render-like RGB-D pair: flat facades and streets with a little noise."""
    blocks = rng.integers(60, 200, (8, 8, 3), dtype=np.uint8)
    rgb = np.kron(blocks, np.ones((px // 8, px // 8, 1), dtype=np.uint8))
    rgb = np.clip(rgb + rng.integers(0, 6, rgb.shape), 0, 255).astype(np.uint8)
    depth = np.kron(rng.uniform(50, 400, (8, 8)), np.ones((px // 8, px // 8)))
    return rgb, depth.astype(np.float32)


def write(log: EpisodeLog, steps: int, px: int, cells: int, per_step_flush: bool) -> float:
    rng = np.random.default_rng(0)
    frames = [scene(px, rng) for _ in range(8)]
    clouds = rng.uniform(-500, 500, (8, cells, 3))
    t0 = time.perf_counter()
    for step in range(steps):
        rgb, depth = frames[step % 8]
        log.camera(step, np.array([0.0, 0.0, 100.0, 3.0 * step, -45.0]), rgb, depth)
        log.points("/targets/true", step, rng.uniform(size=(4, 3)), {"target": np.arange(4)})
        log.points("/targets/estimate", step, rng.uniform(size=(4, 3)), {"target": np.arange(4)})
        log.points("/tracking/filters", step, clouds[step % 8],
                   {"weight": np.ones(cells), "filter": np.zeros(cells), "target": np.zeros(cells)})
        log.points("/tracking/visible_cells", step, clouds[step % 8][: cells // 4])
        if per_step_flush:
            log.end_step()
    log.close()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--px", type=int, default=320)
    parser.add_argument("--cells", type=int, default=8000)
    args = parser.parse_args()
    intrinsics = Intrinsics(args.px, args.px, 90.0)
    with tempfile.TemporaryDirectory() as tmp:
        base_path, log_path = Path(tmp) / "baseline.mcap", Path(tmp) / "episode.mcap"
        limit = mcap_log.CHUNK_LIMIT_BYTES
        mcap_log.CHUNK_LIMIT_BYTES = 4 << 20  # the baseline's writer: chunks by size
        baseline = EpisodeLog(base_path, intrinsics)
        mcap_log.CHUNK_LIMIT_BYTES = limit
        base_s = write(baseline, args.steps, args.px, args.cells, per_step_flush=False)
        log_s = write(EpisodeLog(log_path, intrinsics), args.steps, args.px, args.cells,
                      per_step_flush=True)
        data = log_path.read_bytes()
        cut = Path(tmp) / "cut" / "episode.mcap"
        cut.parent.mkdir()
        cut.write_bytes(data[: len(data) - 40_000])  # inside the last chunk (summary < 40 kB)
        t0 = time.perf_counter()
        recovery = recover_log(cut)
        recover_s = time.perf_counter() - t0
        sizes = base_path.stat().st_size / 2**20, len(data) / 2**20
    per_step = 1e3 / args.steps
    print(f"{args.steps} steps, {args.px}x{args.px} px, {args.cells} filter cells")
    print(f"baseline (4 MiB chunks, flushed at close): {base_s * per_step:7.2f} ms/step, "
          f"{sizes[0]:.1f} MiB")
    print(f"EpisodeLog (chunk flushed per step):       {log_s * per_step:7.2f} ms/step, "
          f"{sizes[1]:.1f} MiB; ratio {log_s / base_s:.3f}, size ratio {sizes[1] / sizes[0]:.3f}")
    print(f"recover_log of the cut log: {recovery.steps} steps ({recovery.messages} messages) "
          f"in {recover_s:.2f} s ({recover_s * 1e3 / max(recovery.steps, 1):.2f} ms/step)")


if __name__ == "__main__":
    main()
