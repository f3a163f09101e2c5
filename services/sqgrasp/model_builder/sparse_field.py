"""A sparse voxel radiance field, trained coarse to fine with an occupancy grid (torch).

The dense field (``radiance_field.VoxelRadianceField``) stores every voxel of its box, so a
CPU can afford about 64^3 of them, and a 0.9 m chair's 1-3 cm legs and slats are then one
or two voxels thick. Most of the box is empty, though: this field stores density and colour
only at the *active* grid vertices (those that may hold the object) and skips every ray
sample whose cell has no active corner. Training runs at a few levels, each doubling the
resolution (e.g. 64^3 -> 128^3 -> 256^3 effective over the object's box): a level's active
set is the previous level's occupied vertices, dilated, intersected with the visual hull at
the new resolution; its values start as the previous level's, trilinearly sampled.

Layout. Vertices ``(nx, ny, nz)`` at ``lower + voxel * (i, j, k)``, flattened in C order
(z fastest). ``index`` (nx*ny*nz,) maps a vertex to its row of
``features`` (N + 1, 4) (raw density, raw colour); row 0 is the fixed *empty* row (no density)
that every inactive vertex shares. ``cell_occupied`` (nx-1)*(ny-1)*(nz-1) says which cells have an
active corner: samples elsewhere have zero density and are never queried.

Seeded like the dense field: on the CPU the same inputs give the same field bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray
from torch import nn

from ..core.errors import InvalidInput
from .radiance_field import Rays, composite

EMPTY_RAW = -12.0  # density of the empty row (softplus(-12) ~ 6e-6: optical depth ~0)


def _inverse_softplus(x: torch.Tensor) -> torch.Tensor:
    return torch.where(x > 20.0, x, torch.log(torch.expm1(x.clamp(min=1e-6))))


@dataclass(frozen=True)
class Lattice:
    """Vertex lattice of one level: ``lower`` (3,) [world units], ``voxel`` spacing,
    ``shape`` vertices per axis."""

    lower: NDArray[np.float64]
    voxel: float
    shape: tuple[int, int, int]

    @property
    def upper(self) -> NDArray[np.float64]:
        return self.lower + self.voxel * (np.asarray(self.shape) - 1)

    def points(self, flat: NDArray[np.int64]) -> NDArray[np.float64]:
        """(n, 3) world positions of flattened vertex indices (n,)."""
        ijk = np.stack(np.unravel_index(flat, self.shape), axis=1)
        return self.lower + self.voxel * ijk

    def refined(self) -> Lattice:
        """The lattice with half the spacing over the same box (2n - 1 vertices per axis)."""
        return Lattice(self.lower, self.voxel / 2, tuple(2 * s - 1 for s in self.shape))

    @staticmethod
    def around(lower: NDArray[np.float64], upper: NDArray[np.float64], cells: int) -> Lattice:
        """A lattice over [lower, upper] with ``cells`` cells along its longest side."""
        lower, upper = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
        voxel = float((upper - lower).max()) / cells
        shape = tuple(int(np.ceil((upper[d] - lower[d]) / voxel - 1e-9)) + 1 for d in range(3))
        return Lattice(lower, voxel, shape)  # type: ignore[arg-type]


class SparseGridField(nn.Module):
    """Density and colour at the active vertices of a ``Lattice`` (see the module docstring)."""

    def __init__(
        self,
        lattice: Lattice,
        active: NDArray[np.bool_],
        density: NDArray[np.float32] | None = None,
        colour: NDArray[np.float32] | None = None,
    ) -> None:
        """``active`` (nx, ny, nz) bool; ``density`` (N,) raw and ``colour`` (N, 3) raw
        initial values of the N active vertices (C order), or a uniform start."""
        super().__init__()
        if active.shape != lattice.shape:
            raise InvalidInput(f"active must be {lattice.shape}, got {active.shape}")
        n = int(active.sum())
        if n == 0:
            raise InvalidInput(
                "the occupancy grid is empty: no vertex may hold the object "
                "(poses inconsistent with the images?)"
            )
        self.lattice = lattice
        index = np.zeros(active.size, dtype=np.int64)
        index[active.ravel()] = np.arange(1, n + 1)
        self.register_buffer("index", torch.as_tensor(index))
        a = active
        cells = (
            a[:-1, :-1, :-1] | a[1:, :-1, :-1] | a[:-1, 1:, :-1] | a[:-1, :-1, 1:]
            | a[1:, 1:, :-1] | a[1:, :-1, 1:] | a[:-1, 1:, 1:] | a[1:, 1:, 1:]
        )  # fmt: skip
        self.register_buffer("cell_occupied", torch.as_tensor(cells.ravel()))
        idx = np.argwhere(cells)
        # Rays are clipped to the bounding box of the occupied cells.
        self.register_buffer(
            "clip_lower",
            torch.as_tensor(lattice.lower + lattice.voxel * idx.min(axis=0), dtype=torch.float32),
        )
        self.register_buffer(
            "clip_upper",
            torch.as_tensor(
                lattice.lower + lattice.voxel * (idx.max(axis=0) + 1), dtype=torch.float32
            ),
        )
        self.register_buffer("lower", torch.as_tensor(lattice.lower, dtype=torch.float32))
        d0 = np.full(n, -3.0, np.float32) if density is None else density.astype(np.float32)
        c0 = np.zeros((n, 3), np.float32) if colour is None else colour.astype(np.float32)
        # Row 0 is the empty row: ``reset_empty`` puts it back after each optimiser step.
        rows = np.concatenate([np.column_stack([d0, c0]), [[EMPTY_RAW, 0.0, 0.0, 0.0]]])
        self.features = nn.Parameter(torch.as_tensor(np.roll(rows, 1, axis=0), dtype=torch.float32))
        self._shape = lattice.shape
        self._voxel = float(lattice.voxel)
        # Neighbour pairs of active vertices along each axis, for the total-variation term.
        flat = np.flatnonzero(active.ravel())
        pairs = []
        strides = (lattice.shape[1] * lattice.shape[2], lattice.shape[2], 1)
        ijk = np.stack(np.unravel_index(flat, lattice.shape), axis=1)
        for d in range(3):
            ok = ijk[:, d] < lattice.shape[d] - 1
            nb = index[flat[ok] + strides[d]]
            both = nb > 0
            pairs.append(np.stack([index[flat[ok]][both], nb[both]], axis=1))
        self.register_buffer("tv_pairs", torch.as_tensor(np.concatenate(pairs)))

    @property
    def voxel_size(self) -> float:
        return self._voxel

    @property
    def n_active(self) -> int:
        return int(self.features.shape[0]) - 1

    def reset_empty(self) -> None:
        """Put the empty row back to no density (the optimiser moves it with the rest)."""
        with torch.no_grad():
            self.features[0] = torch.tensor([EMPTY_RAW, 0.0, 0.0, 0.0])

    def _cells(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Lower-corner vertex (n, 3) long and fraction (n, 3) of (n, 3) points in the box."""
        nx, ny, nz = self._shape
        c = (points - self.lower) / self._voxel
        hi = torch.tensor([nx - 2, ny - 2, nz - 2], device=points.device)
        i0 = torch.minimum(c.floor().long().clamp(min=0), hi)
        return i0, (c - i0).clamp(0.0, 1.0)

    def occupied(self, points: torch.Tensor) -> torch.Tensor:
        """(n,) bool: the point lies in a cell with an active corner (and inside the box)."""
        nx, ny, nz = self._shape
        c = (points - self.lower) / self._voxel
        inside = ((c >= 0) & (c <= torch.tensor([nx - 1, ny - 1, nz - 1], device=c.device))).all(1)
        i0, _ = self._cells(points)
        flat = (i0[:, 0] * (ny - 1) + i0[:, 1]) * (nz - 1) + i0[:, 2]
        return inside & self.cell_occupied.index_select(0, flat)

    def query(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density (n,) [1/unit] and colour (n, 3) in [0, 1] at (n, 3) points, trilinear."""
        _, ny, nz = self._shape
        i0, f = self._cells(points)
        corner = torch.tensor(
            [[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], device=points.device
        )  # (8, 3)
        # Flat vertex index of each point's eight corners (n, 8).
        base = (i0[:, 0] * ny + i0[:, 1]) * nz + i0[:, 2]
        flat = base[:, None] + (corner[:, 0] * ny + corner[:, 1]) * nz + corner[:, 2]
        rows = self.index.index_select(0, flat.reshape(-1))  # (n * 8,)
        w = torch.where(corner[None].bool(), f[:, None, :], 1.0 - f[:, None, :]).prod(dim=2)
        # One gather of all eight corners' rows (n, 8, 4): density raw, colour raw (3).
        # index_select, not features[rows]: on the CPU its backward (index_add_) is about
        # twice as fast as advanced indexing's (index_put_ with accumulation).
        corners = self.features.index_select(0, rows).view(len(points), 8, 4)
        raw = (corners * w[..., None]).sum(dim=1)
        sigma = F.softplus(raw[:, 0]) * (4.0 / self._voxel)
        return sigma, torch.sigmoid(raw[:, 1:])

    def _samples(
        self, rays: Rays, step: float, jitter: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample distances (n, S), their in-range mask (n, S) and the points (n, S, 3)."""
        near, far, hit = rays.box(self.clip_lower, self.clip_upper)
        longest = float((far - near).max()) if len(near) else 0.0
        n_s = max(1, int(math.ceil(longest / step)))
        k = torch.arange(n_s, device=rays.origins.device, dtype=torch.float32)
        off = 0.5 if jitter is None else jitter[:, None]
        z = near[:, None] + step * (k[None, :] + off)
        valid = (z < far[:, None]) & (hit[:, None] > 0)
        return z, valid, rays.at(z)

    def render(
        self, rays: Rays, step: float, background: float, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Composite colour (n, 3) and opacity (n,) of rays marched at ``step`` [units];
        ``generator`` jitters the samples (training)."""
        dev = rays.origins.device
        jitter = None
        if generator is not None:
            jitter = torch.rand(len(rays), generator=generator, device=dev)
        z, valid, pts = self._samples(rays, step, jitter)
        flat_pts = pts.reshape(-1, 3)
        keep = valid.reshape(-1).clone()
        keep[keep.clone()] = self.occupied(flat_pts[keep])
        sigma = torch.zeros(keep.shape, device=dev)
        rgb = torch.zeros((len(keep), 3), device=dev)
        if keep.any():
            s, c = self.query(flat_pts[keep])
            sigma = sigma.masked_scatter(keep, s)
            rgb = rgb.masked_scatter(keep[:, None].expand(-1, 3), c)
        tau = sigma.view(z.shape) * step
        # Transmittance before each sample: exp of minus the optical depth in front of it.
        before = torch.exp(-(torch.cumsum(tau, dim=1) - tau))
        return composite(before * (1.0 - torch.exp(-tau)), rgb.view(*z.shape, 3), background)

    def render_depth(self, rays: Rays, step: float, chunk: int = 8192) -> torch.Tensor:
        """Distance along each ray (n,) where transmittance falls below 1/2; inf where it never
        does. ``rays`` on any device; the result is on the CPU."""
        out = []
        dev = self.lower.device
        with torch.no_grad():
            for part in rays.chunks(chunk, dev):
                z, valid, pts = self._samples(part, step, None)
                flat = pts.reshape(-1, 3)
                keep = valid.reshape(-1).clone()
                keep[keep.clone()] = self.occupied(flat[keep])
                sigma = torch.zeros(keep.shape, device=dev)
                if keep.any():
                    sigma[keep] = self.query(flat[keep])[0]
                optical = torch.cumsum(sigma.view(z.shape) * step, dim=1)
                reached = optical >= math.log(2.0)
                first = torch.argmax(reached.int(), dim=1)
                depth = torch.gather(z, 1, first[:, None])[:, 0]
                inf = torch.full_like(depth, float("inf"))
                out.append(torch.where(reached.any(dim=1), depth, inf).cpu())
        return torch.cat(out) if out else torch.zeros(0)

    def tv_loss(self) -> torch.Tensor:
        """Mean squared difference of raw density between neighbouring active vertices."""
        if len(self.tv_pairs) == 0:
            return self.features.sum() * 0.0
        d = self.features[:, 0]
        return ((d[self.tv_pairs[:, 0]] - d[self.tv_pairs[:, 1]]) ** 2).mean()

    def active_mask(self) -> NDArray[np.bool_]:
        """(nx, ny, nz) bool: the active vertices."""
        return (self.index > 0).cpu().numpy().reshape(self._shape)

    def vertex_sigma(self) -> NDArray[np.float32]:
        """(nx, ny, nz) density [1/unit] at every vertex (0 at inactive ones)."""
        out = np.zeros(int(np.prod(self._shape)), np.float32)
        with torch.no_grad():
            s = F.softplus(self.features[1:, 0]) * (4.0 / self._voxel)
        out[(self.index > 0).cpu().numpy()] = s.cpu().numpy()
        return out.reshape(self._shape)

    def refined(self, active: NDArray[np.bool_]) -> SparseGridField:
        """A field on ``self.lattice.refined()`` with ``active`` (its shape) vertices, each
        starting at this field's density and colour there (density rescaled to keep the
        same optical depth per unit length)."""
        fine = self.lattice.refined()
        flat = np.flatnonzero(active.ravel())
        pts = torch.as_tensor(fine.points(flat), dtype=torch.float32, device=self.lower.device)
        with torch.no_grad():
            sig, col = [], []
            for s in range(0, len(pts), 65536):
                a, b = self.query(pts[s : s + 65536])
                sig.append(a)
                col.append(b)
            sigma = torch.cat(sig) if sig else torch.zeros(0)
            rgb = torch.cat(col) if col else torch.zeros((0, 3))
            raw_d = _inverse_softplus(sigma * fine.voxel / 4.0).clamp(min=EMPTY_RAW)
            raw_c = torch.logit(rgb.clamp(1e-4, 1 - 1e-4))
        return SparseGridField(fine, active, raw_d.cpu().numpy(), raw_c.cpu().numpy())
