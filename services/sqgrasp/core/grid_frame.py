"""The frame the SDF grid is laid in for the fit: the object's own box axes when it is turned.

Why. Marching Primitives fits SQs on an axis-aligned grid. A board or slab turned against
the grid's axes is a staircase of voxels there, and the fit tiles it: a 0.6 x 0.6 x 0.012 m
slab turned 30 degrees in its plane came out as 53 SQs (5 upright), two tables turned four
ways as 7-60 SQs (11 and 7 upright), and the 19 fresh set objects of seed 201 turned at
random as 1,688 SQs against 1,198 upright (true IoU mean 0.946; 0.964 with this module).
Scans and CAD files give man-made objects in any frame (a room scan's yaw, a tilted
export).

What. Most of a man-made object's surface faces along three orthogonal directions (its box
axes: seats, boards, legs, sides). :func:`grid_frame` finds them from the
area-weighted face normals (a "Manhattan frame"): from several starts, each normal is
assigned to its nearest axis (either sign) and the rotation that best aligns the
normals near their axes is solved in closed form (orthogonal Procrustes, SVD), with the
inlier cone narrowing from 20 to 5 degrees. A frame scores :func:`alignment` (the mean
fourth power of the normals' components along its axes, 1 when all lie on axes). The
object's own frame is kept unless another closes at least ``min_gain`` of the gap its own
leaves to 1: a slab turned in its plane scores 1 on its faces in both frames and differs
only on its edges, a few per cent of its area, yet there its own frame leaves the whole
gap. An upright object's frame, and a round one's, which no frame aligns better, stay
exactly as given, so their fits do not change. The grid frame differs from the object
frame by a rotation about the centre of the mesh's bounds; SQs fitted there are turned
back (``pipeline.decompose_sdf``). A frame scoring ``sure`` or more is a clean box-like
mesh and is fitted alone (upright, the shape set's slatted chairs, tables, boxes, shelves
and ladders score 0.955-1.0). Below it the fit on the object's own grid is run too, as a
check: scans (the evaluation's reconstructions score 0.72-0.92), round or slanted parts
(the set's carts and tube racks 0.94-0.95, folding chairs 0.88, buckets 0.80).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .errors import InvalidInput

FloatArray = NDArray[np.float64]

_MAX_FACES = 4_000  # faces the frame is estimated from (drawn by area, seeded)
_CONES_DEG = (20.0, 12.0, 8.0, 5.0)  # inlier cones of the successive Procrustes rounds
_ROUNDS_PER_CONE = 4
_MIN_GAIN = 0.002  # a turned frame must score this much more (sampling noise: ~3e-4)


@dataclass(frozen=True)
class GridFrameParams:
    """``min_gain``: the least share (0..1] of the gap between the object frame's alignment
    score and 1 that a turned frame must close for the grid to be turned to it (above 1:
    never turned); ``sure``: the score at or above which the turned frame is fitted alone,
    without the fit on the object's own grid to check it against (above 1: always
    checked); ``seed`` of the face draw."""

    min_gain: float = 0.1
    sure: float = 0.95
    seed: int = 0

    def __post_init__(self) -> None:
        g = self.min_gain
        if not (isinstance(g, int | float) and np.isfinite(g) and g > 0):
            raise InvalidInput(f"GridFrameParams.min_gain must be a finite number > 0, got {g!r}")
        u = self.sure
        if not (isinstance(u, int | float) and np.isfinite(u) and u > 0):
            raise InvalidInput(f"GridFrameParams.sure must be a finite number > 0, got {u!r}")


class GridFrame(NamedTuple):
    """``object_from_grid`` (4, 4): the grid frame's pose in the object frame [m], a rotation
    about the centre of the mesh's bounds; ``alignment``: its score (:func:`alignment`)."""

    object_from_grid: FloatArray
    alignment: float


def _normals(mesh: trimesh.Trimesh, seed: int) -> FloatArray:
    """(m, 3) unit face normals drawn with probability proportional to face area."""
    areas = np.asarray(mesh.area_faces, dtype=np.float64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    keep = (areas > 0) & np.all(np.isfinite(normals), axis=1)
    areas, normals = areas[keep], normals[keep]
    if len(areas) == 0:
        return np.zeros((0, 3))
    # A draw by area (seeded) rather than all faces: the same cost for 100 or 700k faces.
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(areas), size=_MAX_FACES, p=areas / areas.sum())
    out: FloatArray = normals[pick]
    return out


