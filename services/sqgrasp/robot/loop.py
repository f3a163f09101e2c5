"""The whole robot loop: stream, pick, pre-grasp, grasp, close — simulated, dry or on a Spot.

Every tick the hand pose is published into the stream and its answer awaited (the robot's
control rate is the stream's rate). After ``settle_ticks`` answers the first of the k nearest
grasps that passes the safety checks is chosen (``pick_grasp``) and turned into Spot commands.

- ``run_sim_loop`` executes them on ``sim.SimulatedArm``, which keeps publishing its pose into
  the stream while it moves;
- ``plan_dry_run`` stops after the pick: the commands are only built (``--dry-run``);
- ``run_robot_loop`` sends them to a connected ``spot.SpotRobot`` and waits for each.

The report holds the per-answer latency, the commands (proto3 JSON) and the hand's error
against the chosen grasp at the moment the gripper closed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import FailedPrecondition
from ..core.transforms import grasp_rotation_distance, invert_transform
from .answers import Answer
from .camera import pose_error
from .frames import world_from_gripper_of_hand
from .safety import SPOT_LIMITS, ReachabilityLimits, RobotPlacement, Verdict, choose_grasp
from .sim import SimulatedArm
from .spot import GraspMotion, SpotCommand, grasp_commands

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


class PoseStream(Protocol):
    def query(
        self,
        world_from_hand: ArrayLike,
        world_from_object: ArrayLike | None = None,
        timeout: float | None = None,
    ) -> Answer: ...


class Robot(Protocol):
    """What ``run_robot_loop`` needs: ``spot.SpotRobot`` or ``sim.SimulatedSpot``."""

    def world_from_hand(self) -> FloatArray: ...

    def placement(self) -> RobotPlacement: ...

    def execute(self, steps: list[SpotCommand]) -> dict[str, FloatArray]: ...


@dataclass(frozen=True)
class LoopConfig:
    """Parameters of the simulated loop.

    Attributes
    ----------
    settle_ticks : int
        Answers streamed (hand at rest) before a grasp is picked.
    max_ticks_per_step : int
        Give up on a command after this many ticks (the arm did not arrive).
    realtime : bool
        Sleep to keep ``sim.rate_hz``; off, the loop runs as fast as the answers come.
    """

    settle_ticks: int = 10
    max_ticks_per_step: int = 2000
    motion: GraspMotion = field(default_factory=GraspMotion)
    limits: ReachabilityLimits = SPOT_LIMITS
    realtime: bool = False


@dataclass
class LoopReport:
    answers: int = 0
    latencies_s: list[float] = field(default_factory=list)
    chosen_index: int = -1
    verdicts: list[Verdict] = field(default_factory=list)
    world_from_grasp: FloatArray | None = None
    commands: list[SpotCommand] = field(default_factory=list)
    world_from_hand_at_close: FloatArray | None = None
    position_error_m: float = float("nan")
    rotation_error_deg: float = float("nan")
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    # With the camera (run_camera_sim_loop): each Locate's round trip [ms], the refusals,
    # the estimate's error against the simulation's truth, and the hand at close against
    # the chosen grasp on the TRUE object (what a real grasp would meet).
    locate_ms: list[float] = field(default_factory=list)
    locate_refusals: list[str] = field(default_factory=list)
    inliers: int = 0
    pose_error_m: float = float("nan")
    pose_error_deg: float = float("nan")
    true_grasp_error_m: float = float("nan")
    true_grasp_error_deg: float = float("nan")

    def counted(self, answer: Answer) -> Answer:
        """``answer``, counted among the loop's answers with its latency."""
        self.answers += 1
        self.latencies_s.append(answer.latency_s)
        return answer

    def latency_ms(self, percentile: float) -> float | None:
        """A percentile of the per-answer latency [ms]; None before any answer."""
        if not self.latencies_s:
            return None
        return float(np.percentile(np.asarray(self.latencies_s) * 1e3, percentile))

    def to_json(self) -> dict[str, Any]:
        """The issue's JSON: answers, p50/p99 [ms], errors and each command as proto3 JSON.

        Errors are null when nothing was executed (a dry run): JSON has no NaN.
        """
        return {
            "answers": self.answers,
            "p50_ms": self.latency_ms(50),
            "p99_ms": self.latency_ms(99),
            "position_error_m": _finite_or_none(self.position_error_m),
            "rotation_error_deg": _finite_or_none(self.rotation_error_deg),
            "chosen_index": self.chosen_index,
            "refusals": [v.reason for v in self.verdicts if not v.ok],
            "sim_seconds": self.sim_seconds,
            "wall_seconds": self.wall_seconds,
            "commands": [c.to_json() for c in self.commands],
            **(self._camera_json() if self.locate_ms or self.locate_refusals else {}),
        }

    def _camera_json(self) -> dict[str, Any]:
        return {
            "locate_ms": self.locate_ms[0] if self.locate_ms else None,
            "locate_ms_all": self.locate_ms,
            "locate_refusals": self.locate_refusals,
            "inliers": self.inliers,
            "pose_error_m": _finite_or_none(self.pose_error_m),
            "pose_error_deg": _finite_or_none(self.pose_error_deg),
            "true_grasp_error_m": _finite_or_none(self.true_grasp_error_m),
            "true_grasp_error_deg": _finite_or_none(self.true_grasp_error_deg),
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def pick_grasp(
    ans: Answer,
    placement: RobotPlacement,
    world_from_hand: ArrayLike,
    config: LoopConfig,
    report: LoopReport,
) -> None:
    """Choose the first of the answer's grasps that passes safety; build its commands.

    Fills ``report.chosen_index``, ``verdicts``, ``world_from_grasp`` and ``commands``.

    Raises
    ------
    FailedPrecondition
        The answer holds no grasp.
    GraspRefused
        No offered grasp passed the safety checks (nothing is built, nothing sent).
    """
    if not ans.grasps:
        raise FailedPrecondition("the service returned no grasp for the current pose")
    index, report.verdicts = choose_grasp(
        ans.world_from_grasps, placement, config.limits, config.motion.pregrasp_m
    )
    report.chosen_index = index
    report.world_from_grasp = ans.world_from_grasps[index]
    report.commands = grasp_commands(report.world_from_grasp, config.motion, world_from_hand)
    log.info("chose grasp #%d of %d (%s)", index, len(ans.grasps), report.verdicts[-1].reason)


def _hand_error(report: LoopReport) -> None:
    """Position [m] and rotation [deg] of the gripper at close against the chosen grasp."""
    assert report.world_from_hand_at_close is not None and report.world_from_grasp is not None
    grasp_of_hand = world_from_gripper_of_hand(report.world_from_hand_at_close)
    report.position_error_m = float(
        np.linalg.norm(grasp_of_hand[:3, 3] - report.world_from_grasp[:3, 3])
    )
    report.rotation_error_deg = float(
        np.degrees(grasp_rotation_distance(grasp_of_hand[:3, :3], report.world_from_grasp[:3, :3]))
    )


def _sim_ticker(
    stream: PoseStream,
    sim: SimulatedArm,
    world_from_object: ArrayLike | Callable[[], ArrayLike],
    config: LoopConfig,
    report: LoopReport,
) -> Any:
    """One tick: publish the hand pose (and the object's, a fixed pose or a callable that
    gives the current estimate), await the answer, step the arm."""
    if callable(world_from_object):
        object_pose = world_from_object
    else:
        obj = np.asanyarray(world_from_object, dtype=np.float64)

        def object_pose() -> Any:
            return obj

    def tick() -> Answer:
        t0 = time.perf_counter()
        ans = report.counted(stream.query(sim.world_from_hand, object_pose()))
        sim.step()
        if config.realtime:
            time.sleep(max(0.0, sim.dt - (time.perf_counter() - t0)))
        return ans

    return tick


def _settle(tick: Any, config: LoopConfig) -> Answer:
    ans = None
    for _ in range(max(1, config.settle_ticks)):
        ans = tick()
    assert ans is not None
    return ans


def plan_dry_run(
    stream: PoseStream,
    sim: SimulatedArm,
    world_from_object: ArrayLike,
    config: LoopConfig = LoopConfig(),
) -> LoopReport:
    """Stream from ``sim``'s pose (which stays put: nothing is sent), pick, build the commands."""
    report = LoopReport()
    t_wall = time.perf_counter()
    hold = SimulatedArm(
        sim.world_from_hand,
        world_from_body=sim.world_from_body,
        ground_z=sim.ground_z,
        frame_name=sim.frame_name,
        rate_hz=sim.rate_hz,
    )
    ans = _settle(_sim_ticker(stream, hold, world_from_object, config, report), config)
    pick_grasp(ans, hold.placement(), hold.world_from_hand, config, report)
    report.sim_seconds = hold.time_s
    report.wall_seconds = time.perf_counter() - t_wall
    return report


def run_sim_loop(
    stream: PoseStream,
    sim: SimulatedArm,
    world_from_object: ArrayLike,
    config: LoopConfig = LoopConfig(),
) -> LoopReport:
    """Run stream -> pick -> pre-grasp -> grasp -> close on ``sim``; see the module docstring.

    Raises
    ------
    GraspRefused
        No offered grasp passed the safety checks.
    FailedPrecondition
        The service returned no grasp, or the arm did not arrive in time.
    """
    report = LoopReport()
    t_wall = time.perf_counter()
    tick = _sim_ticker(stream, sim, world_from_object, config, report)
    ans = _settle(tick, config)
    pick_grasp(ans, sim.placement(), sim.world_from_hand, config, report)
    _execute_on_sim(tick, sim, config, report)
    report.wall_seconds = time.perf_counter() - t_wall
    return report


def _execute_on_sim(tick: Any, sim: SimulatedArm, config: LoopConfig, report: LoopReport) -> None:
    """Send the report's commands one by one, ticking until the arm arrives; the errors."""
    for step in report.commands:
        sim.send(step.command)
        for _ in range(config.max_ticks_per_step):
            if sim.arrived():
                break
            tick()
        else:
            raise FailedPrecondition(
                f"simulated arm did not finish {step.name!r} in "
                f"{config.max_ticks_per_step} ticks (error {sim.arm_error()})"
            )
        if step.name == "close":
            report.world_from_hand_at_close = sim.world_from_hand.copy()

    _hand_error(report)
    report.sim_seconds = sim.time_s


@dataclass(frozen=True)
class Relocalise:
    """When a new frame's pose replaces the one in use.

    every_ticks : a new frame every so many answers while the hand rests before the pick.
    moved_m, moved_deg : the new pose differs by more: the object moved, take it.
    max_frames : frames tried for the first pose before giving up.
    Otherwise the pose with more PnP inliers (the higher confidence) is kept, so a frame
    whose confidence dropped does not replace a better one.
    """

    every_ticks: int = 5
    moved_m: float = 0.02
    moved_deg: float = 3.0
    max_frames: int = 3


def keep_pose(current: Any, new: Any, policy: Relocalise) -> tuple[Any, str]:
    """(the Located to use, why) of the one in use (or None) and a new one."""
    if current is None:
        return new, "first pose"
    dt, dr = pose_error(new.world_from_object, current.world_from_object)
    if dt > policy.moved_m or dr > policy.moved_deg:
        return new, f"object moved ({dt * 100:.1f} cm, {dr:.1f} deg)"
    if new.inliers > current.inliers:
        return new, f"more confident ({new.inliers} inliers, was {current.inliers})"
    return current, f"kept ({current.inliers} inliers; the new frame gave {new.inliers})"


def run_camera_sim_loop(
    locator: Any,
    object_id: str,
    stream: PoseStream,
    sim: SimulatedArm,
    camera: Any,
    config: LoopConfig = LoopConfig(),
    policy: Relocalise = Relocalise(),
) -> LoopReport:
    """The loop driven by images: hand-camera frame -> ``locator.locate`` (the service's
    Locate) -> the nearest-grasp stream with that pose -> pick -> Spot commands -> arm.

    ``camera.capture(world_from_hand)`` gives a ``CameraFrame``; the simulation's truth
    (``camera.world_from_object``) is read only to report the errors. While the hand rests
    before the pick, a frame every ``policy.every_ticks`` answers re-localises the object
    (:func:`keep_pose`). FailedPrecondition when no frame gives a reliable pose.
    """
    report = LoopReport()
    t_wall = time.perf_counter()
    state: dict[str, Any] = {"located": None}

    def look() -> None:
        try:
            new = locator.locate(object_id, camera.capture(sim.world_from_hand))
        except FailedPrecondition as err:
            report.locate_refusals.append(str(err))
            return
        report.locate_ms.append(1e3 * new.latency_s)
        state["located"], why = keep_pose(state["located"], new, policy)
        log.info("locate: %d inliers, %.0f ms: %s", new.inliers, 1e3 * new.latency_s, why)

    for _ in range(policy.max_frames):
        look()
        if state["located"] is not None:
            break
    if state["located"] is None:
        raise FailedPrecondition(
            f"no reliable pose of {object_id} in {policy.max_frames} frames: "
            f"{report.locate_refusals[-1]}"
        )
    tick = _sim_ticker(stream, sim, lambda: state["located"].world_from_object, config, report)
    ans = None
    for i in range(max(1, config.settle_ticks)):
        if i and i % policy.every_ticks == 0:
            look()
        ans = tick()
    assert ans is not None
    located = state["located"]
    pick_grasp(ans, sim.placement(), sim.world_from_hand, config, report)
    _execute_on_sim(tick, sim, config, report)

    truth = camera.world_from_object
    report.inliers = located.inliers
    report.pose_error_m, report.pose_error_deg = pose_error(located.world_from_object, truth)
    assert report.world_from_grasp is not None and report.world_from_hand_at_close is not None
    true_grasp = truth @ invert_transform(located.world_from_object) @ report.world_from_grasp
    hand = world_from_gripper_of_hand(report.world_from_hand_at_close)
    report.true_grasp_error_m = float(np.linalg.norm(hand[:3, 3] - true_grasp[:3, 3]))
    report.true_grasp_error_deg = float(
        np.degrees(grasp_rotation_distance(hand[:3, :3], true_grasp[:3, :3]))
    )
    report.wall_seconds = time.perf_counter() - t_wall
    return report


def run_robot_loop(
    stream: PoseStream,
    robot: Robot,
    world_from_object: ArrayLike,
    config: LoopConfig = LoopConfig(),
    rate_hz: float = 20.0,
    execute: bool = True,
) -> LoopReport:
    """The loop on a connected Spot: its hand pose (odom/vision) streams at ``rate_hz``.

    With ``execute`` the commands are sent and each waited for (``SpotRobot.execute``); without,
    it is a dry run on the real robot's poses and nothing is sent.
    """
    report = LoopReport()
    obj = np.asanyarray(world_from_object, dtype=np.float64)
    t_wall = time.perf_counter()

    def tick() -> Answer:
        t0 = time.perf_counter()
        ans = report.counted(stream.query(robot.world_from_hand(), obj))
        time.sleep(max(0.0, 1.0 / rate_hz - (time.perf_counter() - t0)))
        return ans

    ans = _settle(tick, config)
    pick_grasp(ans, robot.placement(), ans.world_from_hand, config, report)
    if execute:
        hands = robot.execute(report.commands)
        report.world_from_hand_at_close = hands["close"]
        _hand_error(report)
    report.wall_seconds = time.perf_counter() - t_wall
    return report
