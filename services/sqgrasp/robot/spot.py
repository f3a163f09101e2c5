"""Spot adapter: a chosen grasp -> the ``RobotCommand`` sequence that executes it.

The sequence (``grasp_commands``):

1. ``open``      claw gripper fully open (before any arm motion);
2. ``pregrasp``  arm Cartesian pose command to the grasp backed off by ``pregrasp_m`` along the
                 approach axis, in a world frame (odom/vision), with ``follow_arm_command`` so
                 the body walks after the hand when the object is beyond the arm's reach;
3. ``grasp``     the same to the grasp pose itself (a straight approach along hand x);
4. ``close``     claw gripper closed;
5. ``back_off``  optional: the hand returns to the pre-grasp pose holding the object (for
                 pulling); ``hold`` sends nothing more and the arm holds its last target.

Synchronized commands only override what they fill in, so the gripper stays open through the
arm moves and closed through the back-off. Hand targets are built from the grasp through
``frames.HAND_FROM_GRASP`` and written with ``frames.se3_from_matrix`` (quaternion by field
name). ``SpotRobot`` sends the same protos to a real robot; ``sim.SimulatedArm`` consumes them.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from bosdyn.api import robot_command_pb2
from bosdyn.client.robot_command import RobotCommandBuilder
from google.protobuf import json_format, text_format
from numpy.typing import ArrayLike, NDArray

from ..core.errors import FailedPrecondition, InvalidInput
from ..core.transforms import check_transform
from .connection import ServiceUnavailable
from .frames import (
    BODY_FRAME_NAME,
    HAND_FRAME_NAME,
    ODOM_FRAME_NAME,
    WORLD_FRAMES,
    offset_along_approach,
    roll_twin_nearest,
    se3_from_matrix,
    world_from_hand_for_grasp,
)
from .safety import RobotPlacement

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

After = Literal["hold", "back_off"]


@dataclass(frozen=True)
class GraspMotion:
    """How a grasp is executed.

    Attributes
    ----------
    pregrasp_m : float
        Back-off of the pre-grasp pose along -x of the grasp [m].
    frame_name : str
        World frame of the arm targets: ``odom`` (default) or ``vision``.
    pregrasp_seconds, grasp_seconds : float
        Trajectory durations requested for the two arm moves [s].
    follow_arm : bool
        Add ``follow_arm_command`` so the body follows the hand (large objects).
    after : "hold" or "back_off"
    """

    pregrasp_m: float = 0.15
    frame_name: str = ODOM_FRAME_NAME
    pregrasp_seconds: float = 4.0
    grasp_seconds: float = 2.0
    follow_arm: bool = True
    after: After = "hold"

    def __post_init__(self) -> None:
        if self.frame_name not in WORLD_FRAMES:
            raise InvalidInput(f"frame_name must be one of {WORLD_FRAMES}, got {self.frame_name!r}")
        if not (np.isfinite(self.pregrasp_m) and 0.0 <= self.pregrasp_m <= 0.5):
            raise InvalidInput(f"pregrasp_m must be in [0, 0.5] m, got {self.pregrasp_m!r}")
        if not (self.pregrasp_seconds > 0 and self.grasp_seconds > 0):
            raise InvalidInput("trajectory durations must be > 0 s")
        if self.after not in ("hold", "back_off"):
            raise InvalidInput(f"after must be 'hold' or 'back_off', got {self.after!r}")


@dataclass(frozen=True)
class SpotCommand:
    """One step of the sequence.

    Attributes
    ----------
    name : str
        open, pregrasp, grasp, close or back_off.
    command : bosdyn.api.RobotCommand
    world_from_hand : (4, 4) float or None
        The hand target of an arm step (None for gripper steps).
    gripper_open : float or None
        Target opening fraction of a gripper step (1 open, 0 closed).
    """

    name: str
    command: robot_command_pb2.RobotCommand
    world_from_hand: FloatArray | None = None
    gripper_open: float | None = None

    def to_text(self) -> str:
        return text_format.MessageToString(self.command)

    def to_json(self) -> dict[str, Any]:
        """The command as proto3 JSON (camelCase field names)."""
        return json_format.MessageToDict(self.command)


def arm_pose_command(
    world_from_hand: ArrayLike, motion: GraspMotion, seconds: float
) -> robot_command_pb2.RobotCommand:
    """Arm Cartesian command to one hand pose in ``motion.frame_name`` (+ body follow)."""
    pose = se3_from_matrix(world_from_hand)
    arm = RobotCommandBuilder.arm_pose_command_from_pose(pose, motion.frame_name, seconds=seconds)
    if motion.follow_arm:
        return RobotCommandBuilder.build_synchro_command(
            RobotCommandBuilder.follow_arm_command(), arm
        )
    return arm


def grasp_commands(
    world_from_grasp: ArrayLike,
    motion: GraspMotion = GraspMotion(),
    world_from_hand_now: ArrayLike | None = None,
) -> list[SpotCommand]:
    """The command sequence for one grasp (see the module docstring).

    Parameters
    ----------
    world_from_grasp : (4, 4) float
        The chosen grasp in ``motion.frame_name`` [m].
    world_from_hand_now : (4, 4) float, optional
        The current hand pose; when given, the grasp's 180-degree roll twin nearer to it is
        commanded (the same grasp, less wrist rotation).
    """
    grasp = check_transform(world_from_grasp, name="world_from_grasp")
    if world_from_hand_now is not None:
        grasp = roll_twin_nearest(grasp, world_from_hand_now)
    grasp_hand = world_from_hand_for_grasp(grasp)
    pre_hand = world_from_hand_for_grasp(offset_along_approach(grasp, motion.pregrasp_m))
    steps = [
        SpotCommand("open", RobotCommandBuilder.claw_gripper_open_command(), gripper_open=1.0),
        SpotCommand(
            "pregrasp",
            arm_pose_command(pre_hand, motion, motion.pregrasp_seconds),
            world_from_hand=pre_hand,
        ),
        SpotCommand(
            "grasp",
            arm_pose_command(grasp_hand, motion, motion.grasp_seconds),
            world_from_hand=grasp_hand,
        ),
        SpotCommand("close", RobotCommandBuilder.claw_gripper_close_command(), gripper_open=0.0),
    ]
    if motion.after == "back_off":
        steps.append(
            SpotCommand(
                "back_off",
                arm_pose_command(pre_hand, motion, motion.grasp_seconds),
                world_from_hand=pre_hand,
            )
        )
    return steps


# --- a real robot ---------------------------------------------------------------------------


def credentials_from_env(environ: dict[str, str] | None = None) -> tuple[str, str]:
    """Spot credentials from ``BOSDYN_CLIENT_USERNAME`` / ``BOSDYN_CLIENT_PASSWORD``.

    They are read from the environment only; never put them in a file in the repository.
    """
    env = os.environ if environ is None else environ
    user = env.get("BOSDYN_CLIENT_USERNAME", "")
    password = env.get("BOSDYN_CLIENT_PASSWORD", "")
    if not user or not password:
        raise FailedPrecondition(
            "set BOSDYN_CLIENT_USERNAME and BOSDYN_CLIENT_PASSWORD to command a real robot"
        )
    return user, password


SPOT_PORT = 443  # the robot's secure gRPC port


def split_robot_address(address: str) -> tuple[str, int]:
    """``host`` or ``host:port`` -> (host, port); the port defaults to Spot's 443."""
    host, sep, port = address.rpartition(":")
    if not sep:
        host, port = address, str(SPOT_PORT)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InvalidInput(f"robot address must be host or host:port, got {address!r}")
    return host, int(port)


