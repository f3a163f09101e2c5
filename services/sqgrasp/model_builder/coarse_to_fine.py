"""Coarse-to-fine training of the sparse field and the surface it gives.

1. Level 0: a lattice with ``resolution / 2^(levels-1)`` cells along the box's longest side;
   its active vertices are the visual hull of the silhouettes (grown by a voxel).
2. Each level trains for its share of the steps on the object's pixels (plus a 2-pixel rim),
   then hands over to the next: the vertices it found occupied (optical depth per voxel
   above ``OCCUPIED_TAU``), dilated, refined to half the spacing and kept where the finer
   hull allows. Empty space is never stored or sampled again.
3. The surface: a signed function on the final active vertices, positive inside,
   ``min(silhouette distance, depth gap)`` over the views, in world units: the silhouette
   term is the vertex's projected distance to the silhouette's edge, the depth term how far
   behind the field's depth (transmittance 1/2) it lies. Marching cubes of its zero level
   gives a surface between the vertices (sub-voxel), where a 0/1 occupancy would give
   voxel steps.

   Both terms are conservative about the pixel grid, because a minimum over many views
   turns each view's half-pixel error into an erosion of every thin part (chair2 at 0.9 m
   from 1.6 m is 7.3 mm per pixel; its slats are ~1 cm): a mask's edge is placed at the
   first pixel centre *outside* it (the object may reach up to there), and a vertex's
   depth is compared with the nearest of the four pixel centres around its projection
   (the depth at the nearest centre alone can be a surface behind the edge of a thin part,
   which freed its rim). With the true depth maps in place of the field's, this rule gives
   chair2 volume IoU 0.97 (the previous one 0.67): what remains is the field's depth.

   With the masks ``isolate`` finds in a textured scene (no masks given), the silhouette
   term is the second smallest over the views instead (``TrainingViews.silhouette_votes``):
   those masks miss a few pixels of the object in some views, and one view's miss must not
   carve a cone through a solid.

Progress reports the level, step, training loss and PSNR on the held-out views.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray
from scipy import ndimage

from ..core.errors import InvalidInput
from .camera import Intrinsics, camera_rays
from .radiance_field import FieldParams, Rays, select_device
from .sparse_field import Lattice, SparseGridField

Progress = Callable[[float, str], None]

OCCUPIED_TAU = 0.02  # optical depth across one voxel above which a vertex is kept
LEVEL_SHARE = (0.3, 0.3, 0.4)  # share of the steps per level when there are three
HELD_OUT_RAYS = 4096  # held-out pixels whose PSNR is reported
REPORT_EVERY = 25  # steps between progress reports
# The depth term frees only what lies this far in front of the field's depth: the depth of a
# field still short of opaque at its surface comes out a little deep.
DEPTH_MARGIN_VOXELS = 1.0


@dataclass(frozen=True)
class TrainingViews:
    """What the field is fitted to, at the training resolution.

    images : per view (h, w, 3) uint8. masks : per view (h, w) bool, the object's pixels.
    poses : per view world_from_camera (4, 4) [world units, OpenCV axes]. intr : the camera of
    these images. held_out : indices of views whose pixels are never trained (their PSNR is
    reported); their silhouettes still bound the hull. ground : the floor the object stands
    on, if known (``poses.ground_plane``): the height above it bounds the object like a
    silhouette does (the cone under an object seen from above is not the object).
    """

    images: list[NDArray[np.uint8]]
    masks: list[NDArray[np.bool_]]
    poses: list[NDArray[np.float64]]
    intr: Intrinsics
    held_out: tuple[int, ...] = ()
    # The floor (unit normal (3,), offset): nothing below it is the object; None: no floor.
    ground: tuple[NDArray[np.float64], float] | None = None
    # How many views' silhouettes must put a point outside before the silhouette term frees
    # it: 1 trusts every mask (given, or the plain background's); 2 for the masks that
    # ``isolate`` finds in a textured scene, which get a few pixels of some view wrong (a
    # patch of the object read as floor). With 1, each such patch carved a cone through the
    # solid: box_1 in the room came back porous (genus 174-209, 0.39 m^2 of its 1.83 m^2 of
    # faces 18 mm or more inside the true body; 3,983 of the 4,808 vertices carved deep
    # inside were freed by the silhouette of one view), Marching Primitives fitted it with
    # 272 SQs and nearly every grasp candidate collided with the model itself.
    silhouette_votes: int = 1
    silhouette_px: list[NDArray[np.float32]] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if self.silhouette_votes not in (1, 2):
            raise InvalidInput(f"silhouette_votes must be 1 or 2, got {self.silhouette_votes!r}")
        # Signed distance [px] to each silhouette's conservative edge, positive inside: a
        # mask samples the object at pixel centres, so its true edge lies between the last
        # centre inside and the first outside; the edge is put at the latter (0 there, 1 at
        # the last inside centre), so that the cones contain the object (module docstring).
        for m in self.masks:
            sd = ndimage.distance_transform_edt(m) - ndimage.distance_transform_edt(~m)
            self.silhouette_px.append(np.where(m, sd, sd + 1.0).astype(np.float32))


@dataclass
class TrainingLog:
    """Per report: step (over all levels), level, loss (training batch), held-out PSNR [dB]."""

    steps: list[int] = field(default_factory=list)
    levels: list[int] = field(default_factory=list)
    losses: list[float] = field(default_factory=list)
    psnr_held_out: list[float | None] = field(default_factory=list)  # None: no held-out view

    def as_dict(self) -> dict[str, list]:
        return {
            "step": self.steps,
            "level": self.levels,
            "loss": self.losses,
            "psnr_held_out_db": self.psnr_held_out,
        }


def _project(
    points: NDArray[np.float64], pose: NDArray[np.float64], intr: Intrinsics
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """Pixel coordinates u, v (n,) (continuous), in-image mask and distance to the camera."""
    cam = (points - pose[:3, 3]) @ pose[:3, :3]
    z = cam[:, 2]
    front = z > 1e-6
    safe = np.where(front, z, 1.0)
    u = intr.fx * cam[:, 0] / safe + intr.cx
    v = intr.fy * cam[:, 1] / safe + intr.cy
    ok = front & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    return u, v, ok, np.linalg.norm(cam, axis=1)


def silhouette_value(points: NDArray[np.float64], views: TrainingViews) -> NDArray[np.float64]:
    """(n,) min over the views that see each point of its silhouette distance [world units]
    (positive inside every silhouette), and of its height above the ground when known; -inf
    for a point no view sees: nothing shows the object there. (It was +inf, inside: in the
    textured room, whose cameras all look down at the chair, the top of the object box lies
    outside every view, and its untrained fog came back as a blob 0.47 m above the chair.)"""
    return fused_values(points, views, None, 0.0)


def fused_values(
    points: NDArray[np.float64],
    views: TrainingViews,
    depths: list[NDArray[np.float64]] | None,
    margin: float,
) -> NDArray[np.float64]:
    """(n,) ``min(silhouette distance, depth gap)`` [world units, positive inside] of (n, 3)
    points over the views (module docstring, step 3): ``depths`` per view (h, w) as
    ``field_depths`` gives them (or true ones); a point counts as free in a view when it
    lies more than ``margin`` in front of the nearest of the four depths around its pixel.
    Without ``depths``, ``silhouette_value``: one projection per view serves both terms.
    With ``views.silhouette_votes == 2`` the silhouette term is the second smallest over the
    views that see the point (the smallest where only one view sees it)."""
    n = len(points)
    two = views.silhouette_votes == 2
    sil = np.full(n, np.inf)  # the smallest silhouette term so far
    sil2 = np.full(n, np.inf)  # the second smallest (kept only with two votes)
    dep = np.full(n, np.inf)
    seen = np.zeros(n, dtype=bool)
    per_view = [None] * len(views.poses) if depths is None else depths
    for pose, sd, depth in zip(views.poses, views.silhouette_px, per_view, strict=True):
        u, v, ok, dist = _project(points, pose, views.intr)
        u, v, d = u[ok], v[ok], dist[ok]
        val = _bilinear(sd, u, v) * d / views.intr.fx
        if two:
            sil2[ok] = np.minimum(sil2[ok], np.maximum(sil[ok], val))
        sil[ok] = np.minimum(sil[ok], val)
        if depth is not None:
            near = nearest_corner_depth(depth, u, v)
            # Where the rays meet no surface (background, or a field too faint to reach 1/2)
            # the depth says nothing: the silhouette term, sub-pixel, bounds those points.
            dep[ok] = np.minimum(dep[ok], np.where(np.isfinite(near), d - near, np.inf) + margin)
        seen |= ok
    if two:
        sil = np.where(np.isfinite(sil2), sil2, sil)
    out = np.minimum(sil, dep)
    out[~seen] = -np.inf
    if views.ground is not None:
        normal, offset = views.ground
        out = np.minimum(out, points @ normal + offset)
    return out


def _corners(
    shape: tuple[int, ...], u: NDArray[np.float64], v: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Column x0 and row y0 (n,) of the upper-left of the four pixel centres around each
    continuous pixel coordinate (centres at +0.5), and the fractions (n,) towards x0 + 1 and
    y0 + 1, for an image of ``shape`` (h, w)."""
    h, w = shape[:2]
    x = np.clip(u - 0.5, 0.0, w - 1.0)
    y = np.clip(v - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(x.astype(np.int64), w - 2)
    y0 = np.minimum(y.astype(np.int64), h - 2)
    return x0, y0, x - x0, y - y0


def nearest_corner_depth(
    depth: NDArray[np.floating], u: NDArray[np.float64], v: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n,) smallest of a (h, w) depth map's values at the four pixel centres around each
    continuous pixel coordinate: a depth the surface there is not nearer than, wherever it
    lies between the centres (inf where all four see no surface)."""
    x0, y0, _, _ = _corners(depth.shape, u, v)
    top = np.minimum(depth[y0, x0], depth[y0, x0 + 1])
    return np.minimum(top, np.minimum(depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]))


def _bilinear(image: NDArray[np.float32], u: NDArray[np.float64], v: NDArray[np.float64]):
    """(n,) values of a (h, w) image at continuous pixel coordinates (pixel centres at +0.5)."""
    x0, y0, fx, fy = _corners(image.shape, u, v)
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def _hull(points: NDArray[np.float64], views: TrainingViews, voxel: float) -> NDArray[np.bool_]:
    """(n,) points within about a voxel of every silhouette's cone."""
    return silhouette_value(points, views) > -1.5 * voxel


def _upsample_axis(a: NDArray[np.bool_], axis: int) -> NDArray[np.bool_]:
    """Along ``axis``, n vertices -> 2n - 1: fine vertex 2i is coarse i, fine 2i + 1 lies
    between coarse i and i + 1 and is set when either is."""
    a = np.moveaxis(a, axis, 0)
    out = np.zeros((2 * a.shape[0] - 1, *a.shape[1:]), dtype=bool)
    out[0::2] = a
    out[1::2] = a[:-1] | a[1:]
    return np.moveaxis(out, 0, axis)


def _refine_active(coarse: SparseGridField, views: TrainingViews) -> NDArray[np.bool_]:
    """Active vertices of the next level: this level's occupied ones, dilated by a voxel,
    at half the spacing, kept where the hull at the finer spacing allows."""
    occupied = coarse.vertex_sigma() * coarse.voxel_size > OCCUPIED_TAU
    occupied = ndimage.binary_dilation(occupied, iterations=1)
    fine = coarse.lattice.refined()
    up = occupied
    for axis in range(3):
        up = _upsample_axis(up, axis)
    flat = np.flatnonzero(up.ravel())
    keep = _hull(fine.points(flat), views, fine.voxel)
    active = np.zeros(up.size, dtype=bool)
    active[flat[keep]] = True
    return active.reshape(fine.shape)


def _rays(views: TrainingViews, which: list[int]) -> tuple[NDArray, NDArray, NDArray]:
    """Pixels (n, 3) uint8 and their ray origins and directions (n, 3) of the object's
    pixels plus a 2-pixel rim, over the views ``which``."""
    px, org, dirs = [], [], []
    for i in which:
        rim = ndimage.binary_dilation(views.masks[i], iterations=2).ravel()
        o, d = camera_rays(views.intr, views.poses[i])
        px.append(views.images[i].reshape(-1, 3)[rim])
        org.append(o[rim])
        dirs.append(d[rim])
    return np.concatenate(px), np.concatenate(org), np.concatenate(dirs)


def level_steps(params: FieldParams) -> list[int]:
    """Training steps of each level (they add up to ``params.iterations``)."""
    if params.level_count == 1:
        return [params.iterations]
    share = (
        LEVEL_SHARE if params.level_count == 3 else (1.0 / params.level_count,) * params.level_count
    )
    steps = [max(1, int(round(s * params.iterations))) for s in share[:-1]]
    return [*steps, max(1, params.iterations - sum(steps))]


def train_coarse_to_fine(
    views: TrainingViews,
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    params: FieldParams,
    progress: Progress | None = None,
) -> tuple[SparseGridField, TrainingLog]:
    """Fit the sparse field over the box [lower, upper] (3,) to ``views``, level by level.

    Returns the final field (on ``params.device``) and the training log. Seeded: the same
    inputs give the same field on the CPU.
    """
    device = select_device(params.device)
    torch.manual_seed(params.seed)
    pick = torch.Generator().manual_seed(params.seed)
    jitter = torch.Generator(device=device).manual_seed(params.seed)
    train_ids = [i for i in range(len(views.images)) if i not in views.held_out]
    px, o, d = _rays(views, train_ids)
    target = (torch.as_tensor(px, dtype=torch.float32) / 255.0).to(device)
    rays = Rays.from_numpy(o, d, device)
    held = None  # (colours (m, 3) in [0, 1], their rays)
    if views.held_out:
        hpx, ho, hd = _rays(views, list(views.held_out))
        sel = torch.randperm(len(hpx), generator=torch.Generator().manual_seed(params.seed + 1))
        sel = sel[:HELD_OUT_RAYS].numpy()
        held = (
            torch.as_tensor(hpx[sel] / 255.0, dtype=torch.float32).to(device),
            Rays.from_numpy(ho[sel], hd[sel], device),
        )
    cells0 = max(8, params.resolution >> (params.level_count - 1))
    # The hull over the whole box first, to shrink the box to the hull's bounds (two
    # voxels wider): the finest level then spends its resolution on the object alone.
    box = Lattice.around(lower, upper, 2 * cells0)
    all_pts = box.points(np.arange(int(np.prod(box.shape))))
    pts = all_pts[silhouette_value(all_pts, views) > -0.5 * box.voxel]
    if len(pts) == 0:
        raise InvalidInput(
            "the silhouettes share no common volume (poses inconsistent with the images?)"
        )
    lattice = Lattice.around(
        np.maximum(pts.min(axis=0) - box.voxel, lower),
        np.minimum(pts.max(axis=0) + box.voxel, upper),
        cells0,
    )
    flat = np.arange(int(np.prod(lattice.shape)))
    active = _hull(lattice.points(flat), views, lattice.voxel).reshape(lattice.shape)
    active = ndimage.binary_dilation(active, iterations=1)
    rf = SparseGridField(lattice, active).to(device)
    log = TrainingLog()
    steps = level_steps(params)
    total, done = sum(steps), 0
    report = progress or (lambda _f, _m: None)
    for level, n_steps in enumerate(steps):
        if level > 0:
            rf = rf.cpu().refined(_refine_active(rf.cpu(), views)).to(device)
        opt = torch.optim.Adam(rf.parameters(), lr=params.learning_rate)
        step_len = 0.5 * rf.voxel_size
        cells = max(rf.lattice.shape) - 1
        for it in range(n_steps):
            idx = torch.randint(0, len(target), (min(params.rays_per_batch, len(target)),),
                                generator=pick).to(device)  # fmt: skip
            colour, _ = rf.render(rays.take(idx), step_len, params.background, jitter)
            loss = F.mse_loss(colour, target[idx]) + params.tv_weight * rf.tv_loss()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            rf.reset_empty()
            done += 1
            if it % REPORT_EVERY == 0 or it == n_steps - 1:
                psnr = None
                if held is not None:
                    with torch.no_grad():
                        c, _ = rf.render(held[1], step_len, params.background)
                        mse = float(F.mse_loss(c, held[0]))
                    psnr = -10.0 * math.log10(max(mse, 1e-10))
                log.steps.append(done)
                log.levels.append(level)
                log.losses.append(float(loss.detach()))
                log.psnr_held_out.append(psnr)
                shown = "n/a (no held-out view)" if psnr is None else f"{psnr:.1f} dB"
                report(
                    done / total,
                    f"level {level + 1}/{len(steps)} ({cells} cells, {rf.n_active} active "
                    f"vertices), step {done}/{total}, loss {log.losses[-1]:.5f}, "
                    f"held-out PSNR {shown}",
                )
    return rf, log


def field_depths(rf: SparseGridField, views: TrainingViews) -> list[NDArray[np.float64]]:
    """Per view (h, w) distance [world units] along each object pixel's ray to where the
    field's transmittance falls to 1/2; inf off the object and where it never does."""
    step = 0.5 * rf.voxel_size
    dev = rf.lower.device
    out = []
    for pose, mask in zip(views.poses, views.masks, strict=True):
        o, d = camera_rays(views.intr, pose)
        fg = mask.ravel()
        depth = np.full(len(o), np.inf)
        depth[fg] = rf.render_depth(Rays.from_numpy(o[fg], d[fg], dev), step).numpy()
        out.append(depth.reshape(mask.shape))
    return out


def surface_values(rf: SparseGridField, views: TrainingViews) -> NDArray[np.float32]:
    """(nx, ny, nz) signed values [world units] on the field's lattice, positive inside:
    ``fused_values`` of the field's own depth maps at its active vertices; inactive vertices
    get minus one voxel."""
    lat = rf.lattice
    active = rf.active_mask()
    flat = np.flatnonzero(active.ravel())
    depths = field_depths(rf, views)
    value = fused_values(lat.points(flat), views, depths, DEPTH_MARGIN_VOXELS * rf.voxel_size)
    out = np.full(active.size, -rf.voxel_size, dtype=np.float32)
    out[flat] = np.clip(value, -3 * rf.voxel_size, 3 * rf.voxel_size)
    return out.reshape(lat.shape)
