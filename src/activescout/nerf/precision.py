"""The compute dtype of the NeRF's MLP, chosen for the machine it runs on.

``precision`` is ``fp32``, ``bf16`` (autocast of the MLP) or ``auto``:

* on CUDA, bf16 where the GPU supports it (tensor cores), else fp32;
* on a CPU without bf16 instructions (x86 flags ``amx_bf16`` / ``avx512_bf16``, Arm
  ``bf16``), fp32: there oneDNN emulates bf16, and the MLP's forward and backward
  run ~2.9x slower than in fp32 (2-core Xeon 2.0 GHz with AVX-512 but neither flag);
* on a CPU with them, whichever of the two a one-second benchmark of the MLP's forward
  and backward (one thread, the cpu-fast shape) finds faster; the answer is cached per
  machine in ``~/.cache/activescout/precision.json`` (``$XDG_CACHE_HOME`` respected),
  keyed by CPU model, flags and torch version, so a machine keeps its choice.

The two precisions train different models (bf16 rounds the MLP's products), so runs on
different precisions differ; a run records the resolved precision in its config (and
so in its identity), and a given precision repeats its run bit for bit.

torch is imported on use only: the config imports this module to check its field.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

PRECISIONS = ("auto", "fp32", "bf16")
#: CPU flags recorded with a run: the vector and matrix extensions the MLP can use.
RECORDED_FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "avx512_fp16",
                  "amx_tile", "amx_bf16", "amx_int8", "asimd", "sve", "bf16")
BF16_FLAGS = ("amx_bf16", "avx512_bf16", "bf16")
#: Points of the micro-benchmark's batch (a member's step evaluates ~40 000).
BENCH_POINTS = 4096
BENCH_REPEATS = 3


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        from activescout.errors import UserError

        raise UserError(f"unknown precision {precision!r}; choose one of {', '.join(PRECISIONS)}")
    return precision


def cpu_info() -> dict:
    """``{"model": ..., "flags": [...]}``: the CPU's model name and which of
    :data:`RECORDED_FLAGS` it has (Linux /proc/cpuinfo; elsewhere the platform's name
    and no flags)."""
    model, flags = "", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip().lower()
            if key in ("model name", "hardware", "cpu model") and not model:
                model = value.strip()
            elif key in ("flags", "features"):
                flags.update(value.split())
    except OSError:
        pass
    return {"model": model or platform.processor() or platform.machine() or "unknown",
            "flags": [f for f in RECORDED_FLAGS if f in flags]}


def choose(precision: str, device: str = "cpu") -> dict:
    """The resolved precision and why: ``{"precision": "fp32" | "bf16", "chosen_by":
    "setting" | "gpu" | "cpu flags" | "benchmark", ...}``, with the benchmark's ms per
    forward + backward when one decided."""
    check_precision(precision)
    if precision != "auto":
        return {"precision": precision, "chosen_by": "setting"}
    if _device_type(device) == "cuda":
        import torch

        bf16 = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        return {"precision": "bf16" if bf16 else "fp32", "chosen_by": "gpu"}
    info = cpu_info()
    if not any(f in info["flags"] for f in BF16_FLAGS):
        return {"precision": "fp32", "chosen_by": "cpu flags"}
    return {**_cached_benchmark(info), "chosen_by": "benchmark"}


def resolve(precision: str, device: str = "cpu") -> str:
    """``"fp32"`` or ``"bf16"`` for a setting and the device the NeRF trains on."""
    return choose(precision, device)["precision"]


def machine_record(precision: str, device: str = "cpu") -> dict:
    """What a run records about where it ran and the precision it took."""
    import torch

    return {**choose(precision, device), "setting": precision, "cpu": cpu_info(),
            "torch": torch.__version__, "torch_threads": torch.get_num_threads()}


def describe(record: dict) -> str:
    """One line for a run's first output."""
    cpu = record["cpu"]
    flags = " ".join(cpu["flags"]) or "none of note"
    return (f"NeRF precision {record['precision']} ({record['setting']}: chosen by "
            f"{record['chosen_by']}); CPU {cpu['model']}, flags {flags}")


def mlp_step_ms(bf16: bool, points: int = BENCH_POINTS, repeats: int = BENCH_REPEATS) -> float:
    """Best ms of one forward + backward of the cpu-fast MLP on ``points`` feature rows,
    on one thread (an episode trains each member on a thread of its own), in that
    thread's CPU time: other jobs on a shared machine stretch wall time, not this."""
    import torch

    from activescout.nerf.config import get_profile
    from activescout.nerf.field import Field

    cfg = get_profile("cpu-fast")
    generator = torch.Generator().manual_seed(0)
    field = Field([0.0, 0.0, 0.0], [64.0, 64.0, 32.0], cfg.encoding, cfg.field, generator)
    features = torch.rand(points, field.encoding.out_dim, generator=generator)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        best = float("inf")
        for _ in range(repeats + 1):  # the first warms oneDNN up
            start = time.thread_time()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                out = field.mlp(features)
            out.float().square().sum().backward()
            best = min(best, time.thread_time() - start)
    finally:
        torch.set_num_threads(threads)
    return 1e3 * best


def cache_path() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(root) / "activescout" / "precision.json"


def _cached_benchmark(info: dict) -> dict:
    import torch

    key = f"{info['model']} | {' '.join(info['flags'])} | torch {torch.__version__}"
    path = cache_path()
    try:
        cache = json.loads(path.read_text())
    except (OSError, ValueError):
        cache = {}
    if key not in cache:
        fp32_ms, bf16_ms = mlp_step_ms(False), mlp_step_ms(True)
        cache[key] = {"precision": "bf16" if bf16_ms < fp32_ms else "fp32",
                      "fp32_ms": round(fp32_ms, 2), "bf16_ms": round(bf16_ms, 2)}
        _write_atomic(path, cache)
    return dict(cache[key])


def _write_atomic(path: Path, data: dict) -> None:
    """Best effort: a cache that cannot be written is measured again next time."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False,
                                         suffix=".tmp") as tmp:
            json.dump(data, tmp, indent=2)
        os.replace(tmp.name, path)
    except OSError:
        pass


def _device_type(device: str) -> str:
    if device == "auto":
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    return str(device).split(":")[0]


__all__ = ["PRECISIONS", "check_precision", "choose", "cpu_info", "describe",
           "machine_record", "mlp_step_ms", "resolve"]
