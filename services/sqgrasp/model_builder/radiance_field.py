"""A voxel radiance field in torch: density and colour on a dense grid, volume-rendered.

The representation is the plainest that trains on a CPU in seconds (Plenoxels-style, without
spherical harmonics): ``density`` (R^3) and ``colour`` (3 x R^3) grids inside an axis-aligned
box, trilinearly interpolated with ``grid_sample``; rays are sampled in the box, alpha
composited over a known background colour. Everything is seeded.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray
from torch import nn

from ..core.errors import InvalidInput


@dataclass(frozen=True)
class Rays:
    """A batch of rays: ``origins`` (n, 3) [world units] and unit ``dirs`` (n, 3), float32
    tensors on one device. The two travel together everywhere (a batch is drawn, moved to a
    device and cut into chunks as one), so they are one value."""

    origins: torch.Tensor
    dirs: torch.Tensor

    @staticmethod
    def from_numpy(
        origins: NDArray[np.float64], dirs: NDArray[np.float64], device: torch.device | str = "cpu"
    ) -> Rays:
        """The rays of (n, 3) arrays, as float32 on ``device``."""
        return Rays(
            torch.as_tensor(origins, dtype=torch.float32).to(device),
            torch.as_tensor(dirs, dtype=torch.float32).to(device),
        )

    def __len__(self) -> int:
        return len(self.origins)

    def take(self, idx: torch.Tensor) -> Rays:
        """The rays at ``idx`` (an index tensor or mask)."""
        return Rays(self.origins[idx], self.dirs[idx])

    def to(self, device: torch.device | str) -> Rays:
        return Rays(self.origins.to(device), self.dirs.to(device))

    def chunks(self, size: int, device: torch.device | str) -> Iterator[Rays]:
        """Consecutive batches of at most ``size`` rays, each moved to ``device``."""
        for s in range(0, len(self), size):
            yield Rays(self.origins[s : s + size], self.dirs[s : s + size]).to(device)

    def at(self, z: torch.Tensor) -> torch.Tensor:
        """The points (n, S, 3) [world units] at distances ``z`` (n, S) along the rays."""
        return self.origins[:, None, :] + self.dirs[:, None, :] * z[..., None]

    def box(
        self, lower: torch.Tensor, upper: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:func:`ray_box` of these rays."""
        return ray_box(self.origins, self.dirs, lower, upper)


@dataclass(frozen=True)
class FieldParams:
    # Cells along the longest side of the finest level; with levels == 1 the dense field
    # (``VoxelRadianceField``) of that many voxels per axis, today's 64^3 builder.
    resolution: int = 256
    levels: int = 3  # coarse-to-fine levels of the sparse field, each twice as fine
    samples_per_ray: int = 64  # dense field only; the sparse one marches at half a voxel
    # Training rays per step and steps (over all levels). Many small batches fit better than
    # a few large ones for the same rays (test_training_budget): chair2 at 256 px, 2048 x 300
    # gave volume IoU 0.602, 1024 x 600 0.641, 512 x 1200 0.656, 1024 x 900 0.669 (1.2 times
    # the CPU time of 2048 x 300 with the slower corner gather of before). The dense box at 64^3: IoU 0.93 by 100 steps, 0.95 by 200.
    rays_per_batch: int = 1024
    iterations: int = 900
    learning_rate: float = 0.1
    tv_weight: float = 1e-4  # total variation on density: suppresses floaters
    background: float = 1.0  # background grey level in [0, 1] of the training images
    seed: int = 0
    device: str = (
        "auto"  # "auto": CUDA when torch sees a GPU, else the CPU; or "cpu", "cuda", "cuda:1"
    )

    def __post_init__(self) -> None:
        checks = [
            (8 <= self.resolution <= 256, "resolution must be in [8, 256]"),
            (1 <= self.levels <= 4, "levels must be in [1, 4]"),
            (4 <= self.samples_per_ray <= 1024, "samples_per_ray must be in [4, 1024]"),
            (1 <= self.rays_per_batch <= 1 << 20, "rays_per_batch must be in [1, 2^20]"),
            (1 <= self.iterations <= 100_000, "iterations must be in [1, 100000]"),
            (
                self.learning_rate > 0 and self.tv_weight >= 0,
                "learning_rate must be > 0, tv_weight >= 0",
            ),
            (0.0 <= self.background <= 1.0, "background must be a grey level in [0, 1]"),
        ]
        for ok, msg in checks:
            if not ok:
                raise InvalidInput(f"field parameters: {msg}, got {self}")

    @property
    def level_count(self) -> int:
        """The levels actually trained: ``levels``, fewer when the coarsest would have under
        8 cells (resolution 24: two levels, 12 and 24)."""
        return max(1, min(self.levels, int(np.log2(self.resolution / 8)) + 1))


