"""Spot command protos: content equals the grasp after frame conversion, in the right order."""

from __future__ import annotations

import numpy as np
import pytest
from bosdyn.api import robot_command_pb2
from google.protobuf import json_format, text_format
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import FailedPrecondition, InvalidInput
from sqgrasp.robot.frames import matrix_from_se3, world_from_hand_for_grasp
from sqgrasp.robot.spot import GraspMotion, credentials_from_env, grasp_commands

CLAW_OPEN = -np.pi / 2


def a_grasp() -> np.ndarray:
    g = np.eye(4)
    g[:3, :3] = Rotation.from_euler("zyx", [30, 50, -20], degrees=True).as_matrix()
    g[:3, 3] = (1.1, -0.2, 0.4)
    return g


def arm_target(cmd: robot_command_pb2.RobotCommand) -> tuple[str, np.ndarray]:
    cart = cmd.synchronized_command.arm_command.arm_cartesian_command
    return cart.root_frame_name, matrix_from_se3(cart.pose_trajectory_in_task.points[-1].pose)


def claw_point(cmd: robot_command_pb2.RobotCommand) -> float:
    return cmd.synchronized_command.gripper_command.claw_gripper_command.trajectory.points[-1].point


def test_sequence_opens_first_moves_pregrasp_then_grasp_then_closes() -> None:
    g = a_grasp()
    steps = grasp_commands(g, GraspMotion(pregrasp_m=0.15))
    assert [s.name for s in steps] == ["open", "pregrasp", "grasp", "close"]
    open_cmd, pre, grasp, close = (s.command for s in steps)
    # Gripper open before any arm motion, closed after; the gripper steps move no arm.
    assert claw_point(open_cmd) == pytest.approx(CLAW_OPEN, abs=1e-4)
    assert not open_cmd.synchronized_command.HasField("arm_command")
    assert claw_point(close) == 0.0
    assert not close.synchronized_command.HasField("arm_command")
    # Arm moves carry no gripper part (so the gripper stays open) and follow the arm.
    for cmd in (pre, grasp):
        assert not cmd.synchronized_command.HasField("gripper_command")
        assert cmd.synchronized_command.mobility_command.HasField("follow_arm_request")
    frame, grasp_target = arm_target(grasp)
    assert frame == "odom"
    np.testing.assert_allclose(grasp_target, world_from_hand_for_grasp(g), atol=1e-12)
    frame, pre_target = arm_target(pre)
    assert frame == "odom"
    np.testing.assert_allclose(pre_target[:3, :3], g[:3, :3], atol=1e-12)
    backoff = g[:3, 3] - pre_target[:3, 3]
    np.testing.assert_allclose(backoff, 0.15 * g[:3, 0], atol=1e-12)  # along the approach axis
    assert steps[2].world_from_hand is not None
    np.testing.assert_allclose(steps[2].world_from_hand, grasp_target, atol=1e-12)


def test_back_off_returns_to_pregrasp_without_touching_the_gripper() -> None:
    steps = grasp_commands(
        a_grasp(), GraspMotion(after="back_off", frame_name="vision", follow_arm=False)
    )
    assert [s.name for s in steps] == ["open", "pregrasp", "grasp", "close", "back_off"]
    back = steps[-1].command
    assert not back.synchronized_command.HasField("gripper_command")
    assert not back.synchronized_command.HasField("mobility_command")
    frame, target = arm_target(back)
    assert frame == "vision"
    np.testing.assert_allclose(target, arm_target(steps[1].command)[1], atol=1e-12)


def test_roll_twin_nearer_the_hand_is_commanded() -> None:
    g = np.eye(4)
    g[:3, 3] = (1.0, 0.0, 0.5)
    hand = np.eye(4)
    hand[:3, :3] = Rotation.from_euler("x", 160, degrees=True).as_matrix()
    _, target = arm_target(grasp_commands(g, world_from_hand_now=hand)[2].command)
    np.testing.assert_allclose(target[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_commands_print_as_text_and_round_trip_as_proto3_json() -> None:
    for step in grasp_commands(a_grasp()):
        text = step.to_text()
        assert text_format.Parse(text, robot_command_pb2.RobotCommand()) == step.command
        data = step.to_json()
        assert "synchronizedCommand" in data
        assert json_format.ParseDict(data, robot_command_pb2.RobotCommand()) == step.command


def test_motion_validation() -> None:
    with pytest.raises(InvalidInput, match="frame_name"):
        GraspMotion(frame_name="body")
    with pytest.raises(InvalidInput, match="pregrasp_m"):
        GraspMotion(pregrasp_m=-0.1)
    with pytest.raises(InvalidInput, match="after"):
        GraspMotion(after="dance")  # type: ignore[arg-type]


def test_real_robot_needs_credentials_from_the_environment() -> None:
    with pytest.raises(FailedPrecondition, match="BOSDYN_CLIENT_USERNAME"):
        credentials_from_env({})
    assert credentials_from_env({"BOSDYN_CLIENT_USERNAME": "u", "BOSDYN_CLIENT_PASSWORD": "p"}) == (
        "u",
        "p",
    )
