"""The whole robot loop on the simulated arm: stream, pick, pre-grasp, grasp, close.

Every tick the simulated hand pose is published into the stream and its answer awaited (the
robot's control rate is the stream's rate). After ``settle_ticks`` answers the first of the k
nearest grasps that passes the safety checks is chosen, turned into Spot commands and executed
on the simulation, which keeps publishing its pose while it moves. The report holds the
per-answer latency, the commands (proto3 JSON) and the hand's error against the chosen grasp at
the moment the gripper closed.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import FailedPrecondition
from ..core.transforms import grasp_rotation_distance
from .answers import Answer
from .frames import world_from_gripper_of_hand
from .safety import SPOT_LIMITS, ReachabilityLimits, Verdict, choose_grasp
from .sim import SimulatedArm
from .spot import GraspMotion, SpotCommand, grasp_commands

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


class PoseStream(Protocol):
    def query(self, world_from_hand: ArrayLike, world_from_object: ArrayLike | None = None,
              timeout: float | None = None) -> Answer: ...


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

    def to_json(self) -> dict[str, Any]:
        """The issue's JSON: answers, p50/p99 [ms], errors and each command as proto3 JSON."""
        lat = np.asarray(self.latencies_s) * 1e3
        return {
            "answers": self.answers,
            "p50_ms": float(np.percentile(lat, 50)) if lat.size else None,
            "p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
            "position_error_m": self.position_error_m,
            "rotation_error_deg": self.rotation_error_deg,
            "chosen_index": self.chosen_index,
            "refusals": [v.reason for v in self.verdicts if not v.ok],
            "sim_seconds": self.sim_seconds,
            "wall_seconds": self.wall_seconds,
            "commands": [c.to_json() for c in self.commands],
        }


def run_sim_loop(stream: PoseStream, sim: SimulatedArm, world_from_object: ArrayLike,
                 config: LoopConfig = LoopConfig()) -> LoopReport:
    """Run stream -> pick -> pre-grasp -> grasp -> close on ``sim``; see the module docstring.

    Raises
    ------
    GraspRefused
        No offered grasp passed the safety checks.
    FailedPrecondition
        The service returned no grasp, or the arm did not arrive in time.
    """
    report = LoopReport()
    obj = np.asanyarray(world_from_object, dtype=np.float64)
    t_wall = time.perf_counter()

    def tick() -> Answer:
        t0 = time.perf_counter()
        ans = stream.query(sim.world_from_hand, obj)
        report.answers += 1
        report.latencies_s.append(ans.latency_s)
        sim.step()
        if config.realtime:
            time.sleep(max(0.0, sim.dt - (time.perf_counter() - t0)))
        return ans

    ans = None
    for _ in range(max(1, config.settle_ticks)):
        ans = tick()
    assert ans is not None
    if not ans.grasps:
        raise FailedPrecondition("the service returned no grasp for the current pose")
    placement = sim.placement()
    index, report.verdicts = choose_grasp(ans.world_from_grasps, placement, config.limits,
                                          config.motion.pregrasp_m)
    report.chosen_index = index
    report.world_from_grasp = ans.world_from_grasps[index]
    report.commands = grasp_commands(report.world_from_grasp, config.motion, sim.world_from_hand)
    log.info("chose grasp #%d of %d (%s)", index, len(ans.grasps), report.verdicts[-1].reason)

    for step in report.commands:
        sim.send(step.command)
        for _ in range(config.max_ticks_per_step):
            if sim.arrived():
                break
            tick()
        else:
            raise FailedPrecondition(f"simulated arm did not finish {step.name!r} in "
                                     f"{config.max_ticks_per_step} ticks (error {sim.arm_error()})")
        if step.name == "close":
            report.world_from_hand_at_close = sim.world_from_hand.copy()

    hand = report.world_from_hand_at_close
    grasp_of_hand = world_from_gripper_of_hand(hand)
    report.position_error_m = float(np.linalg.norm(grasp_of_hand[:3, 3]
                                                   - report.world_from_grasp[:3, 3]))
    report.rotation_error_deg = float(np.degrees(grasp_rotation_distance(
        grasp_of_hand[:3, :3], report.world_from_grasp[:3, :3])))
    report.sim_seconds = sim.time_s
    report.wall_seconds = time.perf_counter() - t_wall
    return report
