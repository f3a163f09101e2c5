"""``superq.v1.Pose`` messages <-> (4, 4) ``a_from_b`` transforms.

Shared by the API layer (``api.convert``) and the robot client (``robot.frames``), which both
speak the same wire poses; the maths and the checks are the core's (``core.transforms``).
Fields are read and written by name, so the scalar w can never land in x.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from superq.v1 import common_pb2

from .core.transforms import pose_matrix, quat_wxyz_from_rotation

FloatArray = NDArray[np.float64]


def matrix_from_pose(pose: common_pb2.Pose, *, name: str, normalize: bool = False) -> FloatArray:
    """A wire ``Pose`` -> (4, 4) rigid transform, validated by :func:`core.transforms.pose_matrix`.

    Parameters
    ----------
    pose : Pose message (position [m], quaternion w, x, y, z)
    name : the request field, for error messages (e.g. ``"gripper_pose"``)
    normalize : accept a quaternion that is not unit length and scale it (else refused
        beyond ``tol.rotation``)

    Raises
    ------
    InvalidInput
        naming the field: a non-finite or out-of-range component, a quaternion not unit.
    """
    p, q = pose.position, pose.orientation
    return pose_matrix((p.x, p.y, p.z), (q.w, q.x, q.y, q.z), name=name, normalize=normalize)


def fill_pose(pose: common_pb2.Pose, a_from_b: FloatArray) -> common_pb2.Pose:
    """Write a (4, 4) transform into a ``Pose`` message (in place) and return it."""
    pose.position.x = float(a_from_b[0, 3])
    pose.position.y = float(a_from_b[1, 3])
    pose.position.z = float(a_from_b[2, 3])
    o = pose.orientation
    o.w, o.x, o.y, o.z = quat_wxyz_from_rotation(a_from_b)
    return pose
