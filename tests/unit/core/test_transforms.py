"""Pose conventions: quaternion order, a_from_b composition, the roll-twin distance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.transforms import (
    check_transform,
    grasp_rotation_distance,
    invert_transform,
    matrix_from_pq,
    matrix_from_quat_wxyz,
    pq_from_matrix,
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