class SpotRobot:
    """A connected Spot with an arm: poses in, ``RobotCommand`` protos out.

    Connecting authenticates with credentials from the environment (never from a file), waits
    for time sync and checks the arm. With ``take_control`` (not for a dry run, which only reads
    poses) it also checks the e-stop, takes the lease (kept alive), powers on and stands.

    Raises
    ------
    FailedPrecondition
        No credentials in the environment; no arm; e-stopped.
    ServiceUnavailable
        The robot did not answer (or refused the credentials); the message says which.
    """

    def __init__(
        self,
        address: str,
        frame_name: str = ODOM_FRAME_NAME,
        take_control: bool = True,
        environ: dict[str, str] | None = None,
        timeout_s: float = 10.0,
    ) -> None:
        # Imported here: only a real robot needs the SDK's networking stack.
        import bosdyn.client
        from bosdyn.client.exceptions import Error as BosdynError
        from bosdyn.client.robot_command import RobotCommandClient
        from bosdyn.client.robot_state import RobotStateClient

        if frame_name not in WORLD_FRAMES:
            raise InvalidInput(f"frame_name must be one of {WORLD_FRAMES}, got {frame_name!r}")
        host, port = split_robot_address(address)
        user, password = credentials_from_env(environ)
        self.address = f"{host}:{port}"
        self.frame_name = frame_name
        self._keepalive: Any = None
        sdk = bosdyn.client.create_standard_sdk("sqgrasp-robot")
        self.robot = sdk.create_robot(host)
        if port != SPOT_PORT:
            self.robot.update_secure_channel_port(port)
        try:
            self.robot.authenticate(user, password, timeout=timeout_s)
            self.robot.time_sync.wait_for_sync(timeout_sec=timeout_s)
            if not self.robot.has_arm(timeout=timeout_s):
                raise FailedPrecondition(f"robot {self.address} has no arm")
            self.state_client = self.robot.ensure_client(RobotStateClient.default_service_name)
            self.command_client = self.robot.ensure_client(RobotCommandClient.default_service_name)
            if take_control:
                self._take_control()
        except BosdynError as err:
            raise ServiceUnavailable(
                f"Spot at {self.address} did not answer: {type(err).__name__}: {err}"
            ) from None

    def _take_control(self) -> None:
        from bosdyn.client.lease import LeaseClient, LeaseKeepAlive
        from bosdyn.client.robot_command import blocking_stand

        if self.robot.is_estopped():
            raise FailedPrecondition(f"robot {self.address} is e-stopped; release the e-stop first")
        lease_client = self.robot.ensure_client(LeaseClient.default_service_name)
        self._keepalive = LeaseKeepAlive(lease_client, must_acquire=True, return_at_exit=True)
        self.robot.power_on(timeout_sec=20)
        blocking_stand(self.command_client, timeout_sec=10)

    def _state(self) -> Any:
        return self.state_client.get_robot_state()

    def world_from(self, frame: str, state: Any = None) -> FloatArray:
        """(4, 4) pose of a robot frame (``hand``, ``body``, ...) in ``frame_name`` [m]."""
        from bosdyn.client.frame_helpers import get_a_tform_b

        snapshot = (state or self._state()).kinematic_state.transforms_snapshot
        return get_a_tform_b(snapshot, self.frame_name, frame).to_matrix()

    def world_from_hand(self) -> FloatArray:
        return self.world_from(HAND_FRAME_NAME)

    def placement(self) -> RobotPlacement:
        """Body pose and ground height (the lowest foot) in ``frame_name``."""
        state = self._state()
        world_from_body = self.world_from(BODY_FRAME_NAME, state)
        feet = [f.foot_position_rt_body for f in state.foot_state]
        if not feet:
            raise FailedPrecondition(f"robot {self.address} reports no foot positions")
        feet_body = np.array([[f.x, f.y, f.z, 1.0] for f in feet])
        ground_z = float(np.min((world_from_body @ feet_body.T)[2]))
        return RobotPlacement(world_from_body=world_from_body, ground_z=ground_z)

    def execute(
        self, steps: list[SpotCommand], arm_timeout_s: float = 30.0, gripper_wait_s: float = 1.0
    ) -> dict[str, FloatArray]:
        """Send each step and wait for it (arm: until it arrives; gripper: a fixed wait).

        Returns the hand pose in ``frame_name`` after each step, by step name.
        """
        from bosdyn.client.robot_command import block_until_arm_arrives

        hands: dict[str, FloatArray] = {}
        for step in steps:
            log.info("spot: %s", step.name)
            cmd_id = self.command_client.robot_command(step.command)
            if step.world_from_hand is not None:
                if not block_until_arm_arrives(self.command_client, cmd_id, arm_timeout_s):
                    raise FailedPrecondition(
                        f"arm did not reach the {step.name} pose in {arm_timeout_s} s"
                    )
            else:
                time.sleep(gripper_wait_s)
            hands[step.name] = self.world_from_hand()
        return hands

    def close(self) -> None:
        if self._keepalive is not None:
            self._keepalive.shutdown()
            self._keepalive = None
