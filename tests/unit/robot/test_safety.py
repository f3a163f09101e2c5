"""Reachability refusals with their reasons, and the choice of the first grasp that passes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import InvalidInput
from sqgrasp.robot.safety import (
    SPOT_LIMITS,
    GraspRefused,
    ReachabilityLimits,
    RobotPlacement,
    check_grasp,
    check_hand_pose,
    choose_grasp,
)

BODY = np.eye(4)
BODY[2, 3] = 0.5
PLACED = RobotPlacement(world_from_body=BODY, ground_z=0.0)


def pose(xyz: tuple[float, float, float], pitch_deg: float = 0.0) -> np.ndarray:
    """A hand pose; positive pitch points the approach (x) down."""
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("y", pitch_deg, degrees=True).as_matrix()
    t[:3, 3] = xyz
    return t


def test_a_reachable_pose_passes() -> None:
    v = check_hand_pose(pose((0.8, 0.0, 0.5), pitch_deg=45), PLACED)
    assert v.ok and v.reason == "reachable"


@pytest.mark.parametrize(
    ("hand", "reason"),
    [
        (pose((2.5, 0.0, 0.5)), "from the body > max"),
        (pose((0.1, 0.0, 0.5)), "from the body < min"),
        (pose((0.8, 0.0, 0.01), pitch_deg=90), "above the ground < min"),
        (pose((0.4, 0.0, 1.7)), "above the ground > max"),
        (pose((0.8, 0.0, 0.5), pitch_deg=-60), "approach points 60.0 deg up"),
    ],
)
def test_refusals_name_the_limit(hand: np.ndarray, reason: str) -> None:
    v = check_hand_pose(hand, PLACED)
    assert not v.ok
    assert reason in v.reason


def test_ground_height_is_relative_to_the_ground_not_the_world() -> None:
    raised = RobotPlacement(world_from_body=BODY, ground_z=0.45)  # robot on a platform
    v = check_hand_pose(pose((0.8, 0.0, 0.46), pitch_deg=90), raised)
    assert not v.ok and "0.010 m above the ground" in v.reason


def test_pregrasp_is_checked_too() -> None:
    # A grasp from below the horizontal, just allowed at the grasp, but its pre-grasp backs off
    # 0.15 m down-and-back: below ground when the grasp is near the floor with x pointing up.
    g = pose((0.8, 0.0, 0.06), pitch_deg=-25)
    limits = ReachabilityLimits(max_approach_elevation_deg=30)
    assert check_hand_pose(g, PLACED, limits).ok
    v = check_grasp(g, PLACED, limits, pregrasp_m=0.15)
    assert not v.ok and v.reason.startswith("pre-grasp")


def test_choose_first_that_passes_and_refuse_with_all_reasons() -> None:
    far = pose((3.0, 0.0, 0.5))
    below = pose((0.8, 0.0, 0.5), pitch_deg=-90)
    ok = pose((0.9, 0.1, 0.5), pitch_deg=90)
    index, verdicts = choose_grasp(np.stack([far, below, ok, far]), PLACED)
    assert index == 2
    assert [v.ok for v in verdicts] == [False, False, True]
    with pytest.raises(GraspRefused) as info:
        choose_grasp(np.stack([far, below]), PLACED)
    assert len(info.value.reasons) == 2
    assert "#0: grasp 3.000 m from the body > max 1.3 m" in str(
        info.value
    ) and "#1: grasp approach points 90.0 deg up" in str(info.value)
    with pytest.raises(GraspRefused, match="no grasps offered"):
        choose_grasp(np.zeros((0, 4, 4)), PLACED)


def test_limits_are_validated_and_configurable() -> None:
    with pytest.raises(InvalidInput, match="min_distance_from_body_m"):
        ReachabilityLimits(min_distance_from_body_m=2.0, max_distance_from_body_m=1.0)
    with pytest.raises(InvalidInput, match="unknown reachability limits"):
        ReachabilityLimits.from_dict({"reach": 1.0})
    strict = ReachabilityLimits.from_dict({"max_distance_from_body_m": 0.6})
    assert check_hand_pose(pose((0.8, 0.0, 0.5)), PLACED, SPOT_LIMITS).ok
    assert not check_hand_pose(pose((0.8, 0.0, 0.5)), PLACED, strict).ok
