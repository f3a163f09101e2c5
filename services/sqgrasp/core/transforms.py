"""Rigid transforms and quaternions, in one convention.

- Quaternions are scalar-first ``(w, x, y, z)`` everywhere in Python arrays.
- A transform ``a_from_b`` is a (4, 4) float matrix mapping homogeneous points in frame b
  to frame a: ``p_a = a_from_b @ p_b``.
- scipy is always called with ``scalar_first=True``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .errors import InvalidInput

FloatArray = NDArray[np.float64]


def check_quaternion_wxyz(quat_wxyz: ArrayLike, *, name: str = "quaternion") -> FloatArray:
    """Validate and normalise quaternions.

    Parameters
    ----------
    quat_wxyz : (4,) or (n, 4) float
        Scalar-first quaternions.

    Returns
    -------
    (4,) or (n, 4) float, unit norm.
    """
    q = np.asanyarray(quat_wxyz, dtype=np.float64)
    if q.shape[-1:] != (4,) or q.ndim > 2:
        raise InvalidInput(f"{name}: expected shape (4,) or (n, 4) (w, x, y, z), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InvalidInput(f"{name}: not finite: {q.tolist()}")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        raise InvalidInput(f"{name}: zero quaternion {q.tolist()}")
    return q / norm


_EYE3 = np.eye(3)


def check_transform(a_from_b: ArrayLike, *, name: str = "transform") -> FloatArray:
    """Validate a (4, 4) or (n, 4, 4) rigid transform and return it as float64."""
    t = np.asanyarray(a_from_b, dtype=np.float64)
    if t.shape[-2:] != (4, 4) or t.ndim > 3:
        raise InvalidInput(f"{name}: expected shape (4, 4) or (n, 4, 4), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidInput(f"{name}: not finite")
    rot = t[..., :3, :3]
    # One pose (the query hot path): a plain 3x3 product is ~10x cheaper than the einsum.
    gram = rot.T @ rot if t.ndim == 2 else np.einsum("...ji,...jk->...ik", rot, rot)
    err = np.abs(gram - _EYE3).max(initial=0.0)  # initial: an empty (0, 4, 4) batch is valid
    if err > 1e-6:
        raise InvalidInput(
            f"{name}: rotation part is not orthonormal (max |R^T R - I| = {err:.3g})"
        )
    return t


def matrix_from_quat_wxyz(quat_wxyz: ArrayLike) -> FloatArray:
    """(4,) or (n, 4) scalar-first quaternion -> (3, 3) or (n, 3, 3) rotation matrix."""
    q = check_quaternion_wxyz(quat_wxyz)
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


def quat_wxyz_from_matrix(rotation: ArrayLike) -> FloatArray:
    """(3, 3) or (n, 3, 3) rotation matrix -> scalar-first quaternion with w >= 0."""
    r = np.asanyarray(rotation, dtype=np.float64)
    q = Rotation.from_matrix(r).as_quat(scalar_first=True)
    # Canonical sign (w >= 0) so equal rotations print equal quaternions.
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_wxyz_from_xyzw(quat_xyzw: ArrayLike) -> FloatArray:
    """Reorder scalar-last (x, y, z, w) into scalar-first (w, x, y, z)."""
    q = np.asanyarray(quat_xyzw, dtype=np.float64)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quat_xyzw_from_wxyz(quat_wxyz: ArrayLike) -> FloatArray:
    """Reorder scalar-first (w, x, y, z) into scalar-last (x, y, z, w)."""
    q = np.asanyarray(quat_wxyz, dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def matrix_from_pq(position: ArrayLike, quat_wxyz: ArrayLike) -> FloatArray:
    """Position (3,) [m] and quaternion (4,) (w, x, y, z) -> (4, 4) transform.

    Vectorised: (n, 3) and (n, 4) give (n, 4, 4).
    """
    p = np.asanyarray(position, dtype=np.float64)
    if p.shape[-1:] != (3,) or not np.all(np.isfinite(p)):
        raise InvalidInput(f"position: expected finite shape (3,) or (n, 3), got {p.shape}")
    rot = matrix_from_quat_wxyz(quat_wxyz)
    out = np.zeros(p.shape[:-1] + (4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out


def pq_from_matrix(a_from_b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(4, 4) or (n, 4, 4) transform -> (position (…, 3) [m], quaternion (…, 4) wxyz)."""
    t = np.asanyarray(a_from_b, dtype=np.float64)
    return t[..., :3, 3].copy(), quat_wxyz_from_matrix(t[..., :3, :3])


def invert_transform(a_from_b: ArrayLike) -> FloatArray:
    """Inverse of rigid transforms: returns ``b_from_a``; (4, 4) or (n, 4, 4)."""
    t = np.asanyarray(a_from_b, dtype=np.float64)
    rot_t = np.swapaxes(t[..., :3, :3], -1, -2)
    out = np.zeros_like(t)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rot_t, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def transform_points(a_from_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Apply a (4, 4) transform to (n, 3) points in frame b; returns (n, 3) points in a."""
    t = np.asanyarray(a_from_b, dtype=np.float64)
    p = np.asanyarray(points_b, dtype=np.float64)
    return p @ t[:3, :3].T + t[:3, 3]


def rotation_angle(rotation: ArrayLike) -> FloatArray:
    """Geodesic angle [rad] of (…, 3, 3) rotation matrices, in [0, pi]."""
    r = np.asanyarray(rotation, dtype=np.float64)
    cos = (np.trace(r, axis1=-2, axis2=-1) - 1.0) * 0.5
    return np.arccos(np.clip(cos, -1.0, 1.0))


# A parallel-jaw grasp rolled 180 degrees about its approach axis (+x) is the same grasp.
ROLL_180_ABOUT_X = np.diag([1.0, -1.0, -1.0])


def grasp_rotation_distance(rot_a: ArrayLike, rot_b: ArrayLike) -> FloatArray:
    """Angle [rad] between grasp orientations, the minimum over b and its 180-degree roll twin.

    Parameters
    ----------
    rot_a : (3, 3) or (n, 3, 3) float
    rot_b : (n, 3, 3) or (3, 3) float
    """
    a = np.asanyarray(rot_a, dtype=np.float64)
    b = np.asanyarray(rot_b, dtype=np.float64)
    rel = np.einsum("...ji,...jk->...ik", a, b)  # a^T b
    twin = rel @ ROLL_180_ABOUT_X
    return np.minimum(rotation_angle(rel), rotation_angle(twin))
