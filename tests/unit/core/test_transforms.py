"""Pose conventions: quaternion order, a_from_b composition, the roll-twin distance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core.constants import tol
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.transforms import (
    check_pose,
    check_transform,
    grasp_rotation_distance,
    invert_transform,
    matrix_from_pq,
    matrix_from_quat_wxyz,
    pose_matrix,
    pq_from_matrix,
    quat_wxyz_from_rotation,
    quat_wxyz_from_xyzw,
    quat_xyzw_from_wxyz,
    rotation_angle,
    transform_points,
)


def test_90_degree_about_z_in_wxyz() -> None:
    s = np.sqrt(0.5)
    rot = matrix_from_quat_wxyz([s, 0.0, 0.0, s])
    np.testing.assert_allclose(rot @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_quaternion_order_round_trip() -> None:
    q_wxyz = np.array([0.9, 0.1, -0.3, 0.2])
    np.testing.assert_allclose(quat_wxyz_from_xyzw(quat_xyzw_from_wxyz(q_wxyz)), q_wxyz)


def test_pq_round_trip_random() -> None:
    rng = np.random.default_rng(0)
    quats = Rotation.random(50, random_state=1).as_quat(scalar_first=True)
    pos = rng.normal(size=(50, 3))
    t = matrix_from_pq(pos, quats)
    p2, q2 = pq_from_matrix(t)
    np.testing.assert_allclose(p2, pos)
    np.testing.assert_allclose(matrix_from_pq(p2, q2), t, atol=1e-12)
    assert np.all(q2[:, 0] >= 0)


def test_invert_and_compose() -> None:
    world_from_object = matrix_from_pq([1.0, 2.0, 3.0], [np.cos(0.4), 0, np.sin(0.4), 0])
    object_from_world = invert_transform(world_from_object)
    np.testing.assert_allclose(world_from_object @ object_from_world, np.eye(4), atol=1e-12)
    p_object = np.array([[0.1, 0.2, 0.3]])
    p_world = transform_points(world_from_object, p_object)
    np.testing.assert_allclose(transform_points(object_from_world, p_world), p_object, atol=1e-12)


def test_roll_twin_distance_is_zero() -> None:
    rot = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    twin = rot @ np.diag([1.0, -1.0, -1.0])
    assert rotation_angle(rot.T @ twin) == pytest.approx(np.pi)
    assert grasp_rotation_distance(rot, twin) == pytest.approx(0.0, abs=1e-7)
    ninety = rot @ Rotation.from_euler("z", 90, degrees=True).as_matrix()
    assert np.degrees(grasp_rotation_distance(rot, ninety)) == pytest.approx(90.0)


@pytest.mark.parametrize("bad", [[1, 0, 0], [0, 0, 0, 0], [np.nan, 0, 0, 1]])
def test_bad_quaternions(bad: list[float]) -> None:
    with pytest.raises(InvalidInput, match="quaternion"):
        matrix_from_quat_wxyz(bad)


def test_non_rigid_transform_rejected() -> None:
    t = np.eye(4)
    t[0, 0] = 2.0
    with pytest.raises(InvalidInput, match="orthonormal"):
        check_transform(t)


def test_pose_matrix_90_degrees_round_trip() -> None:
    h = np.sqrt(0.5)
    t = pose_matrix((1.0, 2.0, 3.0), (h, 0.0, 0.0, h), name="p")
    np.testing.assert_allclose(t[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    assert quat_wxyz_from_rotation(t) == pytest.approx((h, 0.0, 0.0, h), abs=1e-15)
    np.testing.assert_allclose(t, matrix_from_pq((1.0, 2.0, 3.0), (h, 0.0, 0.0, h)), atol=1e-15)
    assert check_pose(t, name="p") is not None


@pytest.mark.parametrize(
    ("position", "quat", "message"),
    [
        ((1e308, 0, 0), (1, 0, 0, 0), r"g\.position\.x: 1e\+308 m is beyond \+-10000 m"),
        ((0, 0, -1e4 - 1), (1, 0, 0, 0), r"g\.position\.z: .* beyond"),
        ((0, np.nan, 0), (1, 0, 0, 0), r"g\.position\.y: not finite"),
        ((0, 0, 0), (0, 0, 0, 0), r"g\.orientation: expected a unit quaternion .* norm 0;"),
        # norm off 1 by more than 1e-3: a component beyond 1 (degrees, a matrix entry...),
        # a mistyped or scaled quaternion
        ((0, 0, 0), (1.0 + 2e-3, 0, 0, 0), r"g\.orientation: .*within 0\.001 of 1.*norm 1\.002"),
        ((0, 0, 0), (0.5, 0.5, 2.0, 0.5), r"g\.orientation: .*scalar-first"),
        ((0, 0, 0), (0.4, 0.4, 0.4, 0.4), r"g\.orientation: expected a unit quaternion.*norm 0\.8"),
        ((0, 0, 0), (np.inf, 0, 0, 0), r"g\.orientation: not finite"),
    ],
)
def test_pose_matrix_refusals_name_the_field(
    position: tuple[float, ...], quat: tuple[float, ...], message: str
) -> None:
    with pytest.raises(InvalidInput, match=message):
        pose_matrix(position, quat, name="g")


def test_pose_matrix_takes_unit_quaternions_and_refuses_the_rest_with_the_order_hint() -> None:
    # float rounding of a unit quaternion: accepted, normalised
    t = pose_matrix((0, 0, 0), (1.0 + 1e-6, 0, 0, 0), name="g")
    np.testing.assert_allclose(t, np.eye(4), atol=1e-15)
    h = np.sqrt(0.5)
    np.testing.assert_allclose(
        pose_matrix((0, 0, 0), (0.0, 0.0, h, h), name="g")[:3, :3] @ [1.0, 0, 0],
        [-1.0, 0.0, 0.0],
        atol=1e-15,
    )
    # Not unit within 1e-3: refused with the hint, never rescaled silently (a ROS-order
    # (x, y, z, w) quaternion read as (w, x, y, z) is unit, but a scaled or mistyped one is not)
    for q in (
        (0.499, 0.499, 0.499, 0.499),
        (1.0, 0.0, 0.0, 1.0),
        (2.0, 0, 0, 0),
        (0.0, 0.0, 1.0, 1.0),
    ):
        with pytest.raises(
            InvalidInput, match=r"g.orientation: expected a unit quaternion .*scalar-last"
        ):
            pose_matrix((0, 0, 0), q, name="g")
    # asked to normalise: any non-zero finite quaternion
    t = pose_matrix((0, 0, 0), (0.0, 0.0, 0.0, 2.0), name="g", normalize=True)
    np.testing.assert_allclose(t[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    with pytest.raises(InvalidInput, match="norm 0"):
        pose_matrix((0, 0, 0), (0, 0, 0, 0), name="g", normalize=True)


@pytest.mark.parametrize(
    ("t", "message"),
    [
        (np.diag([1.0, -1.0, 1.0, 1.0]), "reflection"),
        (np.diag([1.0, 1.0, 1.0, 0.5]), "last row"),
        (np.array([[1, 0, 0, 0], [0, 1, 0, 2e4], [0, 0, 1, 0], [0, 0, 0, 1.0]]), "beyond"),
    ],
)
def test_check_transform_refusals(t: np.ndarray, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        check_transform(t, name="t")
    with pytest.raises(InvalidInput, match=message):
        check_transform(np.stack([np.eye(4), t]), name="t")  # the batch path too


def test_check_transform_has_one_tolerance() -> None:
    rot = np.eye(4)
    rot[0, 1] = 0.5 * tol.rotation  # |R^T R - I| = tol/2: accepted
    check_transform(rot)
    rot[0, 1] = 2.0 * tol.rotation
    with pytest.raises(InvalidInput, match="orthonormal"):
        check_transform(rot)
    with pytest.raises(InvalidInput, match="one"):
        check_pose(np.stack([np.eye(4)] * 2), name="t")


def test_invert_transform_single_matches_batch() -> None:
    t = matrix_from_pq([0.3, -2.0, 1.0], [0.9, 0.1, -0.3, 0.2])
    one = invert_transform(t)
    np.testing.assert_allclose(one @ t, np.eye(4), atol=1e-15)
    np.testing.assert_allclose(invert_transform(np.stack([t, t]))[1], one, atol=1e-15)
