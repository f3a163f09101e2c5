"""The robot side against the REAL grasp service: ``sqgrasp serve`` as a subprocess on free
ports with a tmp store, a box post uploaded through the client, then ``sqgrasp robot --sim
--json`` as a second process; and a stream that survives the server being restarted."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import trimesh
from bosdyn.api import robot_command_pb2
from browser_kit import free_port
from google.protobuf import json_format
from grpc_health.v1 import health_pb2, health_pb2_grpc

from sqgrasp.core.transforms import grasp_rotation_distance
from sqgrasp.robot.cli import object_on_the_ground
from sqgrasp.robot.client import GraspPlannerClient, Superseded
from sqgrasp.robot.connection import BackoffPolicy, ConnectionConfig
from sqgrasp.robot.frames import matrix_from_se3, world_from_gripper_of_hand
from sqgrasp.robot.sim import spot_ready_pose, spot_standing_body

pytestmark = pytest.mark.integration

POST = (0.06, 0.06, 0.5)  # a vertical post [m]: thinner than the Spot jaws' 0.09 m opening
PREGRASP = 0.15


class ServeProcess:
    """``sqgrasp serve`` on fixed free ports and one store, so that a restart is the same service."""

    def __init__(self, store: Path, log: Path) -> None:
        self.grpc_port, self.http_port = free_port(), free_port()
        self.address = f"127.0.0.1:{self.grpc_port}"
        self.store, self.log = store, log
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        with self.log.open("ab") as log:
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "sqgrasp",
                    "serve",
                    "--store",
                    str(self.store),
                    "--grpc-port",
                    str(self.grpc_port),
                    "--http-port",
                    str(self.http_port),
                    "--grace",
                    "0.5",
                ],
                stdout=log,
                stderr=log,
            )
        with GraspPlannerClient(config=ConnectionConfig(address=self.address)) as client:
            health = health_pb2_grpc.HealthStub(client.channel)
            try:
                resp = health.Check(
                    health_pb2.HealthCheckRequest(), timeout=60, wait_for_ready=True
                )
            except Exception:
                self.stop()
                pytest.fail(f"sqgrasp serve did not start:\n{self.log.read_text()[-3000:]}")
            assert resp.status == health_pb2.HealthCheckResponse.SERVING

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=30)
        self.proc = None


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    d = tmp_path_factory.mktemp("robot-serve")
    srv = ServeProcess(d / "store", d / "serve.log")
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def post_id(service: ServeProcess) -> str:
    mesh = trimesh.creation.box(POST)
    with GraspPlannerClient(config=ConnectionConfig(address=service.address, timeout_s=60)) as c:
        # Uploaded and planned through the client, as a robot program would.
        return c.ensure_object(mesh_bytes=mesh.export(file_type="obj").encode(), file_type="obj")


def world_from_post() -> np.ndarray:
    """Where ``sqgrasp robot --sim`` puts it by default: on the ground 1 m ahead of the body."""
    lo, hi = -0.5 * np.array(POST), 0.5 * np.array(POST)
    return object_on_the_ground(lo, hi, spot_standing_body(), 0.0, 1.0)


def arm_target(cmd: robot_command_pb2.RobotCommand) -> tuple[str, np.ndarray]:
    cart = cmd.synchronized_command.arm_command.arm_cartesian_command
    return cart.root_frame_name, matrix_from_se3(cart.pose_trajectory_in_task.points[-1].pose)


def test_sim_loop_through_the_cli_reaches_the_grasp(service: ServeProcess, post_id: str) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "sqgrasp",
            "robot",
            "--sim",
            "--object",
            post_id,
            "--json",
            "--address",
            service.address,
            "--fast",
            "--pregrasp",
            str(PREGRASP),
            "--k",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["answers"] > 0
    assert 0 < report["p50_ms"] <= report["p99_ms"]
    assert report["position_error_m"] <= 0.005
    assert report["rotation_error_deg"] <= 2.0

    cmds = [json_format.ParseDict(c, robot_command_pb2.RobotCommand()) for c in report["commands"]]
    assert len(cmds) == 4
    open_cmd, pre, grasp, close = (c.synchronized_command for c in cmds)
    # Gripper open before any arm move, closed after; arm moves leave the gripper alone.
    assert open_cmd.gripper_command.claw_gripper_command.trajectory.points[-1].point < -1.5
    assert not open_cmd.HasField("arm_command")
    assert not pre.HasField("gripper_command") and not grasp.HasField("gripper_command")
    assert close.gripper_command.claw_gripper_command.trajectory.points[-1].point == 0.0
    assert not close.HasField("arm_command")
    # Pre-grasp: the grasp's orientation, backed off along its approach axis (hand x).
    frame_pre, world_from_pre = arm_target(cmds[1])
    frame_grasp, world_from_hand = arm_target(cmds[2])
    assert frame_pre == frame_grasp == "odom"
    assert pre.mobility_command.HasField("follow_arm_request")
    np.testing.assert_allclose(world_from_pre[:3, :3], world_from_hand[:3, :3], atol=1e-9)
    np.testing.assert_allclose(
        world_from_hand[:3, 3] - world_from_pre[:3, 3], PREGRASP * world_from_hand[:3, 0], atol=1e-9
    )

    # The commanded grasp is the service's own answer for the robot's start pose.
    with GraspPlannerClient(service.address) as client:
        ans = client.nearest(post_id, spot_ready_pose(spot_standing_body()), world_from_post(), k=5)
    chosen = ans.grasps[report["chosen_index"]].world_from_grasp
    commanded = world_from_gripper_of_hand(world_from_hand)
    np.testing.assert_allclose(commanded[:3, 3], chosen[:3, 3], atol=1e-9)
    assert grasp_rotation_distance(commanded[:3, :3], chosen[:3, :3]) < 1e-6  # or its roll twin


def hand_path(n: int) -> np.ndarray:
    """(n, 4, 4) hand poses sliding down beside the post, approach along +x toward it."""
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, 3] = np.stack([np.full(n, 0.75), np.zeros(n), np.linspace(0.45, 0.1, n)], axis=1)
    return out


def test_stream_resumes_with_fresh_answers_after_the_server_restarts(
    service: ServeProcess, post_id: str
) -> None:
    obj = world_from_post()
    hands = hand_path(7)
    config = ConnectionConfig(
        address=service.address,
        timeout_s=60,
        backoff=BackoffPolicy(initial_s=0.05, max_s=0.5, seed=3),
    )
    with GraspPlannerClient(config=config) as client:
        with client.stream(post_id, k=3) as stream:
            before = [stream.query(h, obj) for h in hands[:3]]
            service.stop()
            # Poses keep coming while the service is down; only the newest may be answered.
            during = [stream.submit(h, obj) for h in hands[3:5]]
            service.start()
            resumed = stream.get(during[-1], timeout=60)
            with pytest.raises(Superseded):
                stream.get(during[0], timeout=5)
            after = [stream.query(h, obj) for h in hands[5:]]
            assert stream.reconnects >= 1
        # Fresh answers: each is the (restarted) service's answer for exactly its own pose.
        for h, a in zip(hands[4:], [resumed, *after], strict=True):
            np.testing.assert_allclose(a.world_from_hand, h)
            ref = client.nearest(post_id, h, obj, k=3)
            np.testing.assert_allclose(a.world_from_grasps, ref.world_from_grasps, atol=1e-12)
    seqs = [a.seq for a in [*before, resumed, *after]]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert resumed.seq == during[-1]


@pytest.mark.slow
def test_image_driven_sim_loop_reaches_the_true_objects_grasp(service: ServeProcess) -> None:
    """``robot --sim --camera``: the object stands at a seeded pose the client is not told;
    hand-camera frames -> Locate -> nearest grasps -> Spot commands -> the simulated arm.
    Measured: pose error 1-3 mm / 0.1-0.4 deg, the hand within 3 mm / 0.4 deg of the true
    object's grasp. The first Locate renders the references (the slow part of this test)."""
    from sqgrasp.core.mesh_io import mesh_to_bytes
    from sqgrasp.core.shapes import box_chair

    with GraspPlannerClient(config=ConnectionConfig(address=service.address, timeout_s=120)) as c:
        chair_id = c.ensure_object(mesh_bytes=mesh_to_bytes(box_chair(), "ply"), file_type="ply")
    argv = [sys.executable, "-m", "sqgrasp", "robot", "--sim", "--camera", "--object", chair_id]
    argv += ["--store", str(service.store), "--address", service.address, "--fast", "--json"]
    # Colour only (depth over the wire is tested in tests/contract/test_locate.py).
    out = subprocess.run([*argv, "--seed", "1"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    assert report["locate_ms"] > 0 and report["inliers"] >= 15
    assert report["pose_error_m"] <= 0.01 and report["pose_error_deg"] <= 2.0, report
    assert report["true_grasp_error_m"] <= 0.01, report
    assert report["true_grasp_error_deg"] <= 3.0, report
    assert len(report["commands"]) == 4
    # Without --sim there is no camera to render from.
    bad = subprocess.run(
        [*argv[:4], "--dry-run", "--camera", "--object", chair_id], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--camera runs on the simulated arm" in bad.stderr
