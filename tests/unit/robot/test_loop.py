"""The whole simulated loop against a real gRPC server: stream, pick, pre-grasp, grasp, close."""

from __future__ import annotations

import numpy as np
import pytest
from bar_planner import BAR_ID, RestartableServer
from bosdyn.api import robot_command_pb2
from google.protobuf import json_format
from scipy.spatial.transform import Rotation

from sqgrasp.robot.client import GraspPlannerClient
from sqgrasp.robot.loop import LoopConfig, LoopReport, run_robot_loop, run_sim_loop
from sqgrasp.robot.safety import GraspRefused, ReachabilityLimits
from sqgrasp.robot.sim import SimulatedArm, SimulatedSpot, spot_ready_pose
from sqgrasp.robot.spot import GraspMotion

BODY = np.eye(4)
BODY[2, 3] = 0.52


def bar_pose(x: float, yaw_deg: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    t[:3, 3] = (x, 0.1, 0.0)
    return t


@pytest.mark.parametrize("yaw_deg", [0.0, 60.0])
def test_sim_loop_reaches_the_chosen_grasp(bar_server: RestartableServer, yaw_deg: float) -> None:
    sim = SimulatedArm(spot_ready_pose(BODY), world_from_body=BODY.copy())
    with GraspPlannerClient(bar_server.address) as client, client.stream(BAR_ID, k=5) as stream:
        report = run_sim_loop(
            stream,
            sim,
            bar_pose(1.0, yaw_deg),
            LoopConfig(settle_ticks=5, motion=GraspMotion(pregrasp_m=0.15)),
        )
    assert report.position_error_m <= 0.005
    assert report.rotation_error_deg <= 2.0
    out = report.to_json()
    assert out["answers"] == report.answers > 5
    assert 0 < out["p50_ms"] <= out["p99_ms"]
    assert len(out["commands"]) == 4
    cmds = [json_format.ParseDict(c, robot_command_pb2.RobotCommand()) for c in out["commands"]]
    assert cmds[0].synchronized_command.gripper_command.HasField("claw_gripper_command")
    assert cmds[2].synchronized_command.arm_command.arm_cartesian_command.root_frame_name == "odom"
    # The simulated gripper ended closed, having consumed exactly these commands.
    assert sim.gripper_open == pytest.approx(0.0)
    assert sim.received == cmds


def test_sim_loop_skips_refused_grasps_and_refuses_when_none_pass(
    bar_server: RestartableServer,
) -> None:
    with GraspPlannerClient(bar_server.address) as client, client.stream(BAR_ID, k=5) as stream:
        # Hand held under the bar's middle, pointing up: the nearest grasp is the one from
        # below, which the orientation limit refuses; a later one is chosen instead.
        hand = np.eye(4)
        hand[:3, :3] = Rotation.from_euler("y", -90, degrees=True).as_matrix()
        hand[:3, 3] = (1.0, 0.1, 0.3)
        sim = SimulatedArm(hand, world_from_body=BODY.copy())
        report = run_sim_loop(stream, sim, bar_pose(1.0, 0.0), LoopConfig(settle_ticks=2))
        assert report.chosen_index >= 1
        assert "approach points 90.0 deg up" in report.verdicts[0].reason
        assert report.position_error_m <= 0.005
        # Too strict a reach: every grasp is refused, with the reason, and nothing is sent.
        sim2 = SimulatedArm(spot_ready_pose(BODY), world_from_body=BODY.copy())
        strict = LoopConfig(settle_ticks=2, limits=ReachabilityLimits(max_distance_from_body_m=0.5))
        with pytest.raises(GraspRefused, match="from the body > max 0.5 m"):
            run_sim_loop(stream, sim2, bar_pose(1.0, 0.0), strict)
        assert sim2.received == []


def test_robot_loop_executes_through_the_robot_interface(bar_server: RestartableServer) -> None:
    # run_robot_loop is the real-robot path; SimulatedSpot puts the simulated arm behind the
    # same interface as SpotRobot (world_from_hand, placement, execute), so it runs end to end.
    sim = SimulatedArm(spot_ready_pose(BODY), world_from_body=BODY.copy())
    with GraspPlannerClient(bar_server.address) as client, client.stream(BAR_ID, k=5) as stream:

        def loop(execute: bool) -> LoopReport:
            robot, world_from_bar = SimulatedSpot(sim), bar_pose(1.0, 20.0)
            config = LoopConfig(settle_ticks=3)
            return run_robot_loop(stream, robot, world_from_bar, config, 1000.0, execute)

        dry = loop(execute=False)
        assert sim.received == [] and np.isnan(dry.position_error_m)
        assert dry.to_json()["position_error_m"] is None  # JSON has no NaN
        report = loop(execute=True)
    assert [c.name for c in report.commands] == ["open", "pregrasp", "grasp", "close"]
    assert sim.received == [c.command for c in report.commands]
    np.testing.assert_allclose(report.world_from_grasp, dry.world_from_grasp, atol=1e-12)
    assert report.position_error_m <= 0.005 and report.rotation_error_deg <= 2.0
    assert report.answers == 3 and len(report.latencies_s) == 3
