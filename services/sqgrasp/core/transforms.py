"""Rigid transforms and quaternions, in one convention.

- Quaternions are scalar-first ``(w, x, y, z)`` everywhere in Python arrays.
- A transform ``a_from_b`` is a (4, 4) float matrix mapping homogeneous points in frame b
  to frame a: ``p_a = a_from_b @ p_b``.
- scipy is always called with ``scalar_first=True``.

Poses from callers (wire messages, command lines, the engine's arguments) are checked here and
nowhere else, against one tolerance (``constants.tol.rotation``) and one bound on positions
(``constants.MAX_POSITION_M``): :func:`pose_matrix` for a position and quaternion,
:func:`check_transform` for a matrix. The single-pose conversions of the streaming path
(:func:`pose_matrix`, :func:`quat_wxyz_from_rotation`) use plain float arithmetic: for one pose,
scipy's validation and object construction cost several times the arithmetic itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .constants import MAX_POSITION_M, tol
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
    unit: FloatArray = q / norm
    return unit


# Bounds on components that every unit quaternion meets, as a JSON schema can state them (the
# REST API's OpenAPI does): each component within +-1 and the largest at least 1/2 (four
# squares summing to 1), with the rotation tolerance to spare. pose_matrix asks for more:
# the norm within tol.rotation of 1.
QUAT_COMPONENT_MAX = 1.0 + tol.rotation
QUAT_LARGEST_MIN = 0.5 - tol.rotation

_EYE3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])

# What a refused quaternion's message says, since the usual cause is the order of its terms.
_ORDER_HINT = (
    "quaternions are scalar-first (w, x, y, z); a scalar-last (x, y, z, w) one, as ROS and "
    "Eigen print them, must be reordered"
)


def check_transform(a_from_b: ArrayLike, *, name: str = "transform") -> FloatArray:
    """Validate (4, 4) or (n, 4, 4) rigid transforms and return them as float64.

    Rigid means: finite; rotation part orthonormal (max |R^T R - I| <= ``tol.rotation``) with
    determinant +1 (no mirror); last row (0, 0, 0, 1) within the same tolerance; every
    translation component within +-``MAX_POSITION_M`` metres.

    Raises
    ------
    InvalidInput
        naming ``name`` and what is wrong.
    """
    t = np.asanyarray(a_from_b, dtype=np.float64)
    if t.shape[-2:] != (4, 4) or t.ndim > 3:
        raise InvalidInput(f"{name}: expected shape (4, 4) or (n, 4, 4), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidInput(f"{name}: not finite")
    rot = t[..., :3, :3]
    # One pose (the query hot path): a plain 3x3 product is ~10x cheaper than the einsum.
    gram = rot.T @ rot if t.ndim == 2 else np.einsum("...ji,...jk->...ik", rot, rot)
    err = np.abs(gram - _EYE3).max(initial=0.0)  # initial: an empty (0, 4, 4) batch is valid
    if err > tol.rotation:
        raise InvalidInput(
            f"{name}: rotation part is not orthonormal (max |R^T R - I| = {err:.3g})"
        )
    if t.ndim == 2:  # one pose: plain floats cost a fraction of the numpy calls below
        (a, b, c, x), (d, e, f, y), (g, h, i, z), row = t.tolist()
        det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
        mirrored = det < 0.0
        row_err = max(abs(row[0]), abs(row[1]), abs(row[2]), abs(row[3] - 1.0))
        reach = max(abs(x), abs(y), abs(z))
    else:
        mirrored = bool(np.any(np.linalg.det(rot) < 0.0))
        row_err = np.abs(t[..., 3, :] - _LAST_ROW).max(initial=0.0)
        reach = np.abs(t[..., :3, 3]).max(initial=0.0)
    if mirrored:
        raise InvalidInput(
            f"{name}: not a rigid transform: its rotation part is a reflection (determinant -1)"
        )
    if row_err > tol.rotation:
        raise InvalidInput(
            f"{name}: not a rigid transform: last row must be (0, 0, 0, 1), "
            f"got {t[..., 3, :].tolist()}"
        )
    if reach > MAX_POSITION_M:
        raise InvalidInput(
            f"{name}: translation {reach:.3g} m is beyond +-{MAX_POSITION_M:g} m (metres expected)"
        )
    return t


def check_pose(a_from_b: ArrayLike, *, name: str) -> FloatArray:
    """One (4, 4) rigid transform (not a batch), checked as :func:`check_transform` does."""
    if np.shape(a_from_b) != (4, 4):
        raise InvalidInput(f"{name}: expected one (4, 4) transform, got shape {np.shape(a_from_b)}")
    return check_transform(a_from_b, name=name)


def pose_matrix(
    position: Sequence[float],
    quat_wxyz: Sequence[float],
    *,
    name: str,
    normalize: bool = False,
) -> FloatArray:
    """One pose a caller gave, position [m] and quaternion (w, x, y, z) -> (4, 4) transform.

    Every check names the field (``{name}.position.x``, ``{name}.orientation``): each
    component finite, each position component within +-``MAX_POSITION_M``, and the
    quaternion unit within ``tol.rotation`` (then normalised, as float rounding leaves it). A
    quaternion further from unit is refused with a hint about the (w, x, y, z) order, unless
    the caller asks for ``normalize``; a zero or non-finite one is always refused. The REST
    API's OpenAPI states the component bounds every unit quaternion meets
    (``QUAT_COMPONENT_MAX``, ``QUAT_LARGEST_MIN``); the unit norm itself no JSON schema can
    state, so its description says it.

    Parameters
    ----------
    position : 3 floats (x, y, z) [m]
    quat_wxyz : 4 floats (w, x, y, z)
    name : the field, for messages (e.g. ``"gripper_pose"``)
    normalize : accept any non-zero finite quaternion and scale it to unit length

    Returns
    -------
    (4, 4) float64 rigid transform.
    """
    x, y, z = (float(v) for v in position)
    for axis, v in (("x", x), ("y", y), ("z", z)):
        if not math.isfinite(v):
            raise InvalidInput(f"{name}.position.{axis}: not finite: {v!r}")
        if abs(v) > MAX_POSITION_M:
            raise InvalidInput(
                f"{name}.position.{axis}: {v!r} m is beyond +-{MAX_POSITION_M:g} m "
                "(positions are in metres)"
            )
    qw, qx, qy, qz = (float(v) for v in quat_wxyz)
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not math.isfinite(norm):
        raise InvalidInput(
            f"{name}.orientation: not finite: ({qw}, {qx}, {qy}, {qz}); {_ORDER_HINT}"
        )
    if norm < 1e-9 or (not normalize and abs(norm - 1.0) > tol.rotation):
        # Not unit: most often a ROS-order (x, y, z, w) quaternion read as (w, x, y, z), or
        # degrees; guessing a fix would give wrong grasps silently, so the caller is told.
        raise InvalidInput(
            f"{name}.orientation: expected a unit quaternion (w, x, y, z) (norm within "
            f"{tol.rotation:g} of 1), got ({qw}, {qx}, {qy}, {qz}) with norm {norm:.6g}; "
            f"{_ORDER_HINT}"
        )
    qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy), x],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx), y],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy), z],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def quat_wxyz_from_rotation(r: ArrayLike) -> tuple[float, float, float, float]:
    """One (3, 3) rotation matrix (or the rotation part of a (4, 4)) -> unit quaternion
    (w, x, y, z) with w >= 0, in plain floats: the single-pose form of
    :func:`quat_wxyz_from_matrix`.

    Shepperd's method: divide by the largest of the four diagonal combinations, so the
    result stays accurate near 180-degree rotations.
    """
    m = np.asarray(r, dtype=np.float64)
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m[:3, :3].tolist()
    trace = m00 + m11 + m22
    if trace >= m00 and trace >= m11 and trace >= m22:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:  # canonical sign: equal rotations print equal quaternions
        n = -n
    return w / n, x / n, y / n, z / n


def matrix_from_quat_wxyz(quat_wxyz: ArrayLike) -> FloatArray:
    """(4,) or (n, 4) scalar-first quaternion -> (3, 3) or (n, 3, 3) rotation matrix."""
    q = check_quaternion_wxyz(quat_wxyz)
    rot: FloatArray = Rotation.from_quat(q, scalar_first=True).as_matrix()
    return rot


def quat_wxyz_from_matrix(rotation: ArrayLike) -> FloatArray:
    """(3, 3) or (n, 3, 3) rotation matrix -> scalar-first quaternion with w >= 0."""
    r = np.asanyarray(rotation, dtype=np.float64)
    q = Rotation.from_matrix(r).as_quat(scalar_first=True)
    # Canonical sign (w >= 0) so equal rotations print equal quaternions.
    canonical: FloatArray = np.where(q[..., :1] < 0.0, -q, q)
    return canonical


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
    """Inverse of rigid transforms: returns ``b_from_a``; (4, 4) or (n, 4, 4).

    The transpose of the rotation, not a general inverse: the input must be rigid.
    """
    t = np.asanyarray(a_from_b, dtype=np.float64)
    rot_t = np.swapaxes(t[..., :3, :3], -1, -2)
    out = np.zeros_like(t)
    out[..., :3, :3] = rot_t
    if t.ndim == 2:  # one pose (the streaming path): a 3x3 product is cheaper than the einsum
        out[:3, 3] = -rot_t @ t[:3, 3]
    else:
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
    angle: FloatArray = np.arccos(np.clip(cos, -1.0, 1.0))
    return angle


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
