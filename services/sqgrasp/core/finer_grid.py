"""A finer grid for the objects the default one cannot resolve (after the thin-part pass).

Why. Marching Primitives and the thin-part pass together fit slats, rods and sheets of any
thickness on the default grid, but not a *curved* wall about a voxel thick: a bucket's or a
pail's 6-12 mm wall at 100^3 over 0.6 m is 1-2 voxels, so its SQs are tiles a fraction of a
voxel off the wall where it curves, and where the wall is a voxel thick a fraction of a
voxel is a tenth of the volume (own grid IoU 0.78-0.82 on the shape set's buckets and pail,
every part covered). Refitting the tiles to surface samples did not mend it (their ends
straddle the steps between a bucket's rings); a finer SDF does (a bucket 0.79 -> 0.91 at
160^3).

What. When the SQs fitted on the caller's grid reach an own grid IoU below ``below`` and
the object is thin all over (at least ``thin_fraction`` of the grid points inside it lie
within a voxel of its surface: 0.92-1.0 on the buckets and the pail, 0.52-0.85 on the
evaluation's reconstructed chairs, carts and tables, whose low IoU is a loose fit of noise,
which a finer grid only fits more closely at a higher cost), the whole fit is run again on
grids ``factors`` times finer (one after the other, only while the best so far is still
below), and the SQ set that scores better on the finest grid made is kept. Objects the
default grid resolves (every chair of the shape set) never pay for it; the others take a
few times longer and more SQs. The caller's SDF stays the object's SDF (the stored
artifact, the IoU reported against it); the finer ones are only used here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from .constants import MAX_RESOLUTION
from .errors import InvalidInput
from .metrics import volume_iou
from .sdf import compute_sdf
from .sdf_grid import SDFGrid
from .superquadric import Superquadric

log = logging.getLogger(__name__)

Fit = Callable[[SDFGrid], list[Superquadric]]


@dataclass(frozen=True)
class FinerGridParams:
    """``below``: the own grid IoU under which a finer grid is tried (0: never);
    ``factors``: the finer grids' resolutions as multiples of the caller's, tried in turn;
    ``max_resolution``: none is finer than this (samples per axis); ``thin_fraction``: only
    an object at least this fraction of whose inside grid points lie within a voxel of its
    surface is fitted again."""

    below: float = 0.9
    factors: tuple[float, ...] = (2.0, 2.56)
    max_resolution: int = 256
    thin_fraction: float = 0.9

    def __post_init__(self) -> None:
        if not (isinstance(self.below, int | float) and 0.0 <= self.below <= 1.0):
            raise InvalidInput(f"FinerGridParams.below must be in [0, 1], got {self.below!r}")
        if not (isinstance(self.thin_fraction, int | float) and 0 <= self.thin_fraction <= 1):
            raise InvalidInput(
                f"FinerGridParams.thin_fraction must be in [0, 1], got {self.thin_fraction!r}"
            )
        if not all(isinstance(f, int | float) and f > 1.0 for f in self.factors):
            raise InvalidInput(f"FinerGridParams.factors must all be > 1, got {self.factors!r}")
        if not (
            isinstance(self.max_resolution, int) and 8 <= self.max_resolution <= MAX_RESOLUTION
        ):
            raise InvalidInput(
                f"FinerGridParams.max_resolution must be an integer in [8, {MAX_RESOLUTION}], "
                f"got {self.max_resolution!r}"
            )


def thin_fraction(sdf: SDFGrid) -> float:
    """The fraction of the grid points inside the object (SDF <= 0) within a voxel of its
    surface (SDF > -spacing); 0 for an empty inside."""
    values = np.asarray(sdf.values)
    inside = values <= 0.0
    n = int(np.count_nonzero(inside))
    return float(np.count_nonzero(values[inside] > -sdf.spacing)) / n if n else 0.0


def finer_fit(
    sqs: list[Superquadric],
    sdf: SDFGrid,
    mesh: trimesh.Trimesh,
    fit: Fit,
    params: FinerGridParams = FinerGridParams(),
) -> list[Superquadric]:
    """``sqs`` (fitted on ``sdf``), or a fit on a finer grid where that is better.

    Parameters
    ----------
    sqs : SQs fitted on ``sdf`` [m, object frame].
    sdf : the object's SDF at the caller's resolution.
    mesh : the object [m] (the finer SDFs are computed from it).
    fit : the whole fit (Marching Primitives, refinement, thin parts) on a given SDF.
    """
    if volume_iou(sqs, sdf) >= params.below or thin_fraction(sdf) < params.thin_fraction:
        return sqs
    n = last = sdf.shape[0]
    best = sqs
    for factor in params.factors:
        resolution = min(int(round(n * factor)), params.max_resolution)
        if resolution <= last:
            break
        fine = compute_sdf(mesh, resolution=resolution, sign_hint=sdf)
        candidate = fit(fine)
        # Both judged on the finer grid: it sees the wall the coarse one cannot.
        new, old = volume_iou(candidate, fine), volume_iou(best, fine)
        log.info(
            "finer grid %d^3: IoU there %.3f with %d SQs (was %.3f with %d)",
            resolution, new, len(candidate), old, len(best),
        )  # fmt: skip
        if new > old:
            best = candidate
        last = resolution
        if volume_iou(best, sdf) >= params.below:
            break
    return best
