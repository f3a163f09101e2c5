"""A "reconstructed" variant of a mesh that mimics what a NeRF + marching cubes pipeline returns.

The paper evaluates on meshes extracted from Instant-NGP (marching cubes of the density at
256^3, then Taubin smoothing, as the reference's scripts do). Such meshes differ from the
source model in ways that matter to grasping: a resampled, slightly rounded surface at the
grid's resolution, density noise that bumps the surface, small detached floaters, holes
where views were missing, and smoothing that thins thin parts. ``reconstruct_like_nerf``
produces those effects deterministically from a seed:

1. occupancy of the mesh on a coarse grid (surface voxels, interior filled);
2. a density field = blurred occupancy + smooth random noise + a few small floaters;
3. marching cubes of the density at 0.5;
4. a few holes punched into the surface (faces removed in small disks);
5. Taubin smoothing (no shrinkage, as in the reference's NeRF extraction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage
from skimage.measure import marching_cubes

from ..core.errors import InvalidInput


@dataclass(frozen=True)
class DegradeParams:
    """resolution: grid cells along the longest side; noise: density noise amplitude (the
    surface sits at density 0.5, so 0.15 moves it by a fraction of a voxel); floaters and
    holes: how many; hole_radius: in voxels; taubin_iterations: as the reference's README."""

    resolution: int = 96
    noise: float = 0.15
    noise_sigma: float = 1.5  # voxels: the correlation length of the density noise
    floaters: int = 6
    holes: int = 4
    # Holes: faces within 2 voxels of a centre go (openings ~4 voxels across, as NeRF
    # marching cubes leaves where views were missing). The core's SDF keeps the inside
    # through them (its winding-number fallback, core/sdf.py).
    hole_radius: float = 2.0
    taubin_iterations: int = 5

    def __post_init__(self) -> None:
        if not 16 <= self.resolution <= 512:
            raise InvalidInput(
                f"degradation resolution must be in [16, 512], got {self.resolution}"
            )
        if self.noise < 0 or self.floaters < 0 or self.holes < 0 or self.hole_radius <= 0:
            raise InvalidInput(f"degradation amounts must be >= 0, got {self}")


PAD = 4  # voxels of empty margin so marching cubes closes every surface


def occupancy_grid(
    mesh: trimesh.Trimesh, resolution: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Solid occupancy of ``mesh`` on a regular grid.

    Returns
    -------
    occ : (nx, ny, nz) bool, solid, with ``PAD`` empty voxels on every side.
    surf : (nx, ny, nz) bool, the voxels the surface passes through (a subset of ``occ``).
    origin : (3,) float, the centre of voxel (0, 0, 0) [m].
    pitch : float, voxel size [m].
    """
    pitch = float(mesh.extents.max()) / resolution
    lo = mesh.bounds[0] - PAD * pitch
    shape = np.ceil((mesh.bounds[1] + PAD * pitch - lo) / pitch).astype(int) + 1
    surf = np.zeros(shape, dtype=bool)
    solid = np.zeros(shape, dtype=bool)
    # Fill each closed part on its own: filling the union would also fill the open-looking
    # but voxel-closed gaps between touching parts (under a table top, inside a cart frame).
    # Open pieces (a scanned or soup mesh) only close up together, so they are filled as one.
    pieces = mesh.split(only_watertight=False)
    groups = [p for p in pieces if p.is_watertight]
    open_pieces = [p for p in pieces if not p.is_watertight]
    if open_pieces:
        groups.append(trimesh.util.concatenate(open_pieces))
    for part in groups:
        idx = np.round((part.voxelized(pitch).points - lo) / pitch).astype(int)
        idx = np.clip(idx, 0, shape - 1)
        i0, i1 = idx.min(axis=0), idx.max(axis=0) + 1
        local = np.zeros(i1 - i0, dtype=bool)
        local[tuple((idx - i0).T)] = True
        sl = tuple(slice(a, b) for a, b in zip(i0, i1, strict=True))
        surf[sl] |= local
        solid[sl] |= ndimage.binary_fill_holes(local)
    return solid, surf, lo, pitch


def _density(
    occ: np.ndarray, surf: np.ndarray, p: DegradeParams, rng: np.random.Generator
) -> np.ndarray:
    # Voxels the surface passes through are only partly inside: 0.75 rather than 1 keeps the
    # 0.5 level close to the true surface without erasing parts one or two voxels thin.
    dens = ndimage.gaussian_filter(np.where(surf, 0.75, occ.astype(np.float64)), sigma=0.6)
    if p.noise > 0:
        field = ndimage.gaussian_filter(rng.standard_normal(occ.shape), sigma=p.noise_sigma)
        field /= max(float(field.std()), 1e-12)
        dens += p.noise * field
    if p.floaters:
        # Floaters: small blobs in empty space near the object, as NeRF leaves in free space.
        dist = ndimage.distance_transform_edt(~occ)
        free = np.argwhere((dist > 3) & (dist < 12))
        if len(free):
            picks = free[rng.choice(len(free), size=min(p.floaters, len(free)), replace=False)]
            blobs = np.zeros(occ.shape)
            for c in picks:
                lo = np.maximum(c - 2, 0)
                blobs[lo[0] : c[0] + 2, lo[1] : c[1] + 2, lo[2] : c[2] + 2] = 1.0
            dens += ndimage.gaussian_filter(blobs, sigma=0.6) * 1.5
    dens[: PAD // 2], dens[-PAD // 2 :] = 0, 0  # keep the outer shell empty: closed surfaces
    dens[:, : PAD // 2], dens[:, -PAD // 2 :] = 0, 0
    dens[:, :, : PAD // 2], dens[:, :, -PAD // 2 :] = 0, 0
    return dens


def _punch_holes(
    mesh: trimesh.Trimesh, n: int, radius: float, rng: np.random.Generator
) -> trimesh.Trimesh:
    if n == 0 or len(mesh.faces) == 0:
        return mesh
    centres = mesh.triangles_center
    picks = rng.choice(len(centres), size=min(n, len(centres)), replace=False)
    d = np.linalg.norm(centres[:, None, :] - centres[picks][None, :, :], axis=2)
    keep = (d > radius).all(axis=1)
    out = mesh.copy()
    out.update_faces(keep)
    out.remove_unreferenced_vertices()
    return out


def reconstruct_like_nerf(
    mesh: trimesh.Trimesh, seed: int = 0, params: DegradeParams = DegradeParams()
) -> trimesh.Trimesh:
    """The NeRF-like "reconstructed" variant of ``mesh`` (same frame, metres)."""
    rng = np.random.default_rng(seed)
    occ, surf, origin, pitch = occupancy_grid(mesh, params.resolution)
    dens = _density(occ, surf, params, rng)
    verts, faces, _, _ = marching_cubes(dens, level=0.5, spacing=(pitch, pitch, pitch))
    out = trimesh.Trimesh(vertices=verts + origin, faces=faces[:, ::-1], process=True)
    out = _punch_holes(out, params.holes, params.hole_radius * pitch, rng)
    if params.taubin_iterations:
        trimesh.smoothing.filter_taubin(out, iterations=params.taubin_iterations)
    return out
