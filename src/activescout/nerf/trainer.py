"""One optimiser over all members; a training step draws a bootstrap batch per member."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

import torch
from torch import nn

from activescout.nerf import losses
from activescout.nerf.buffer import ImageBuffer
from activescout.nerf.config import NerfConfig
from activescout.nerf.field import Field
from activescout.nerf.occupancy import OccupancyGrid
from activescout.nerf.optim import LazyAdam, TableAdam
from activescout.nerf.renderer import composite
from activescout.nerf.rowgrad import RowGrad
from activescout.nerf.sampler import ray_box, training_intervals


class NonFiniteLossError(RuntimeError):
    """A training step produced NaN or infinity; the step was not applied."""


def grads_finite(params: Iterable[torch.Tensor], row_grads: Iterable[RowGrad] = ()) -> bool:
    """Whether every gradient is finite: one sum per gradient, since a NaN or infinity
    anywhere makes its sum non-finite (a norm, or ``clip_grad_norm_``, also rescales
    every gradient: three passes over the tables instead of one); of a table's
    ``RowGrad``, what it says of the gradients it added up (not a table-sized sum)."""
    sums = [p.grad.sum() for p in params if p.grad is not None]
    dense = bool(torch.isfinite(torch.stack(sums).sum())) if sums else True
    return dense and all(row_grad.finite() for row_grad in row_grads)


class MemberThreads:
    """Runs one call per ensemble member, each on its own CPU thread when torch has threads
    to spare (members share no parameters, so their passes are independent): on this
    2-core machine two single-threaded passes at once beat one pass on two threads, whose
    small kernels spend their time in OpenMP barriers. Every random draw is made before,
    in member order, so on two threads (one each) a run is bit for bit the one-thread run:
    kernels whose rounding follows their thread count (oneDNN's bf16 weight gradient
    splits the batch dimension by thread) then run on one thread either way
    (tests/test_nerf_scout.py runs an episode on one thread and on two; so did a full
    philly_cc episode). On more threads each member gets its share, and results depend on
    the count.
    ``ACTIVESCOUT_MEMBER_THREADS=0`` (or ``enabled = False``) runs them one after the
    other on all the threads."""

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.enabled = os.environ.get("ACTIVESCOUT_MEMBER_THREADS", "1") != "0"
        self._pool: ThreadPoolExecutor | None = None
        self._shape: tuple[int, int] = (0, 0)

    def map(self, fn: Callable, items: Iterable[tuple], **kwargs) -> list:
        items = list(items)
        workers = min(len(items), torch.get_num_threads())
        if workers <= 1 or not self.enabled or self.device.type != "cpu":
            return [fn(*item, **kwargs) for item in items]
        pool = self._pool_for(workers, max(1, torch.get_num_threads() // workers))
        grad = torch.is_grad_enabled()  # thread-local: the workers take the caller's
        futures = [pool.submit(_with_grad_mode, grad, fn, item, kwargs) for item in items]
        return [f.result() for f in futures]

    def _pool_for(self, workers: int, threads_each: int) -> ThreadPoolExecutor:
        if self._pool is None or self._shape != (workers, threads_each):
            if self._pool is not None:
                self._pool.shutdown()
            # intra-op threads are per calling thread: each worker sets its own
            self._pool = ThreadPoolExecutor(workers, thread_name_prefix="nerf-member",
                                            initializer=torch.set_num_threads,
                                            initargs=(threads_each,))
            self._shape = (workers, threads_each)
        return self._pool


def _with_grad_mode(enabled: bool, fn: Callable, item: tuple, kwargs: dict):
    with torch.set_grad_enabled(enabled):
        return fn(*item, **kwargs)


class Trainer:
    def __init__(self, fields: nn.ModuleList, occupancy: OccupancyGrid, config: NerfConfig,
                 generator: torch.Generator, device: torch.device) -> None:
        self.fields = fields
        self.occupancy = occupancy
        self.cfg = config
        self.generator = generator
        self.device = device
        tc = config.trainer
        tables = [p for f in fields for p in f.encoding.parameters()]
        others = [p for f in fields for n, p in f.named_parameters()
                  if not n.startswith("encoding.")]
        groups = [{"params": tables, "lr": tc.lr}, {"params": others, "lr": tc.lr_mlp}]
        # the tables' gradients go into buffers the optimiser reads (rowgrad.py)
        row_grads = {p: g for f in fields for p, g in f.encoding.use_row_grads().items()}
        self.members = MemberThreads(device)
        if tc.lazy_tables:
            self.optimizer: torch.optim.Optimizer = LazyAdam(
                groups, betas=tc.betas, eps=tc.eps, row_grads=row_grads,
                map_fn=self.members.map)
        else:
            fused = tc.fused_adam and device.type in ("cpu", "cuda")
            self.optimizer = TableAdam(groups, betas=tc.betas, eps=tc.eps, fused=fused,
                                       row_grads=row_grads, map_fn=self.members.map)
        self.step_count = 0
        self.rgb_ema: float | None = None
        self.depth_ema: float | None = None

    def depth_weight(self) -> float:
        fixed = self.cfg.trainer.depth_weight
        if fixed is not None:
            return float(fixed)
        if not self.rgb_ema or not self.depth_ema:
            return 1.0
        return float(min(max(self.rgb_ema / self.depth_ema, 0.01), 100.0))

    def step(self, buffer: ImageBuffer) -> dict[str, float]:
        self.optimizer.zero_grad(set_to_none=True)
        lam = self.depth_weight()
        # every random draw first, in member order: the run then does not depend on how
        # (or whether in parallel) the members' passes are scheduled
        batches = [self._draw(k, buffer) for k in range(len(self.fields))]
        results = self.members.map(self._member_pass, zip(self.fields, batches, strict=True),
                                   depth_weight=lam)
        total = torch.zeros((), device=self.device)
        parts = {"rgb": 0.0, "depth": 0.0, "opacity": 0.0, "free_space": 0.0}
        for loss, terms, _ in results:
            total = total + loss
            for key, value in terms.items():
                parts[key] += value / len(self.fields)
        samples = sum(len(b["t_s"]) * b["t_s"].shape[1] for b in batches)
        loss = float(total)
        if not math.isfinite(loss):
            self.optimizer.zero_grad(set_to_none=True)
            raise NonFiniteLossError(
                f"training step {self.step_count + 1} gave a non-finite loss ({parts}); the "
                f"step was not applied and the model is as it was after step "
                f"{self.step_count}. Check the images and lower the learning rate"
            )
        if not all(finite for *_, finite in results):
            self.optimizer.zero_grad(set_to_none=True)
            raise NonFiniteLossError(
                f"training step {self.step_count + 1} gave non-finite gradients; the step "
                f"was not applied and the model is as it was after step {self.step_count}"
            )
        self.optimizer.step()
        self.step_count += 1
        beta = 0.98
        self.rgb_ema = parts["rgb"] if self.rgb_ema is None else (
            beta * self.rgb_ema + (1 - beta) * parts["rgb"])
        self.depth_ema = parts["depth"] if self.depth_ema is None else (
            beta * self.depth_ema + (1 - beta) * parts["depth"])
        if self.step_count % self.cfg.sampler.occ_update_every == 0:
            self.update_occupancy()
        return {"loss": loss, **parts, "samples": samples, "depth_weight": lam}

    def _draw(self, member: int, buffer: ImageBuffer) -> dict:
        """One member's batch of rays and the strata along them (all the step's
        randomness)."""
        tc, sc = self.cfg.trainer, self.cfg.sampler
        batch = buffer.sample(member, tc.rays_per_batch, self.generator, tc.recent_images,
                              tc.recent_fraction)
        if not bool(torch.isfinite(batch["depth"]).all()):
            raise NonFiniteLossError(
                f"training step {self.step_count + 1}: the image buffer holds NaN or "
                f"infinite depth; the step was not applied and the model is as it was "
                f"after step {self.step_count}")
        batch["dir_norm"] = batch["directions"].norm(dim=-1)
        _, t_far = ray_box(batch["origins"], batch["directions"], self.occupancy.lo,
                           self.occupancy.hi)
        batch["t_lo"], batch["t_hi"], batch["t_s"] = training_intervals(
            batch["depth"], batch["dir_norm"], t_far, sc, self.generator)
        batch["depth_scale_m"] = buffer.depth_scale_m
        batch["free_points"] = self.occupancy.free_points(
            tc.free_space_points if tc.free_space_weight > 0 else 0, self.generator)
        return batch

    def _member_pass(self, field: nn.Module, batch: dict, depth_weight: float
                     ) -> tuple[torch.Tensor, dict[str, float], bool]:
        """Forward and (if its loss is finite) backward of one member on its batch: its
        loss, the loss terms and whether its gradients are finite. Members share no
        parameters, so passes can run at once."""
        tc = self.cfg.trainer
        o, d, t_s = batch["origins"], batch["directions"], batch["t_s"]
        points = o[:, None] + t_s[..., None] * d[:, None]
        free = batch["free_points"]
        # one field evaluation for the rays' samples and the free-space points
        sigma_all, rgb = field(torch.cat([points.reshape(-1, 3), free]))
        sigma, sigma_free = sigma_all[:t_s.numel()], sigma_all[t_s.numel():]
        rgb = rgb[:t_s.numel()]
        # the sky colour learns from sky pixels only: a surface ray's leftover
        # transmittance would otherwise pull it towards the ground's colours
        background = field.background_rgb()
        background = torch.where((batch["depth"] <= 0)[:, None], background,
                                 background.detach())
        out = composite(sigma.view(t_s.shape), rgb.view(*t_s.shape, 3), batch["t_lo"],
                        batch["t_hi"], t_s, batch["dir_norm"], background,
                        with_variance=False)
        terms = {
            "rgb": losses.rgb_l1(out["rgb"], batch["rgb"]),
            "depth": losses.depth_l1(out["depth"], batch["depth"], batch["depth_scale_m"]),
            "opacity": losses.opacity_l1(out["opacity"], batch["depth"]),
            "free_space": losses.free_space(sigma_free, self.cfg.sampler.occ_threshold),
        }
        loss = (terms["rgb"] + depth_weight * terms["depth"]
                + tc.opacity_weight * terms["opacity"]
                + tc.free_space_weight * terms["free_space"])
        finite = bool(torch.isfinite(loss))
        if finite:
            loss.backward()
            finite = grads_finite(field.parameters(), field.encoding.row_grads.values())
        return loss.detach(), {key: float(term.detach()) for key, term in terms.items()}, finite

    @torch.no_grad()
    def update_occupancy(self) -> None:
        self.occupancy.update(self.max_density, self.cfg.sampler.occ_update_cells,
                              self.generator)

    @torch.no_grad()
    def max_density(self, points: torch.Tensor) -> torch.Tensor:
        """Density of the densest member: a cell is empty only if every member agrees."""
        return torch.stack(self.members.map(Field.density, ((f, points) for f in self.fields))
                           ).amax(0)

    def train(self, buffer: ImageBuffer, steps: int) -> dict[str, float]:
        start = time.perf_counter()
        last: dict[str, float] = {}
        rays = samples = 0
        for _ in range(steps):
            last = self.step(buffer)
            rays += self.cfg.trainer.rays_per_batch * len(self.fields)
            samples += int(last["samples"])
        seconds = time.perf_counter() - start
        return {
            "loss": last.get("loss", float("nan")),
            "rgb_l1": last.get("rgb", float("nan")),
            "depth_l1": last.get("depth", float("nan")),
            "opacity_l1": last.get("opacity", float("nan")),
            "free_space": last.get("free_space", float("nan")),
            "depth_weight": last.get("depth_weight", float("nan")),
            "steps": steps,
            "seconds": seconds,
            "rays_per_s": rays / seconds if seconds > 0 else 0.0,
            "samples_per_s": samples / seconds if seconds > 0 else 0.0,
        }
