"""``sqgrasp robot`` against a real gRPC server (the bar planner): sim JSON, dry-run text, and
the real-robot paths that need no robot: credentials from the environment, a robot that does
not answer, and the arguments it refuses."""

from __future__ import annotations

import json
import re
from collections.abc import Callable

import numpy as np
import pytest
from bar_planner import BAR_ID, RestartableServer, free_port
from bosdyn.api import robot_command_pb2
from google.protobuf import json_format, text_format
from scipy.spatial.transform import Rotation

from sqgrasp.cli import main
from sqgrasp.core.errors import FailedPrecondition, InvalidInput
from sqgrasp.robot.cli import object_on_the_ground
from sqgrasp.robot.connection import ServiceUnavailable
from sqgrasp.robot.frames import matrix_from_se3
from sqgrasp.robot.spot import SpotRobot, split_robot_address

# The bar at 1 m ahead of the body, turned 30 degrees: 'x y z qw qx qy qz'.
_Q = Rotation.from_euler("z", 30, degrees=True).as_quat(scalar_first=True)
BAR_POSE = f"1.0 0.1 0.0 {_Q[0]} {_Q[1]} {_Q[2]} {_Q[3]}"
RunOnBar = Callable[..., tuple[int, str, str]]  # sqgrasp robot ARGS... -> (rc, stdout, stderr)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(["robot", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture
def on_bar(bar_server: RestartableServer, capsys: pytest.CaptureFixture[str]) -> RunOnBar:
    """``run`` with these arguments on the bar object of the bar server, placed at BAR_POSE."""

    def run_on_bar(*argv: str) -> tuple[int, str, str]:
        where = ["--address", bar_server.address, "--world-from-object", BAR_POSE]
        return run(capsys, "--object", BAR_ID, *where, *argv)

    return run_on_bar


def arm_target(cmd: robot_command_pb2.RobotCommand) -> np.ndarray:
    cart = cmd.synchronized_command.arm_command.arm_cartesian_command
    return matrix_from_se3(cart.pose_trajectory_in_task.points[-1].pose)


def test_sim_json_is_one_object_with_the_issue_keys(on_bar: RunOnBar) -> None:
    rc, out, _ = on_bar(
        "--sim", "--fast", "--json", "--k", "3", "--rate", "100", "--pregrasp", "0.12"
    )
    assert rc == 0
    report = json.loads(out)  # exactly one JSON document
    assert {
        "answers",
        "p50_ms",
        "p99_ms",
        "position_error_m",
        "rotation_error_deg",
        "commands",
    } <= set(report)
    assert report["answers"] > 10 and 0 < report["p50_ms"] <= report["p99_ms"]
    assert report["position_error_m"] <= 0.005 and report["rotation_error_deg"] <= 2.0
    cmds = [json_format.ParseDict(c, robot_command_pb2.RobotCommand()) for c in report["commands"]]
    pre, grasp = arm_target(cmds[1]), arm_target(cmds[2])
    np.testing.assert_allclose(grasp[:3, 3] - pre[:3, 3], 0.12 * grasp[:3, 0], atol=1e-9)


def test_dry_run_prints_parseable_protobuf_text(on_bar: RunOnBar) -> None:
    rc, out, _ = on_bar("--dry-run", "--after", "back_off", "--frame", "vision")
    assert rc == 0
    names = re.findall(r"^# step \d/5: (\w+)$", out, flags=re.MULTILINE)
    assert names == ["open", "pregrasp", "grasp", "close", "back_off"]
    blocks = re.split(r"^# step \d/5: \w+\n", out, flags=re.MULTILINE)[1:]
    cmds = [text_format.Parse(b, robot_command_pb2.RobotCommand()) for b in blocks]
    assert cmds[0].synchronized_command.gripper_command.HasField("claw_gripper_command")
    for c in cmds[1:3]:
        assert c.synchronized_command.arm_command.arm_cartesian_command.root_frame_name == "vision"
        assert c.synchronized_command.mobility_command.HasField("follow_arm_request")
    assert (
        cmds[3].synchronized_command.gripper_command.claw_gripper_command.trajectory.points[0].point
        == 0.0
    )
    assert "hand pose error" not in out  # nothing was executed, so no error to report


