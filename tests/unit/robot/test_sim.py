"""The simulated arm reads the same RobotCommand protos and moves at bounded speed."""

from __future__ import annotations

import numpy as np
import pytest
from bosdyn.client.robot_command import RobotCommandBuilder
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.transforms import rotation_angle
from sqgrasp.robot.frames import se3_from_matrix
from sqgrasp.robot.sim import SimulatedArm
from sqgrasp.robot.spot import GraspMotion, arm_pose_command


def target() -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("y", 80, degrees=True).as_matrix()
    t[:3, 3] = (1.0, 0.3, 0.4)
    return t


def test_hand_reaches_the_commanded_pose_at_bounded_speed() -> None:
    start = np.eye(4)
    start[:3, 3] = (0.6, 0.0, 0.7)
    sim = SimulatedArm(start.copy(), max_speed_m_s=0.5, max_angular_speed_rad_s=1.0, rate_hz=50)
    sim.send(arm_pose_command(target(), GraspMotion(), seconds=2.0))
    prev = sim.world_from_hand.copy()
    ticks = 0
    while not sim.arrived() and ticks < 1000:
        sim.step()
        ticks += 1
        step = np.linalg.norm(sim.world_from_hand[:3, 3] - prev[:3, 3])
        turn = rotation_angle(prev[:3, :3].T @ sim.world_from_hand[:3, :3])
        assert step <= 0.5 / 50 + 1e-12 and turn <= 1.0 / 50 + 1e-9
        prev = sim.world_from_hand.copy()
    assert sim.arrived()
    pos, rot = sim.arm_error()
    assert pos <= 1e-3 and rot <= np.radians(0.2)
    # The distance is 0.58 m at <= 0.5 m/s: it cannot have arrived in under 1.1 s.
    assert sim.time_s >= 0.58 / 0.5


def test_gripper_follows_claw_commands_and_body_follows_the_arm() -> None:
    start = np.eye(4)
    start[:3, 3] = (0.6, 0.0, 0.7)
    sim = SimulatedArm(start, follow_distance_m=0.9)
    sim.send(RobotCommandBuilder.claw_gripper_open_command())
    for _ in range(100):
        sim.step()
    assert sim.gripper_open == pytest.approx(1.0)
    far = np.eye(4)
    far[:3, 3] = (2.0, 0.0, 0.5)
    sim.send(arm_pose_command(far, GraspMotion(follow_arm=True), seconds=3.0))
    assert sim.follow_arm
    for _ in range(400):
        sim.step()
    assert sim.arrived()
    assert sim.world_from_body[0, 3] == pytest.approx(2.0 - 0.9, abs=1e-6)
    assert sim.gripper_open == pytest.approx(1.0)  # an arm command leaves the gripper alone
    sim.send(RobotCommandBuilder.claw_gripper_close_command())
    for _ in range(100):
        sim.step()
    assert sim.gripper_open == pytest.approx(0.0)


def test_commands_it_cannot_execute_are_refused() -> None:
    sim = SimulatedArm(np.eye(4))
    body_cmd = RobotCommandBuilder.arm_pose_command_from_pose(se3_from_matrix(target()), "body")
    with pytest.raises(InvalidInput, match="frame 'body'"):
        sim.send(body_cmd)
    joint = RobotCommandBuilder.arm_ready_command()
    with pytest.raises(InvalidInput, match="Cartesian"):
        sim.send(joint)
