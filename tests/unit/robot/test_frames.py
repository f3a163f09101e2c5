"""Frames: round trips on random poses, Spot quaternions by name, the grasp -> hand mapping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.transforms import grasp_rotation_distance, rotation_angle
from sqgrasp.robot.frames import (
    GRASP_FROM_HAND,
    HAND_FROM_GRASP,
    matrix_from_pose_msg,
    matrix_from_se3,
    offset_along_approach,
    pose_msg_from_matrix,
    roll_twin_nearest,
    se3_from_matrix,
    world_from_gripper_of_hand,
    world_from_hand_for_grasp,
)


def random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    out[:, :3, 3] = rng.uniform(-3.0, 3.0, size=(n, 3))
    return out


def test_superq_pose_round_trip_on_random_poses() -> None:
    for t in random_poses(200, seed=1):
        np.testing.assert_allclose(matrix_from_pose_msg(pose_msg_from_matrix(t)), t, atol=1e-12)


def test_spot_se3_round_trip_on_random_poses() -> None:
    for t in random_poses(200, seed=2):
        np.testing.assert_allclose(matrix_from_se3(se3_from_matrix(t)), t, atol=1e-12)


def test_spot_quaternion_fields_are_set_by_name() -> None:
    # 90 degrees about z: w = cos 45, z = sin 45. Spot's Quaternion declares x, y, z, w in that
    # order; a positional fill would put cos 45 into x.
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    t[:3, 3] = (1.0, 2.0, 3.0)
    pose = se3_from_matrix(t)
    assert pose.rotation.w == pytest.approx(np.sqrt(0.5))
    assert pose.rotation.z == pytest.approx(np.sqrt(0.5))
    assert pose.rotation.x == pytest.approx(0.0) and pose.rotation.y == pytest.approx(0.0)
    assert [f.name for f in pose.rotation.DESCRIPTOR.fields] == ["x", "y", "z", "w"]
    assert (pose.position.x, pose.position.y, pose.position.z) == (1.0, 2.0, 3.0)


def test_hand_grasp_mapping_round_trips() -> None:
    np.testing.assert_allclose(HAND_FROM_GRASP @ GRASP_FROM_HAND, np.eye(4), atol=1e-15)
    for t in random_poses(50, seed=3):
        np.testing.assert_allclose(
            world_from_hand_for_grasp(world_from_gripper_of_hand(t)), t, atol=1e-12
        )


def test_top_down_grasp_on_horizontal_bar_commands_hand_down_and_jaws_across() -> None:
    # A bar along world y at 0.45 m; the grasp approaches from above (+x = world -z) and
    # closes across the bar (z = world +x): the hand must point down, close across the bar.
    world_from_grasp = np.eye(4)
    world_from_grasp[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    world_from_grasp[:3, 3] = (0.9, 0.0, 0.495)
    hand = world_from_hand_for_grasp(world_from_grasp)
    hand_x, hand_y, hand_z = hand[:3, 0], hand[:3, 1], hand[:3, 2]
    np.testing.assert_allclose(hand_x, [0.0, 0.0, -1.0], atol=1e-12)  # pointing down
    bar_axis = np.array([0.0, 1.0, 0.0])
    assert abs(hand_z @ bar_axis) < 1e-12  # jaws close perpendicular to the bar...
    assert abs(hand_z @ np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0)  # ...horizontally
    assert abs(hand_y @ bar_axis) == pytest.approx(1.0)  # finger thickness along the bar
    np.testing.assert_allclose(hand[:3, 3], (0.9, 0.0, 0.495))
    # And the Spot proto carries exactly that orientation: hand x down = +90 deg pitch.
    q = se3_from_matrix(hand).rotation
    np.testing.assert_allclose(
        Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), hand[:3, :3], atol=1e-12
    )
    assert (
        rotation_angle(Rotation.from_euler("y", 90, degrees=True).as_matrix().T @ hand[:3, :3])
        < 1e-9
    )


def test_offset_along_approach_backs_off_against_x() -> None:
    for t in random_poses(20, seed=4):
        pre = offset_along_approach(t, 0.15)
        np.testing.assert_allclose(pre[:3, :3], t[:3, :3])
        np.testing.assert_allclose(pre[:3, 3], t[:3, 3] - 0.15 * t[:3, 0], atol=1e-12)
    with pytest.raises(InvalidInput, match="backoff_m"):
        offset_along_approach(np.eye(4), -0.1)


def test_roll_twin_nearest_picks_the_twin_closer_to_the_hand() -> None:
    grasp = np.eye(4)
    hand = np.eye(4)
    hand[:3, :3] = Rotation.from_euler("x", 170, degrees=True).as_matrix()
    chosen = roll_twin_nearest(grasp, hand)
    np.testing.assert_allclose(chosen[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    assert grasp_rotation_distance(chosen[:3, :3], grasp[:3, :3]) < 1e-9  # same grasp
    np.testing.assert_allclose(roll_twin_nearest(grasp, np.eye(4)), grasp)


def test_side_grasp_matches_spots_horizontal_grasp_up_to_the_roll_twin() -> None:
    # A grasp approaching along world +x whose jaws close along world y (side to side). Spot's
    # manipulation API calls this a "horizontal" grasp and constrains hand y to world +z; the
    # service's frame gives y = z cross x = -Z, and its 180-degree roll twin gives +Z: the same
    # grasp. From a hand rolled 80 degrees (y nearly up) the +Z twin is the one commanded.
    g = np.eye(4)
    g[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    g[:3, 3] = (1.0, 0.0, 0.6)
    hand = world_from_hand_for_grasp(g)
    np.testing.assert_allclose(hand[:3, 0], (1.0, 0.0, 0.0), atol=1e-12)  # approach
    assert abs(hand[:3, 2] @ np.array([0.0, 1.0, 0.0])) == pytest.approx(1.0)  # jaws side to side
    rolled = np.eye(4)
    rolled[:3, :3] = Rotation.from_euler("x", 80, degrees=True).as_matrix()
    twin = world_from_hand_for_grasp(roll_twin_nearest(g, rolled))
    assert grasp_rotation_distance(twin[:3, :3], hand[:3, :3]) < 1e-12
    assert twin[:3, 1] @ np.array([0.0, 0.0, 1.0]) == pytest.approx(1.0)
