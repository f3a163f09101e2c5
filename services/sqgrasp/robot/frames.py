"""Frames of the robot side, and the one mapping between the service's grasp frame and Spot's hand.

Frames
------
``world``
    The fixed frame the robot commands in: Spot's ``odom`` (default) or ``vision`` frame.
``body``
    Spot's body frame (x forward, y left, z up), ``world_from_body`` from the robot state.
``hand``
    Spot's hand frame: origin slightly in front of the gripper's palm plate, 0.19557 m along x
    from the wrist, axes aligned with the wrist: x forward out of the gripper, y left, z up
    when the arm is in its ready pose (Spot SDK, "Arm concepts: Hand frame"). The claw's
    moving upper jaw swings about an axis parallel to hand y, so the jaws open and close in
    the hand x-z plane: the closing axis is hand z. The Spot manipulation API agrees: a
    top-down grasp constrains hand x to world -z; a "horizontal" (jaws side-to-side) grasp
    constrains hand y to world +z.
``grasp``
    The service's grasp frame: origin at the palm centre between the finger bases,
    +x the approach (palm toward object), z the jaw closing axis, y = z x x.
``object``
    The object's mesh frame; ``world_from_object`` comes from pose estimation or is given.

Hence ``HAND_FROM_GRASP`` is the identity: same axes (approach = hand x, closing = hand z) and
the same origin (the hand origin is at the palm, where the finger bases start). It is one named
constant so that a different gripper (or a tool offset) changes exactly one place.

All transforms are (4, 4) float arrays named ``a_from_b`` (maps points in b to a), metres.
"""

from __future__ import annotations

import numpy as np
from bosdyn.api import geometry_pb2
from bosdyn.client.frame_helpers import (
    BODY_FRAME_NAME,
    GRAV_ALIGNED_BODY_FRAME_NAME,
    HAND_FRAME_NAME,
    ODOM_FRAME_NAME,
    VISION_FRAME_NAME,
)
from numpy.typing import ArrayLike, NDArray

from superq.v1 import common_pb2

from ..core.errors import InvalidInput
from ..core.transforms import (
    ROLL_180_ABOUT_X,
    check_transform,
    invert_transform,
    matrix_from_pq,
    pq_from_matrix,
    rotation_angle,
)
from ..wire_pose import fill_pose, matrix_from_pose

FloatArray = NDArray[np.float64]

__all__ = [
    "BODY_FRAME_NAME",
    "GRAV_ALIGNED_BODY_FRAME_NAME",
    "HAND_FRAME_NAME",
    "ODOM_FRAME_NAME",
    "VISION_FRAME_NAME",
    "WORLD_FRAMES",
    "HAND_FROM_GRASP",
    "GRASP_FROM_HAND",
    "world_from_gripper_of_hand",
    "world_from_hand_for_grasp",
    "offset_along_approach",
    "roll_twin_nearest",
    "pose_msg_from_matrix",
    "matrix_from_pose_msg",
    "se3_from_matrix",
    "matrix_from_se3",
]

# Frames Spot can take as the root of an arm Cartesian command and that stay fixed in the world
# while the body walks (follow_arm_command moves the body; a body-relative target would move too).
WORLD_FRAMES = (ODOM_FRAME_NAME, VISION_FRAME_NAME)

HAND_FROM_GRASP: FloatArray = np.eye(4)
HAND_FROM_GRASP.setflags(write=False)
GRASP_FROM_HAND: FloatArray = invert_transform(HAND_FROM_GRASP)
GRASP_FROM_HAND.setflags(write=False)

_ROLL_180 = np.eye(4)
_ROLL_180[:3, :3] = ROLL_180_ABOUT_X


def world_from_gripper_of_hand(world_from_hand: ArrayLike) -> FloatArray:
    """The gripper pose in the service's grasp convention from Spot's hand pose.

    Parameters
    ----------
    world_from_hand : (4, 4) or (n, 4, 4) float
        Hand poses in the world frame [m].

    Returns
    -------
    (4, 4) or (n, 4, 4) float: ``world_from_grasp_frame`` of the current gripper.
    """
    return check_transform(world_from_hand, name="world_from_hand") @ HAND_FROM_GRASP


def world_from_hand_for_grasp(world_from_grasp: ArrayLike) -> FloatArray:
    """The hand pose to command so that the gripper realises ``world_from_grasp``."""
    return check_transform(world_from_grasp, name="world_from_grasp") @ GRASP_FROM_HAND


def offset_along_approach(world_from_grasp: ArrayLike, backoff_m: float) -> FloatArray:
    """The same grasp moved back by ``backoff_m`` metres against its approach axis (-x).

    A pre-grasp pose: the gripper is aligned with the grasp but ``backoff_m`` short of it, so the
    last motion is a straight line along the approach direction.
    """
    if not np.isfinite(backoff_m) or backoff_m < 0.0:
        raise InvalidInput(f"backoff_m must be finite and >= 0, got {backoff_m!r}")
    t = check_transform(world_from_grasp, name="world_from_grasp").copy()
    t[..., :3, 3] -= backoff_m * t[..., :3, 0]
    return t


def roll_twin_nearest(world_from_grasp: ArrayLike, world_from_hand: ArrayLike) -> FloatArray:
    """Of a grasp and its 180-degree roll twin about x, the one nearer the current hand.

    Both are the same parallel-jaw grasp; commanding the nearer one saves up to half a turn of
    the wrist. The twin is ``world_from_grasp @ Rx(pi)`` (same origin, approach, closing line).
    """
    g = check_transform(world_from_grasp, name="world_from_grasp")
    hand_grasp = world_from_gripper_of_hand(world_from_hand)
    twin = g @ _ROLL_180
    d = rotation_angle(hand_grasp[:3, :3].T @ g[:3, :3])
    d_twin = rotation_angle(hand_grasp[:3, :3].T @ twin[:3, :3])
    return twin if d_twin < d else g.copy()


# --- superq.v1 wire poses ------------------------------------------------------------------


def pose_msg_from_matrix(a_from_b: ArrayLike) -> common_pb2.Pose:
    """(4, 4) transform -> ``superq.v1.Pose`` (fields by name, w first, as the service reads them)."""
    return fill_pose(common_pb2.Pose(), check_transform(a_from_b))


def matrix_from_pose_msg(pose: common_pb2.Pose, name: str = "pose") -> FloatArray:
    """``superq.v1.Pose`` -> (4, 4) transform, validated as the service validates it."""
    return matrix_from_pose(pose, name=name)


# --- bosdyn geometry protos -----------------------------------------------------------------


def se3_from_matrix(a_from_b: ArrayLike) -> geometry_pb2.SE3Pose:
    """(4, 4) transform -> ``bosdyn.api.SE3Pose``.

    Spot's ``Quaternion`` declares its fields x, y, z, w: they are set by name here, never by
    position, so the scalar can never land in x.
    """
    p, q = pq_from_matrix(check_transform(a_from_b))
    return geometry_pb2.SE3Pose(
        position=geometry_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
        rotation=geometry_pb2.Quaternion(w=q[0], x=q[1], y=q[2], z=q[3]),
    )


def matrix_from_se3(pose: geometry_pb2.SE3Pose) -> FloatArray:
    """``bosdyn.api.SE3Pose`` -> (4, 4) transform (fields read by name)."""
    r = pose.rotation
    p = pose.position
    return matrix_from_pq((p.x, p.y, p.z), (r.w, r.x, r.y, r.z))