def select_device(name: str = "auto") -> torch.device:
    """The torch device to train on: ``auto`` picks CUDA when available, else the CPU.

    Raises InvalidInput for an unknown name or a CUDA device that this machine lacks.
    """
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except RuntimeError:
        raise InvalidInput(f"unknown torch device {name!r} (use auto, cpu or cuda[:i])") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InvalidInput(f"device {name!r} asked for, but torch sees no CUDA GPU here")
    if dev.type not in ("cpu", "cuda"):
        raise InvalidInput(f"device {name!r} is not supported (use auto, cpu or cuda[:i])")
    return dev


class VoxelRadianceField(nn.Module):
    """Density and colour grids over the box [lower, upper] (world units)."""

    def __init__(
        self,
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        resolution: int,
        occupancy: NDArray[np.bool_] | None = None,
    ) -> None:
        """``occupancy`` (R, R, R) indexed [x, y, z], optional: where the object may be (the
        visual hull); the density starts empty (raw -12, optical depth ~0) outside it."""
        super().__init__()
        self.register_buffer("lower", torch.as_tensor(np.asarray(lower), dtype=torch.float32))
        self.register_buffer("upper", torch.as_tensor(np.asarray(upper), dtype=torch.float32))
        r = resolution
        # Stored as (1, C, D=z, H=y, W=x), the layout grid_sample indexes with (x, y, z).
        density = torch.full((1, 1, r, r, r), -3.0)
        # Rays are sampled only inside the clip box: the whole box, or the occupancy's
        # bounding box (one voxel wider), so the samples are not spent on known-empty space.
        clip_lower, clip_upper = (
            np.asarray(lower, dtype=np.float64),
            np.asarray(upper, dtype=np.float64),
        )
        if occupancy is not None:
            if occupancy.shape != (r, r, r):
                raise InvalidInput(f"occupancy must be {(r, r, r)}, got {occupancy.shape}")
            if not occupancy.any():
                raise InvalidInput(
                    "occupancy prior is empty: the silhouettes share no common volume "
                    "(poses inconsistent with the images?)"
                )
            inside = torch.as_tensor(np.ascontiguousarray(occupancy.transpose(2, 1, 0)))
            density[0, 0][~inside] = -12.0
            idx = np.argwhere(occupancy)
            origin, step = clip_lower, (clip_upper - clip_lower) / (r - 1)
            clip_lower = origin + step * np.maximum(idx.min(axis=0) - 1, 0)
            clip_upper = origin + step * np.minimum(idx.max(axis=0) + 1, r - 1)
        self.register_buffer("clip_lower", torch.as_tensor(clip_lower, dtype=torch.float32))
        self.register_buffer("clip_upper", torch.as_tensor(clip_upper, dtype=torch.float32))
        self.density_raw = nn.Parameter(density)
        self.colour_raw = nn.Parameter(torch.zeros((1, 3, r, r, r)))
        # A Python float: reading it from the buffers would synchronise a GPU on every query.
        self._voxel_size = float(np.max(np.asarray(upper) - np.asarray(lower))) / (r - 1)

    @property
    def voxel_size(self) -> float:
        return self._voxel_size

    def query(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density (n,) [1/unit] and colour (n, 3) in [0, 1] at (n, 3) world points."""
        g = (2.0 * (points - self.lower) / (self.upper - self.lower) - 1.0).view(1, -1, 1, 1, 3)
        raw_d = F.grid_sample(self.density_raw, g, align_corners=True, padding_mode="zeros").view(
            -1
        )
        raw_c = (
            F.grid_sample(self.colour_raw, g, align_corners=True, padding_mode="border")
            .view(3, -1)
            .T
        )
        # Scaled so that raw values of a few units give opaque voxels at any box size.
        sigma = F.softplus(raw_d) * (4.0 / self.voxel_size)
        return sigma, torch.sigmoid(raw_c)

    def render(
        self,
        rays: Rays,
        n_samples: int,
        background: float,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Composite colour (n, 3) and opacity (n,) of ``n_samples`` samples per ray, spread
        over its stretch in the clip box; ``generator`` jitters them (training)."""
        near, far, hit = rays.box(self.clip_lower, self.clip_upper)
        dev = rays.origins.device
        t = torch.linspace(0.0, 1.0, n_samples + 1, device=dev)[:-1].expand(len(rays), n_samples)
        if generator is not None:  # stratified jitter while training
            t = t + torch.rand(t.shape, generator=generator, device=dev) / n_samples
        else:
            t = t + 0.5 / n_samples
        z = near[:, None] + (far - near)[:, None] * t
        delta = ((far - near) / n_samples)[:, None].expand_as(z)
        sigma, rgb = self.query(rays.at(z).reshape(-1, 3))
        sigma = sigma.view(z.shape) * hit[:, None]
        alpha = 1.0 - torch.exp(-sigma * delta)
        trans = torch.cumprod(
            torch.cat([torch.ones_like(alpha[:, :1]), 1.0 - alpha + 1e-10], dim=1), dim=1
        )[:, :-1]
        return composite(alpha * trans, rgb.view(*z.shape, 3), background)

    def render_depth(self, rays: Rays, n_samples: int, chunk: int = 16384) -> torch.Tensor:
        """Distance along each ray (n,) where transmittance falls below 1/2; inf where it never does.

        ``rays`` on any device; the result is on the CPU.
        """
        out = []
        dev = self.lower.device
        with torch.no_grad():
            for part in rays.chunks(chunk, dev):
                near, far, hit = part.box(self.clip_lower, self.clip_upper)
                t = (torch.arange(n_samples, dtype=torch.float32, device=dev) + 0.5) / n_samples
                z = near[:, None] + (far - near)[:, None] * t
                delta = ((far - near) / n_samples)[:, None]
                sigma, _ = self.query(part.at(z).reshape(-1, 3))
                optical = torch.cumsum(sigma.view(z.shape) * delta, dim=1) * hit[:, None]
                reached = optical >= np.log(2.0)
                first = torch.argmax(reached.int(), dim=1)
                depth = torch.gather(z, 1, first[:, None])[:, 0]
                out.append(
                    torch.where(
                        reached.any(dim=1), depth, torch.full_like(depth, float("inf"))
                    ).cpu()
                )
        return torch.cat(out)

    def tv_loss(self) -> torch.Tensor:
        d = self.density_raw[0, 0]
        return (
            ((d[1:] - d[:-1]) ** 2).mean()
            + ((d[:, 1:] - d[:, :-1]) ** 2).mean()
            + ((d[:, :, 1:] - d[:, :, :-1]) ** 2).mean()
        )


def composite(
    weights: torch.Tensor, rgb: torch.Tensor, background: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Colour (n, 3) and opacity (n,) of rays from their samples' weights (n, S) and colours
    (n, S, 3), over a grey ``background``."""
    acc = weights.sum(dim=1)
    return (weights[..., None] * rgb).sum(dim=1) + (1.0 - acc)[:, None] * background, acc


def ray_box(
    origins: torch.Tensor, dirs: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Slab test: entry/exit distances (n,) and a hit mask (n,) float for rays vs the box."""
    inv = 1.0 / torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
    t0, t1 = (lower - origins) * inv, (upper - origins) * inv
    near = torch.minimum(t0, t1).amax(dim=1).clamp(min=0.0)
    far = torch.maximum(t0, t1).amin(dim=1)
    hit = (far > near).float()
    far = torch.where(far > near, far, near + 1e-3)
    return near, far, hit


def train_field(
    images: NDArray[np.uint8],
    origins: NDArray[np.float64],
    dirs: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    params: FieldParams,
    progress=None,
    occupancy: NDArray[np.bool_] | None = None,
) -> tuple[VoxelRadianceField, list[float]]:
    """Fit the field to pixels on ``params.device`` (see ``select_device``).

    ``images`` (n_px, 3) uint8 pixels with their ray origins and unit directions (n_px, 3) in
    world units; ``lower``, ``upper`` (3,) the box; ``occupancy`` an optional (R, R, R) [x, y, z]
    prior of where the object may be (see ``VoxelRadianceField``). Returns the field (on that device) and the
    loss per iteration. Seeded: the same inputs give the same field on the CPU (CUDA's
    grid_sample backward adds atomically, so GPU runs agree only to float rounding).
    """
    device = select_device(params.device)
    torch.manual_seed(params.seed)
    pick = torch.Generator().manual_seed(params.seed)  # batch indices: drawn on the CPU
    jitter = torch.Generator(device=device).manual_seed(params.seed)
    field = VoxelRadianceField(lower, upper, params.resolution, occupancy).to(device)
    opt = torch.optim.Adam(field.parameters(), lr=params.learning_rate)
    target = (torch.as_tensor(images, dtype=torch.float32) / 255.0).to(device)
    rays = Rays.from_numpy(origins, dirs, device)
    n = len(target)
    history: list[torch.Tensor] = []  # read back in one go: a float() per step would sync a GPU
    for it in range(params.iterations):
        idx = torch.randint(0, n, (min(params.rays_per_batch, n),), generator=pick).to(device)
        colour, _ = field.render(rays.take(idx), params.samples_per_ray, params.background, jitter)
        loss = F.mse_loss(colour, target[idx]) + params.tv_weight * field.tv_loss()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        history.append(loss.detach())
        if progress is not None and (it % 25 == 0 or it == params.iterations - 1):
            psnr = -10.0 * math.log10(max(float(history[-1]), 1e-10))
            progress(
                (it + 1) / params.iterations,
                f"training step {it + 1}/{params.iterations}, PSNR {psnr:.1f} dB",
            )
    losses = torch.stack(history).cpu().tolist() if history else []
    return field, losses