def test_cli_refuses_what_it_cannot_run(
    bar_server: RestartableServer, capsys: pytest.CaptureFixture[str], on_bar: RunOnBar
) -> None:
    rc, _, err = run(capsys, "--object", BAR_ID, "--address", bar_server.address)
    assert rc == 2 and "choose --sim, --dry-run or --robot" in err
    rc, _, err = run(capsys, "--sim", "--address", bar_server.address)
    assert rc == 2 and "--object ID" in err
    rc, _, err = run(capsys, "--robot", "spot.local", "--object", BAR_ID)
    assert rc == 2 and "--robot needs --world-from-object" in err
    # Every grasp refused by too strict a reach: a clear error, nothing printed as a result.
    rc, out, err = on_bar("--sim", "--fast", "--limits", '{"max_distance_from_body_m": 0.4}')
    assert rc == 2 and "every grasp refused" in err and out == ""
    for bad in (
        ["--limits", "[1]"],
        ["--limits", '{"reach": 1}'],
        ["--world-from-object", "1 2 3"],
        ["--sim", "--robot", "h"],
    ):
        with pytest.raises(SystemExit):
            main(["robot", "--object", BAR_ID, *bad])
    capsys.readouterr()


def test_real_robot_needs_credentials_from_the_environment(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("BOSDYN_CLIENT_USERNAME", raising=False)
    monkeypatch.delenv("BOSDYN_CLIENT_PASSWORD", raising=False)
    with pytest.raises(FailedPrecondition, match="BOSDYN_CLIENT_USERNAME"):
        SpotRobot("127.0.0.1")
    rc, _, err = run(
        capsys, "--robot", "127.0.0.1", "--object", BAR_ID, "--world-from-object", BAR_POSE
    )
    assert rc == 2 and "BOSDYN_CLIENT_USERNAME and BOSDYN_CLIENT_PASSWORD" in err


def test_a_robot_that_does_not_answer_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("BOSDYN_CLIENT_USERNAME", "operator")
    monkeypatch.setenv("BOSDYN_CLIENT_PASSWORD", "not-a-real-password")
    port = free_port()  # nothing listens there
    with pytest.raises(ServiceUnavailable, match=f"Spot at 127.0.0.1:{port} did not answer"):
        SpotRobot(f"127.0.0.1:{port}", timeout_s=2.0)
    rc, _, err = run(
        capsys,
        "--robot",
        f"127.0.0.1:{port}",
        "--dry-run",
        "--object",
        BAR_ID,
        "--world-from-object",
        BAR_POSE,
    )
    assert rc == 2 and "did not answer" in err
    assert "not-a-real-password" not in err  # the secret never reaches the output


def test_robot_address_parsing() -> None:
    assert split_robot_address("192.168.80.3") == ("192.168.80.3", 443)
    assert split_robot_address("spot.local:8443") == ("spot.local", 8443)
    for bad in ("spot:", ":443", "spot:http", "spot:70000"):
        with pytest.raises(InvalidInput, match="host or host:port"):
            split_robot_address(bad)


def test_object_on_the_ground_stands_ahead_of_the_body() -> None:
    body = np.eye(4)
    body[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()  # facing +y
    body[:3, 3] = (2.0, 1.0, 0.52)
    lo, hi = np.array([0.2, -0.1, -0.3]), np.array([0.6, 0.3, 0.5])
    t = object_on_the_ground(lo, hi, body, ground_z=0.1, distance_m=1.5)
    corners = (
        np.array(
            [[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        @ t.T
    )
    assert corners[:, 2].min() == pytest.approx(0.1)  # resting on the ground
    np.testing.assert_allclose(corners[:, :2].mean(axis=0), (2.0, 2.5), atol=1e-12)
    np.testing.assert_allclose(t[:3, 2], (0.0, 0.0, 1.0), atol=1e-12)  # upright, yaw only
    np.testing.assert_allclose(t[:3, 0], body[:3, 0], atol=1e-12)  # the body's heading
