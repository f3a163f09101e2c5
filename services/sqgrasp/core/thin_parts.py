"""Superquadrics for the thin parts Marching Primitives leaves uncovered (after MP).

Why. Marching Primitives fits SQs to the *inside* of the SDF. A slat, rung, tube or sheet
thinner than about two voxels (a 1.5 cm slat of a 0.9 m chair is 1.7 voxels at 100^3; a
1.2 cm rung of a 1.9 m ladder is 0.6 voxel) has almost no inside samples, so no region is
found or its fit is rejected, and the part gets no SQ and so no grasps. Raising the
resolution finds them at several times the cost (and many more SQs).

What. Parts are recognised from the mesh surface instead, which resolves them at any
thickness:

1. Area-uniform samples of the mesh surface (seeded) that lie farther than
   ``uncovered_voxels`` from every SQ are *uncovered*.
2. They are grouped by proximity (``link_voxels``); a group lying on the face of a thick
   inside (the SDF at one voxel beyond it, along its thinnest axis, is deeper than half a
   voxel on a side) is a face Marching Primitives fitted a little short, not a thin part,
   and is left alone.
3. Each group gets one SQ fitted to its points: its principal axes (SVD), its extents
   along them, and the best of three shapes (a box, a rod with a round section along the
   longest axis, a disc with a round face across the shortest), judged by the 90th
   percentile of the points' first-order (Taubin) distances to the surface. A group the
   best shape does not explain within ``fit_voxels`` (an L of two slats, a frame, an arc of
   a rim, a curved wall) is cut in two across its longest axis, and each half is fitted
   again, up to ``max_depth`` cuts deep. Two plates at an angle are first parted by their
   normals where that makes both halves fit (a V of two boards touching at a crease,
   which no cut through space parts there). A fit's surface lying inside the SQs already
   there needs no samples, so the rest of a seat around another SQ's round patch is one
   box overlapping the patch, not dozens of pieces around its rim.

The thickness comes from the samples on both faces of a part, so it is right to a fraction
of a millimetre whatever the grid (a sheet modelled as one layer of faces gets the floor
``min_half_thickness``). Grasps are still validated on the original mesh, so an SQ that is
a little thick cannot make an invalid grasp valid; it only places candidates.
Before the new ones are fitted, each face of an input SQ that stands off the object (the
SDF outside at most of nine probes across it) is pulled in to the outermost surface sample
it holds on a face across that axis: Marching Primitives sees the SDF only at grid
points, so a face may sit up to a voxel off the surface between two grid planes without
changing its fit (a folding chair's 2 cm seat came out 3.2 cm thick: true IoU 0.74 at
grid IoU 0.98; 0.97 after). Faces inside the object (between SQs of one part) stay, and so
do faces with (almost) no samples near them facing along their axis: a face over a slope,
a curved board or a scan's staircase turned against the SQ would otherwise be pulled to
a face elsewhere.
Also before, each input SQ thinner than a voxel (smallest semi-axis,
``tighten_voxels``) is refitted the same way to the surface samples it holds, where that
fit is tight and smaller: Marching Primitives' SQs on a 4 mm board are about a voxel thick
(an A-frame sign: true IoU 0.76 -> 0.90). The input SQs keep their places in the list,
and the new ones are appended. (A floor of 2 voxels gave a slatted soup chair 121 SQs instead of
36 and lower IoU; SQs on a bucket's 1.4-voxel wall are ~0.7 voxel in semi-axis already and
bulge out where its curvature leaves their flat faces, which no refit of one SQ mends.)
(Tried and not kept: dropping input SQs less than half of whose exposed surface lies
within 0.4 voxel of the mesh, to refit Marching Primitives' loose fits of a 4 mm sign
board and a bucket's wall tightly: the bucket fell from 0.76 to 0.54 true IoU and a
slatted chair went from 36 to 247 SQs.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError, cKDTree

from .coverage import GrownUnion, surface_samples, within
from .errors import InvalidInput
from .sdf_grid import SDFGrid
from .superquadric import Superquadric, inside_outside_local

FloatArray = NDArray[np.float64]
Covered = Callable[[FloatArray], NDArray[np.bool_]]


class FitRules(NamedTuple):
    """What every box / rod / disc fit of one run is judged by: ``floor`` [m] the least half
    thickness a fit may take, ``cell_area`` [m^2] of surface per sample (the mesh's area over
    the sample count), and ``covered``, which says of SQ surface points [m, object frame]
    whether they lie in SQs already there (None: nowhere)."""

    floor: float
    cell_area: float
    covered: Covered | None = None


_BOX, _ROUND = 0.1, 1.0  # exponents of a flat (box-like) and a round section
_FIT_SAMPLES = 1500  # samples a fit is judged on (its extents use all of them)
_REVERSE_SAMPLES = 300  # SQ surface samples of the reverse distance
_SPLIT_SAMPLES = 500  # samples a candidate cut's halves are judged on
_EQUAL_MOMENTS = 1e-6  # two normal moments this close (relative) leave their plane's axes open
_FACE_BAND_VOXELS = 1.5  # samples this far inside an SQ face are near it (``_shrunk``)
_FACE_SHARE = 0.05  # ... and this share of them must face along its axis for it to move


@dataclass(frozen=True)
class ThinPartParams:
    """Settings of the thin-part pass; lengths in voxels of the SDF grid.

    ``enabled=False`` returns the SQs unchanged (Marching Primitives and the refinement only).
    """

    enabled: bool = True
    samples: int = 40_000  # surface samples (a 1.4 cm rung of 40 cm on a chair gets ~200)
    uncovered_voxels: float = 0.5  # a sample farther than this from every SQ is uncovered
    link_voxels: float = 1.5  # samples closer than this are one group
    fit_voxels: float = 0.25  # a fit must bring 90% of its samples this close
    keep_voxels: float = 1.0  # ... or this close, for a piece too small to cut again
    thick_depth_voxels: float = 0.5  # SDF depth that marks the face of a thick part
    min_points: int = 12  # smaller groups (and halves) are not fitted
    # Input SQs thinner than this (smallest semi-axis) are refitted to the samples they hold
    # when that fit is tight and smaller (0 leaves every input SQ as it is).
    tighten_voxels: float = 1.0
    # A face of an input SQ whose probes read the SDF farther outside than this is pulled
    # in to the surface samples (0 leaves the faces where Marching Primitives put them).
    shrink_voxels: float = 0.25
    max_depth: int = 10  # cuts deep per group
    max_new: int = 256  # most SQs the pass adds
    min_half_thickness: float = 0.0005  # [m] floor of a semi-axis (a one-layer sheet)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("samples", "min_points", "max_new"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInput(f"ThinPartParams.{name} must be a positive integer, got {v!r}")
        for name in (
            "uncovered_voxels",
            "link_voxels",
            "fit_voxels",
            "keep_voxels",
            "thick_depth_voxels",
            "min_half_thickness",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise InvalidInput(f"ThinPartParams.{name} must be a finite length > 0, got {v!r}")
        for name in ("tighten_voxels", "shrink_voxels"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
                raise InvalidInput(f"ThinPartParams.{name} must be a finite length >= 0, got {v!r}")
        if (
            isinstance(self.max_depth, bool)
            or not isinstance(self.max_depth, int)
            or not 0 <= self.max_depth <= 12
        ):
            raise InvalidInput(
                f"ThinPartParams.max_depth must be in [0, 12], got {self.max_depth!r}"
            )


def _groups(points: FloatArray, link: float) -> list[NDArray[np.intp]]:
    """Index arrays of the point groups, largest first: points in 26-adjacent cells of a
    ``link``-sized grid are one group (so points closer than ``link`` always are)."""
    if len(points) == 0:
        return []
    cell = np.floor((points - points.min(axis=0)) / link).astype(np.int64)
    occupied = np.zeros(tuple(cell.max(axis=0) + 1), dtype=bool)
    occupied[tuple(cell.T)] = True
    labels, n = ndimage.label(occupied, structure=np.ones((3, 3, 3), dtype=bool))
    point_label = labels[tuple(cell.T)] - 1
    order = np.argsort(point_label, kind="stable")
    bounds = np.searchsorted(point_label[order], np.arange(n + 1))
    groups = [order[bounds[i] : bounds[i + 1]] for i in range(n)]
    groups.sort(key=lambda g: (-len(g), int(g[0])))
    return groups


def _taubin_distance(local: FloatArray, eps: tuple[float, float], scale: FloatArray) -> FloatArray:
    """(n,) first-order distance [m] of canonical-frame points to the SQ surface, unsigned.

    ``G = F^(eps1/2)`` is 1-homogeneous (a norm-like gauge, 1 on the surface), so
    ``(G - 1) / |grad G|`` is the distance to first order; the gradient by forward
    differences at a step of 1e-5 of the smallest semi-axis.
    """
    e1 = eps[0]
    sc = tuple(float(v) for v in scale)

    def gauge(p: FloatArray) -> FloatArray:
        f = np.maximum(inside_outside_local(p, eps, sc), 1e-12)
        return f ** (e1 / 2.0)

    g = gauge(local)
    h = 1e-5 * float(np.min(scale))
    grad2 = np.zeros(len(local))
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        grad2 += ((gauge(local + step) - g) / h) ** 2
    return np.abs(g - 1.0) / np.maximum(np.sqrt(grad2), 1e-12)


def _shape_surface(eps: tuple[float, float], scale: FloatArray) -> FloatArray:
    """(m, 3) canonical-frame points spread by area over a box (``eps2 = _BOX``) or a
    cylinder (``eps2 = _ROUND``) of semi-axes ``scale``: the sharp solids the fitted SQs
    (eps1 = 0.1) round off within a few per cent of their smallest semi-axis. A fixed
    lattice, so the same shape always gives the same points."""
    ax, ay, az = (float(v) for v in scale)
    u = (np.arange(_REVERSE_SAMPLES) + 0.5) / _REVERSE_SAMPLES
    v = (u * 0.6180339887498949 * _REVERSE_SAMPLES) % 1.0  # golden-ratio lattice
    if eps[1] == _ROUND:
        side, cap = 2 * np.pi * ax * 2 * az, np.pi * ax**2
        f_side = side / (side + 2 * cap)
        on_side = u < f_side
        # u rescaled to [0, 1) within the side, and within the two caps
        t = np.where(on_side, u / max(f_side, 1e-12), (u - f_side) / max(1 - f_side, 1e-12))
        r = np.where(on_side, ax, ax * np.sqrt(t))  # caps: area-uniform radius
        z = np.where(on_side, az * (2 * t - 1), np.where(v < 0.5, az, -az))
        ang = 2 * np.pi * np.where(on_side, v, (2 * v) % 1.0)
        return np.column_stack([r * np.cos(ang), r * np.sin(ang), z])
    areas = np.array([ay * az, ay * az, ax * az, ax * az, ax * ay, ax * ay])
    face = np.minimum(np.searchsorted(np.cumsum(areas) / areas.sum(), u), 5)
    a, b = 2 * v - 1, 2 * ((u * 7.0) % 1.0) - 1
    out = np.zeros((len(u), 3))
    for f, (k, i, j) in enumerate(
        ((0, 1, 2), (0, 1, 2), (1, 0, 2), (1, 0, 2), (2, 0, 1), (2, 0, 1))
    ):
        m = face == f
        half = (ax, ay, az)
        out[m, k] = half[k] * (1.0 if f % 2 == 0 else -1.0)
        out[m, i] = half[i] * a[m]
        out[m, j] = half[j] * b[m]
    return out


def _frame(points: FloatArray, normals: FloatArray) -> FloatArray:
    """(3, 3) rotation whose columns are the part's axes, longest extent first.

    The axes are the eigenvectors of the normals' second moment: exact for a box (each
    pair of faces adds ``n n^T`` by its area) and for a rod (its axis has no normal
    component), and far steadier than the points' principal axes, whose tilt of a few
    milliradians would thicken a 4 mm sheet by half a millimetre over half a metre.
    """
    moments, vec = np.linalg.eigh(normals.T @ normals)
    # Two equal moments leave the axes in their plane to eigh's rounding: a sheet of one
    # layer of faces (no edge faces: both in-plane moments 0), a square slab, a square bar.
    # There the plane's axes are those of the points' smallest bounding rectangle in it (a
    # 1 m square sheet, its axes left turned, came out as the 256 pieces of ``max_new``).
    for i, j in ((0, 1), (1, 2)):
        if (
            moments[j] - moments[i]
            <= _EQUAL_MOMENTS * (moments[i] + moments[j]) + 1e-12 * moments[2]
        ):
            vec[:, [i, j]] = _rectangle_axes(points, vec[:, i], vec[:, j])
            break
    extent = np.ptp(points @ vec, axis=0)
    axes = vec[:, np.argsort(-extent, kind="stable")]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return axes


def _rectangle_axes(points: FloatArray, u: FloatArray, v: FloatArray) -> FloatArray:
    """(3, 2) the directions in the plane of unit vectors ``u``, ``v`` (orthogonal) along
    the sides of the least-area rectangle holding the (n, 3) points projected onto it (one
    side lies along an edge of their convex hull); ``u``, ``v`` when the projection has no
    area."""
    flat = np.column_stack([points @ u, points @ v])
    try:
        hull = flat[ConvexHull(flat).vertices]
    except QhullError:  # all on a line (or fewer than three distinct points)
        return np.column_stack([u, v])
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.arctan2(edges[:, 1], edges[:, 0])
    c, s = np.cos(angles), np.sin(angles)
    along = hull @ np.stack([c, s])  # (m, k): each hull point along each edge's direction
    across = hull @ np.stack([-s, c])
    area = np.ptp(along, axis=0) * np.ptp(across, axis=0)
    k = int(np.argmin(area))
    return np.column_stack([c[k] * u + s[k] * v, -s[k] * u + c[k] * v])


def _fit(
    points: FloatArray, normals: FloatArray, rules: FitRules, samples: int
) -> tuple[Superquadric, float]:
    """The best of box / rod / disc on the part's box: (SQ, error [m]).

    The error is two-sided: the larger of the points' p90 distance to the SQ surface and
    how far the SQ surface's p90 distance to the points exceeds the p90 gap between the
    samples of a covered surface (``rules.cell_area`` [m^2] of surface per sample). The second
    rules out a box whose faces merely *hold* the points: two parallel rods a metre apart
    lie on the faces of their common bounding box. Judged on at most ``samples`` points.
    Where ``rules.covered(points)`` says SQ surface points [m, object frame] lie in SQs already
    there, they need no samples: the rest of a seat around another SQ's round patch is
    one box overlapping it, not dozens of pieces around its rim.
    """
    axes = _frame(points, normals)
    local = points @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo), rules.floor)
    centre = axes @ mid
    local = local - mid
    stride = -(-len(local) // samples)
    local = local[::stride]
    # A sheet of one layer of faces (or a line) has no thickness: its box takes the floor,
    # and its points lie on the box's mid-plane, where the first-order distance is
    # meaningless (the gauge is ~0 deep inside a flat box: a 1 m square sheet read 0.3 m
    # off). They are judged on the face they lie under, so only their spread in the plane
    # counts.
    flat = 0.5 * (hi - lo) < rules.floor
    on_face = local
    if flat.any():
        on_face = local.copy()
        on_face[:, flat] = np.where(local[:, flat] >= 0.0, 1.0, -1.0) * half[flat]
    # Poisson samples: P(no sample within r) = exp(-r^2 pi / cell), so the p90 is
    # sqrt(cell ln(10) / pi) = 0.86 sqrt(cell).
    gap = 0.86 * float(np.sqrt(rules.cell_area * stride))
    tree = cKDTree(local)
    best: tuple[float, Superquadric] | None = None
    # (order of the principal axes as the SQ's x, y, z; eps1, eps2): a box; a rod whose
    # round section is across its longest axis; a disc whose round face is across its
    # shortest (the SQ's z is the axis of revolution, its x-y section is shaped by eps2).
    # Both orders are even permutations, so ``rot`` stays a rotation.
    for perm, eps in (
        ([1, 2, 0], (_BOX, _BOX)),
        ([1, 2, 0], (_BOX, _ROUND)),
        ([0, 1, 2], (_BOX, _ROUND)),
    ):
        rot = axes[:, perm]
        scale = half[perm]
        if eps[1] == _ROUND:  # a round section: both of its semi-axes the larger one
            scale = scale.copy()
            scale[:2] = scale[:2].max()
        forward = float(np.quantile(_taubin_distance(on_face[:, perm], eps, scale), 0.9))
        surface = _shape_surface(eps, scale)
        # Back to the principal frame: SQ axis j is principal axis perm[j].
        back = np.zeros_like(surface)
        back[:, perm] = surface
        if rules.covered is not None:
            free = ~rules.covered(centre + back @ axes.T)
            back = back[free] if np.count_nonzero(free) >= 10 else back
        reverse = float(np.quantile(tree.query(back)[0], 0.9))
        err = max(forward, reverse - gap)
        if best is None or err < best[0] - 1e-12:
            pose = np.eye(4)
            pose[:3, :3] = rot
            pose[:3, 3] = centre
            best = (err, Superquadric(eps, tuple(scale), pose))
    assert best is not None
    return best[1], best[0]


def _split(
    points: FloatArray, normals: FloatArray, rules: FitRules, good: float = 0.0
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices of the two halves of the points: of the cuts through the middle of the
    points' extent across the two longest principal axes, the one whose halves fit best
    (their errors weighted by their sizes). Across the longest axis alone would never part
    two boards that lean together, nor cut a T-joint where its arms meet.

    First, though, the parting of two plates at an angle by their normals: the sign of
    ``(n . e1)(n . e2)``, e1, e2 the two main axes of the normals' second moment, puts
    each face of one plate on one side (whichever way it is wound). Taken only when both
    halves then fit within ``good`` [m]: the two boards of a V meeting at a crease, which
    no cut through space parts where they touch.
    """
    _, vec = np.linalg.eigh(normals.T @ normals)
    tilt = (normals @ vec[:, 2]) * (normals @ vec[:, 1])
    a, b = np.flatnonzero(tilt <= 0), np.flatnonzero(tilt > 0)
    if min(len(a), len(b)) >= 4 and all(
        _fit(points[h], normals[h], rules, _SPLIT_SAMPLES)[1] <= good for h in (a, b)
    ):
        return a, b
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    best: tuple[float, NDArray[np.intp], NDArray[np.intp]] | None = None
    for axis in vt[:2]:  # never across the thinnest axis: that halves no extent
        t = (points - centre) @ axis
        cut = 0.5 * (t.min() + t.max())
        a, b = np.flatnonzero(t <= cut), np.flatnonzero(t > cut)
        if len(a) < 4 or len(b) < 4:
            continue
        err = (
            len(a) * _fit(points[a], normals[a], rules, _SPLIT_SAMPLES)[1]
            + len(b) * _fit(points[b], normals[b], rules, _SPLIT_SAMPLES)[1]
        )
        if best is None or err < best[0]:
            best = (err, a, b)
    if best is None:
        t = (points - centre) @ vt[0]
        order = np.argsort(t, kind="stable")
        return order[: len(order) // 2], order[len(order) // 2 :]
    return best[1], best[2]


def _on_thick_face(points: FloatArray, sdf: SDFGrid, depth: float) -> bool:
    """Whether the group lies on a face of a thick inside (see the module docstring)."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2]
    thickness = np.ptp((points - centre) @ normal)
    reach = 0.5 * thickness + sdf.spacing
    side = [sdf.sample(points + s * reach * normal) for s in (-1.0, 1.0)]
    deep = [np.mean(v < -depth) for v in side]
    return bool(max(deep) > 0.5)


def _tightened(
    sqs: list[Superquadric],
    pts: FloatArray,
    normals: FloatArray,
    vox: float,
    params: ThinPartParams,
    cell_area: float,
) -> list[Superquadric]:
    """``sqs`` with each thin one (smallest semi-axis under ``tighten_voxels``) replaced by
    the fit of the surface samples it holds, where that fit is good and smaller.

    Marching Primitives cannot make an SQ thinner than its semi-axis floor or than the
    SDF can show, so its SQs on a 4 mm board or a bucket's 9 mm wall are a voxel or more
    too thick; the samples of both faces inside such an SQ give the true thickness. The SQ
    keeps its place in the list (the segmentation stays Marching Primitives').
    """
    out = list(sqs)
    # No covered test: the refit replaces the SQ, so its whole surface is judged.
    rules = FitRules(params.min_half_thickness, cell_area)
    for i, sq in enumerate(sqs):
        if min(sq.scale) >= params.tighten_voxels * vox:
            continue
        held = within([sq], pts, params.uncovered_voxels * vox)
        if np.count_nonzero(held) < params.min_points:
            continue
        fit, err = _fit(pts[held], normals[held], rules, _FIT_SAMPLES)
        if err <= params.fit_voxels * vox and np.prod(fit.scale) < np.prod(sq.scale):
            out[i] = fit
    return out


def _face_offsets() -> FloatArray:
    """(9, 2) in-face positions (fractions of the two other semi-axes) a face is probed at."""
    g = np.array([-0.6, 0.0, 0.6])
    return np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)


def _shrunk(
    sqs: list[Superquadric],
    pts: FloatArray,
    normals: FloatArray,
    sdf: SDFGrid,
    vox: float,
    params: ThinPartParams,
) -> list[Superquadric]:
    """``sqs`` with each face that stands off the object pulled in to the surface samples.

    Marching Primitives fits SQs to SDF values at grid points only, so a face may stand
    up to a voxel off the surface between two grid planes without changing the fit: a
    folding chair's 2 cm seat came out 3.2 cm thick (true IoU 0.74 at grid IoU 0.98).
    Per SQ axis and side: if the SDF is outside (``> shrink_voxels``) at most probes of
    the face (its centre and eight points across it), the face is moved in to the
    outermost surface sample the SQ holds (within ``uncovered_voxels``) on a face across
    that axis (normal within 26 degrees of it). A
    face inside the object (between two SQs of one part) has no such probes and stays.
    Only ever shrinks, so no covered surface is given up beyond the samples' reach.
    """
    out = list(sqs)
    tol = params.uncovered_voxels * vox
    offsets = _face_offsets()
    for i, sq in enumerate(sqs):
        scale = np.asarray(sq.scale, dtype=np.float64)
        rot, centre = sq.object_from_sq[:3, :3], sq.object_from_sq[:3, 3]
        held = within([sq], pts, tol)
        if np.count_nonzero(held) < params.min_points:
            continue
        local = (pts[held] - centre) @ rot
        facing = np.abs(normals[held] @ rot) > 0.9  # (h, 3): a sample on a face across axis k
        lo, hi = -scale.copy(), scale.copy()
        for k in range(3):
            j = [a for a in range(3) if a != k]
            for side in (-1.0, 1.0):
                probe = np.zeros((len(offsets), 3))
                probe[:, j] = offsets * scale[j]
                probe[:, k] = side * scale[k]
                outside = sdf.sample(centre + probe @ rot.T) > params.shrink_voxels * vox
                if np.mean(outside) < 0.5:
                    continue
                on_face = facing[:, k]
                if np.count_nonzero(on_face) < params.min_points:
                    continue
                # Some samples near the face must face along the axis. Where none do, the
                # few facing samples the SQ holds lie elsewhere: a scan's staircase turned
                # against the SQ's axes (its normals 30 degrees off; a reconstructed chair
                # on a turned grid fell from IoU 0.85 to 0.67), or a curved board (a
                # bentwood back was cut to 1 mm). Measured: faces that moved more than a
                # voxel had a share of 0-0.11 here, the usual ones 0.1-0.25.
                near = side * local[:, k] >= scale[k] - _FACE_BAND_VOXELS * vox
                if np.count_nonzero(on_face & near) < _FACE_SHARE * np.count_nonzero(near):
                    continue
                # Samples of faces across this axis only: a rod passing through the SQ's
                # box (a folding chair's leg through its seat) is not the seat's face.
                reach = float(np.max(side * local[on_face, k]))
                if side > 0:
                    hi[k] = min(hi[k], max(reach, lo[k] + 2 * params.min_half_thickness))
                else:
                    lo[k] = max(lo[k], -max(reach, -hi[k] + 2 * params.min_half_thickness))
        if np.allclose(lo, -scale) and np.allclose(hi, scale):
            continue
        half = np.maximum(0.5 * (hi - lo), params.min_half_thickness)
        pose = sq.object_from_sq.copy()
        pose[:3, 3] = centre + rot @ (0.5 * (hi + lo))
        out[i] = Superquadric(sq.epsilon, (float(half[0]), float(half[1]), float(half[2])), pose)
    return out


def thin_part_superquadrics(
    sqs: list[Superquadric],
    mesh: trimesh.Trimesh,
    sdf: SDFGrid,
    params: ThinPartParams = ThinPartParams(),
) -> list[Superquadric]:
    """``sqs`` followed by SQs for the uncovered thin parts of ``mesh`` (see module docstring).

    Parameters
    ----------
    sqs : the SQs so far (object frame, metres), kept as they are.
    mesh : the object [m]; any soup (only its surface is sampled).
    sdf : the SDF the SQs were fitted to; sets the voxel size of every setting.
    """
    if not params.enabled:
        return list(sqs)
    vox = sdf.spacing
    pts, normals = surface_samples(mesh, params.samples, params.seed)
    cell_area = float(mesh.area) / params.samples
    if params.tighten_voxels > 0:
        sqs = _tightened(sqs, pts, normals, vox, params, cell_area)
    if params.shrink_voxels > 0:
        sqs = _shrunk(sqs, pts, normals, sdf, vox, params)
    tol = params.uncovered_voxels * vox
    held = within(sqs, pts, tol)
    miss, miss_n = pts[~held], normals[~held]
    added: list[Superquadric] = []
    stack = [
        (miss[g], miss_n[g], 0)
        for g in _groups(miss, params.link_voxels * vox)
        if len(g) >= params.min_points
        and not _on_thick_face(miss[g], sdf, params.thick_depth_voxels * vox)
    ]
    stack.reverse()  # largest group first

    covered = GrownUnion(sqs, tol).contains

    rules = FitRules(params.min_half_thickness, cell_area, covered)
    while stack and len(added) < params.max_new:
        p, n, depth = stack.pop()
        sq, err = _fit(p, n, rules, _FIT_SAMPLES)
        if (
            err <= params.fit_voxels * vox
            or depth >= params.max_depth
            or len(p) < 2 * params.min_points
        ):
            # A piece that cannot be cut further (a joint of two rods a few cm across) is
            # kept if its box is still near the surface: it covers the joint.
            if err <= params.keep_voxels * vox:
                added.append(sq)
            continue
        a, b = _split(p, n, rules, params.fit_voxels * vox)
        for half in (b, a):  # a is fitted first (stack order)
            if len(half) >= params.min_points:
                stack.append((p[half], n[half], depth + 1))
    return list(sqs) + added
