"""A small simulated Spot arm that consumes the same ``RobotCommand`` protos as the robot.

It reads the arm Cartesian pose target (root frame, ``root_tform_task``, last trajectory point,
quaternion by field name) and the claw gripper target from each command, then moves a simulated
hand toward the target at bounded linear and angular speed, one fixed-rate tick at a time. Near
the target the motion becomes a first-order approach (a tracking controller), so the hand
converges rather than jumping: a step is done when the hand is within ``arrived``'s
tolerance (1 mm, 0.2 degrees by default), never exactly on the target. With
``follow_arm_command`` the body steps after the hand when it reaches further than
``follow_distance_m``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from bosdyn.api import robot_command_pb2
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from ..core.errors import FailedPrecondition, InvalidInput
from ..core.transforms import check_transform, rotation_angle
from .frames import ODOM_FRAME_NAME, matrix_from_se3
from .safety import RobotPlacement

FloatArray = NDArray[np.float64]

# Spot's claw: 0 rad closed, -pi/2 rad fully open (RobotCommandBuilder's open/close angles).
CLAW_OPEN_ANGLE = -np.pi / 2


@dataclass
class SimulatedArm:
    """State and limits of the simulated arm; all poses in ``frame_name`` [m].

    Attributes
    ----------
    world_from_hand : (4, 4) float
    world_from_body : (4, 4) float
    ground_z : float
    rate_hz : float
        Tick rate at which the hand pose is published [Hz].
    max_speed_m_s, max_angular_speed_rad_s, gripper_speed : float
        Speed limits (gripper in open fraction per second).
    gain : float
        First-order tracking gain near the target [1/s].
    """

    world_from_hand: FloatArray
    world_from_body: FloatArray = field(default_factory=lambda: np.eye(4))
    ground_z: float = 0.0
    frame_name: str = ODOM_FRAME_NAME
    rate_hz: float = 50.0
    max_speed_m_s: float = 0.5
    max_angular_speed_rad_s: float = 1.5
    gripper_speed: float = 2.0
    gain: float = 8.0
    follow_distance_m: float = 0.9
    gripper_open: float = 0.0
    time_s: float = 0.0
    target_hand: FloatArray | None = None
    target_gripper: float | None = None
    follow_arm: bool = False
    received: list[robot_command_pb2.RobotCommand] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.world_from_hand = check_transform(self.world_from_hand, name="world_from_hand").copy()
        self.world_from_body = check_transform(self.world_from_body, name="world_from_body").copy()
        if not self.rate_hz > 0:
            raise InvalidInput(f"rate_hz must be > 0, got {self.rate_hz}")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    def placement(self) -> RobotPlacement:
        return RobotPlacement(world_from_body=self.world_from_body.copy(), ground_z=self.ground_z)

    # --- commands -------------------------------------------------------------------------

    def send(self, command: robot_command_pb2.RobotCommand) -> None:
        """Accept a command the way the robot does: only the filled parts override."""
        if command.HasField("full_body_command"):
            if command.full_body_command.HasField("stop_request"):
                self.target_hand = None
                self.follow_arm = False
                self.received.append(command)
                return
            raise InvalidInput("the simulated arm takes synchronized commands or a stop")
        if not command.HasField("synchronized_command"):
            raise InvalidInput("empty RobotCommand")
        sync = command.synchronized_command
        if sync.HasField("arm_command"):
            self.target_hand = self._arm_target(sync.arm_command)
        if sync.HasField("gripper_command"):
            self.target_gripper = self._gripper_target(sync.gripper_command)
        if sync.HasField("mobility_command"):
            self.follow_arm = sync.mobility_command.HasField("follow_arm_request")
        self.received.append(command)

    def _arm_target(self, arm: object) -> FloatArray:
        if not arm.HasField("arm_cartesian_command"):
            raise InvalidInput("the simulated arm only executes arm Cartesian commands")
        cart = arm.arm_cartesian_command
        if cart.root_frame_name != self.frame_name:
            raise InvalidInput(
                f"arm target in frame {cart.root_frame_name!r}; the simulation "
                f"runs in {self.frame_name!r}"
            )
        if cart.HasField("wrist_tform_tool"):
            raise InvalidInput("the simulated arm has no tool frame: leave wrist_tform_tool unset")
        points = cart.pose_trajectory_in_task.points
        if not points:
            raise InvalidInput("arm Cartesian command without trajectory points")
        root_from_task = (
            matrix_from_se3(cart.root_tform_task) if cart.HasField("root_tform_task") else np.eye(4)
        )
        return root_from_task @ matrix_from_se3(points[-1].pose)

    @staticmethod
    def _gripper_target(gripper: object) -> float:
        if not gripper.HasField("claw_gripper_command"):
            raise InvalidInput("the simulated arm has a claw gripper only")
        points = gripper.claw_gripper_command.trajectory.points
        if not points:
            raise InvalidInput("claw gripper command without trajectory points")
        return float(np.clip(points[-1].point / CLAW_OPEN_ANGLE, 0.0, 1.0))

    # --- motion ---------------------------------------------------------------------------

    def step(self) -> None:
        """Advance one tick of ``1 / rate_hz`` seconds."""
        dt = self.dt
        if self.target_hand is not None:
            self.world_from_hand = _move_toward(
                self.world_from_hand,
                self.target_hand,
                self.max_speed_m_s * dt,
                self.max_angular_speed_rad_s * dt,
                self.gain * dt,
            )
        if self.target_gripper is not None:
            delta = self.target_gripper - self.gripper_open
            lim = self.gripper_speed * dt
            self.gripper_open += float(np.clip(delta, -lim, lim))
        if self.follow_arm:
            self._body_follows()
        self.time_s += dt

    def _body_follows(self) -> None:
        offset = self.world_from_hand[:2, 3] - self.world_from_body[:2, 3]
        dist = float(np.linalg.norm(offset))
        if dist > self.follow_distance_m:
            step = min(dist - self.follow_distance_m, self.max_speed_m_s * self.dt)
            self.world_from_body[:2, 3] += step * offset / dist

    def arm_error(self) -> tuple[float, float]:
        """(position [m], rotation [rad]) from the hand to its target; zeros without one."""
        if self.target_hand is None:
            return 0.0, 0.0
        pos = float(np.linalg.norm(self.target_hand[:3, 3] - self.world_from_hand[:3, 3]))
        rot = float(rotation_angle(self.world_from_hand[:3, :3].T @ self.target_hand[:3, :3]))
        return pos, rot

    def arrived(self, pos_tol_m: float = 1e-3, rot_tol_rad: float = np.radians(0.2)) -> bool:
        pos, rot = self.arm_error()
        gripper_done = (
            self.target_gripper is None or abs(self.target_gripper - self.gripper_open) < 1e-6
        )
        return pos <= pos_tol_m and rot <= rot_tol_rad and gripper_done


def _move_toward(
    current: FloatArray, target: FloatArray, max_step_m: float, max_step_rad: float, fraction: float
) -> FloatArray:
    """One tick of bounded-speed, first-order motion from ``current`` toward ``target``."""
    out = current.copy()
    delta = target[:3, 3] - current[:3, 3]
    dist = float(np.linalg.norm(delta))
    step = min(max_step_m, dist * min(fraction, 1.0))
    out[:3, 3] = target[:3, 3] if step >= dist else current[:3, 3] + delta * (step / dist)
    angle = float(rotation_angle(current[:3, :3].T @ target[:3, :3]))
    if angle > 0.0:
        turn = min(max_step_rad, angle * min(fraction, 1.0))
        if turn >= angle:
            out[:3, :3] = target[:3, :3]
        else:
            rots = Rotation.from_matrix(np.stack([current[:3, :3], target[:3, :3]]))
            out[:3, :3] = Slerp([0.0, 1.0], rots)(turn / angle).as_matrix()
    return out


def spot_ready_pose(world_from_body: ArrayLike) -> FloatArray:
    """The hand of Spot's 'ready' arm pose: ~0.6 m ahead of and 0.2 m above the body origin."""
    body_from_hand = np.eye(4)
    body_from_hand[:3, 3] = (0.6, 0.0, 0.2)
    return check_transform(world_from_body, name="world_from_body") @ body_from_hand