def alignment(normals: FloatArray, rotation: FloatArray) -> float:
    """How well the (m, 3) unit normals lie along the axes of the (3, 3) ``rotation``'s
    columns: the mean of ``sum_k (n . r_k)^4``, 1 when every normal lies on an axis, 0.6
    for normals spread evenly over the sphere, 0.75 around a rod. Smooth, so the noisy
    normals of a scan (spread 10-20 degrees about their faces' directions) still rank
    frames the way their faces do."""
    return float(np.mean(np.sum((normals @ rotation) ** 4, axis=1)))


def _refined(normals: FloatArray, rotation: FloatArray) -> FloatArray:
    """The rotation whose axes best hold the normals near them, starting from ``rotation``."""
    r = rotation
    for cone in _CONES_DEG:
        cos_cone = np.cos(np.radians(cone))
        last: NDArray[np.bool_] | None = None
        for _ in range(_ROUNDS_PER_CONE):
            dots = normals @ r  # (m, 3)
            k = np.argmax(np.abs(dots), axis=1)
            d = dots[np.arange(len(dots)), k]
            inlier = np.abs(d) >= cos_cone
            if np.count_nonzero(inlier) < 3:
                return r
            if last is not None and np.array_equal(inlier, last):
                break  # the same inliers give the same rotation
            last = inlier
            target = np.zeros((np.count_nonzero(inlier), 3))
            target[np.arange(len(target)), k[inlier]] = np.sign(d[inlier])
            # max over R of sum t_i . (R^T n_i) = tr(R^T N^T T): Procrustes, R = U V^T.
            u, _, vt = np.linalg.svd(normals[inlier].T @ target)
            fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
            r = u @ fix @ vt
    return r


def _starts(normals: FloatArray) -> list[FloatArray]:
    """Start rotations: the object's frame, the normals' principal axes, turns of 15-75
    degrees about each object axis (clockwise about y), and two tilted turns."""
    out = [np.eye(3)]
    _, vec = np.linalg.eigh(normals.T @ normals)
    if np.linalg.det(vec) < 0:
        vec[:, 0] = -vec[:, 0]
    out.append(vec)
    for axis, sign in (("x", 1.0), ("y", -1.0), ("z", 1.0)):
        for deg in (15.0, 30.0, 45.0, 60.0, 75.0):
            out.append(Rotation.from_euler(axis, sign * deg, degrees=True).as_matrix())
    out.append(Rotation.from_euler("XZ", [35.0, 45.0], degrees=True).as_matrix())
    out.append(Rotation.from_euler("YZ", [35.0, -30.0], degrees=True).as_matrix())
    return out


def _nearest_to_identity(rotation: FloatArray) -> FloatArray:
    """The column permutation (with signs, still a rotation) of ``rotation`` closest to the
    identity: the same axes, named as near as may be to the object's own (z stays up)."""
    best, best_trace = rotation, -np.inf
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            r = rotation[:, perm] * np.asarray(signs)
            if np.linalg.det(r) < 0:
                continue
            tr = float(np.trace(r))
            if tr > best_trace + 1e-12:
                best, best_trace = r, tr
    return best


def grid_frame(
    mesh: trimesh.Trimesh, params: GridFrameParams = GridFrameParams()
) -> GridFrame | None:
    """The grid frame of a turned object; None when the object's own frame is kept (see the
    module docstring)."""
    normals = _normals(mesh, params.seed)
    if len(normals) == 0:
        return None
    own = alignment(normals, np.eye(3))
    best, best_score = np.eye(3), own
    for start in _starts(normals):
        r = _refined(normals, start)
        score = alignment(normals, r)
        if score > best_score + 1e-9:
            best, best_score = r, score
    if best_score - own < max(params.min_gain * (1.0 - own), _MIN_GAIN):
        return None
    rotation = _nearest_to_identity(best)
    lo, hi = mesh.bounds
    centre = 0.5 * (np.asarray(lo) + np.asarray(hi))
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = centre - rotation @ centre
    return GridFrame(pose, best_score)
