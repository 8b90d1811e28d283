"""The growing buffer of training images and the bootstrap batches drawn from it."""

from __future__ import annotations

import numpy as np
import torch

from activescout.camera import Intrinsics, pose_to_matrix


class ImageBuffer:
    """RGB (uint8), z-depth (float32 metres, 0 = sky) and pose of every observed image, on
    the training device, with one bootstrap weight per image and member.

    Bootstrap for a growing data set is online bagging (Oza and Russell 2001): each new
    image enters each member's resample Poisson(1) times, the limit of a classic
    bootstrap resample of n images as n grows; a member samples its images in
    proportion to those counts.
    """

    def __init__(self, intrinsics: Intrinsics, members: int, device: torch.device) -> None:
        self.intrinsics = intrinsics
        self.device = device
        self.members = members
        self.pixels = intrinsics.width_px * intrinsics.height_px
        dirs = intrinsics.camera_directions().reshape(-1, 3)
        self.cam_dirs = torch.as_tensor(dirs, dtype=torch.float32, device=device)
        self.n = 0
        self._alloc(8)
        self.depth_sum_m = 0.0
        self.depth_count = 0

    def _alloc(self, capacity: int) -> None:
        def grow(old: torch.Tensor | None, shape: tuple, dtype: torch.dtype) -> torch.Tensor:
            new = torch.zeros((capacity, *shape), dtype=dtype, device=self.device)
            if old is not None:
                new[: self.n] = old[: self.n]
            return new

        prev = getattr(self, "rgb", None)
        self.rgb = grow(prev, (self.pixels, 3), torch.uint8)
        self.depth = grow(getattr(self, "depth", None), (self.pixels,), torch.float32)
        self.rot = grow(getattr(self, "rot", None), (3, 3), torch.float32)
        self.origin = grow(getattr(self, "origin", None), (3,), torch.float32)
        old_w = getattr(self, "weights", None)
        weights = torch.zeros((self.members, capacity), dtype=torch.float32)
        if old_w is not None:
            weights[:, : self.n] = old_w[:, : self.n]
        self.weights = weights
        self.capacity = capacity
        if not hasattr(self, "poses"):
            self.poses: list[np.ndarray] = []

    def append(self, rgb: np.ndarray, depth_m: np.ndarray, pose: np.ndarray,
               counts: np.ndarray) -> None:
        if self.n == self.capacity:
            self._alloc(2 * self.capacity)
        c2w = pose_to_matrix(pose)
        i = self.n
        self.rgb[i] = torch.as_tensor(rgb.reshape(-1, 3), device=self.device)
        self.depth[i] = torch.as_tensor(depth_m.reshape(-1), dtype=torch.float32,
                                        device=self.device)
        self.rot[i] = torch.as_tensor(c2w[:3, :3], dtype=torch.float32, device=self.device)
        self.origin[i] = torch.as_tensor(c2w[:3, 3], dtype=torch.float32, device=self.device)
        self.weights[:, i] = torch.as_tensor(counts, dtype=torch.float32)
        # a member must be able to draw something: give it the first image if it has none
        empty = self.weights[:, : i + 1].sum(1) == 0
        self.weights[empty, 0] = 1.0
        self.poses.append(np.asarray(pose, dtype=np.float64))
        surface = depth_m[depth_m > 0]
        self.depth_sum_m += float(surface.sum())
        self.depth_count += int(surface.size)
        self.n += 1

    @property
    def depth_scale_m(self) -> float:
        """Mean observed surface depth: the scale that makes the depth loss unit-free."""
        return self.depth_sum_m / self.depth_count if self.depth_count else 1.0

    def rays(self, image: torch.Tensor, pixel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World origins and (non-unit, z-depth) directions of the given pixels."""
        dirs = torch.einsum("nij,nj->ni", self.rot[image], self.cam_dirs[pixel])
        return self.origin[image], dirs

    def sample(self, member: int, n_rays: int, generator: torch.Generator, recent_images: int,
               recent_fraction: float) -> dict[str, torch.Tensor]:
        """A batch for one member: ``recent_fraction`` of the rays from its newest
        ``recent_images`` images, the rest from all its images (by bootstrap weight)."""
        w_all = self.weights[member, : self.n]
        w_recent = w_all.clone()
        w_recent[: max(0, self.n - recent_images)] = 0.0
        if w_recent.sum() == 0:
            w_recent = w_all
        n_recent = int(round(n_rays * recent_fraction))
        images = torch.cat([
            torch.multinomial(w_recent, n_recent, replacement=True, generator=generator),
            torch.multinomial(w_all, n_rays - n_recent, replacement=True, generator=generator),
        ]).to(self.device)
        pixels = torch.randint(self.pixels, (n_rays,), generator=generator).to(self.device)
        origins, dirs = self.rays(images, pixels)
        flat = images * self.pixels + pixels
        return {
            "origins": origins,
            "directions": dirs,
            "rgb": self.rgb.view(-1, 3)[flat].float() / 255.0,
            "depth": self.depth.view(-1)[flat],
        }

    def state_dict(self, images: bool) -> dict:
        state = {
            "n": self.n,
            "weights": self.weights[:, : self.n].clone(),
            "poses": np.stack(self.poses) if self.poses else np.zeros((0, 5)),
            "depth_sum_m": self.depth_sum_m,
            "depth_count": self.depth_count,
            "intrinsics": (self.intrinsics.width_px, self.intrinsics.height_px,
                           self.intrinsics.hfov_deg),
        }
        if images:
            state["rgb"] = self.rgb[: self.n].cpu()
            state["depth"] = self.depth[: self.n].cpu()
        return state