# Spot's body origin stands about this high above the ground (body frame at the hips' centre).
SPOT_STANDING_BODY_HEIGHT_M = 0.52


def spot_standing_body(ground_z: float = 0.0) -> FloatArray:
    """``world_from_body`` of a Spot standing level at the world origin, facing +x."""
    body = np.eye(4)
    body[2, 3] = ground_z + SPOT_STANDING_BODY_HEIGHT_M
    return body


class SimulatedSpot:
    """``SimulatedArm`` behind ``spot.SpotRobot``'s interface, for ``loop.run_robot_loop``.

    ``execute`` runs each step to arrival the way ``SpotRobot.execute`` blocks on the robot;
    the hand pose is not streamed meanwhile (as on the real robot path).
    """

    def __init__(self, sim: SimulatedArm, max_ticks_per_step: int = 2000) -> None:
        self.sim = sim
        self.frame_name = sim.frame_name
        self.max_ticks_per_step = max_ticks_per_step

    def world_from_hand(self) -> FloatArray:
        return self.sim.world_from_hand.copy()

    def placement(self) -> RobotPlacement:
        return self.sim.placement()

    def execute(self, steps: list) -> dict[str, FloatArray]:  # list[spot.SpotCommand]
        hands: dict[str, FloatArray] = {}
        for step in steps:
            self.sim.send(step.command)
            for _ in range(self.max_ticks_per_step):
                if self.sim.arrived():
                    break
                self.sim.step()
            else:
                raise FailedPrecondition(
                    f"simulated arm did not finish {step.name!r} in {self.max_ticks_per_step} ticks"
                )
            hands[step.name] = self.world_from_hand()
        return hands

    def close(self) -> None:
        """Nothing to release (the real robot returns its lease here)."""
