"""Reachability checks run before any arm command, and the choice among the k nearest grasps.

A grasp is refused, with the reason, when its hand pose (or its pre-grasp pose) is too far from
the body, too near it, too low above the ground, too high, or when the approach would point the
gripper up more than the wrist tolerates. The limits are a parameter per robot; ``SPOT_LIMITS``
holds defaults for Spot with its arm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import FailedPrecondition, InvalidInput
from ..core.transforms import check_transform
from .frames import offset_along_approach, world_from_hand_for_grasp

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ReachabilityLimits:
    """Where the hand may be commanded, relative to the body and the ground.

    Attributes
    ----------
    max_distance_from_body_m : float
        Largest distance from the body origin to the hand target. The Spot arm reaches 0.984 m
        from its shoulder; with ``follow_arm_command`` the body steps toward the hand, so a
        target somewhat beyond the static reach is still executed.
    min_distance_from_body_m : float
        The hand must stay this far from the body origin (no target inside the body).
    min_height_above_ground_m : float
        Lowest allowed hand origin above the ground [m]; the fingers must not hit the floor.
    max_height_above_ground_m : float
        Highest allowed hand origin above the ground [m].
    max_approach_elevation_deg : float
        The approach axis (hand x) may point up by at most this angle above the horizontal
        (a Spot hand cannot grasp from underneath an object); pointing down is always allowed.
    """

    max_distance_from_body_m: float = 1.3
    min_distance_from_body_m: float = 0.3
    min_height_above_ground_m: float = 0.03
    max_height_above_ground_m: float = 1.5
    max_approach_elevation_deg: float = 30.0

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not np.isfinite(v):
                raise InvalidInput(f"reachability limit {k} must be finite, got {v!r}")
        if not 0.0 <= self.min_distance_from_body_m < self.max_distance_from_body_m:
            raise InvalidInput(
                "need 0 <= min_distance_from_body_m < max_distance_from_body_m, got "
                f"{self.min_distance_from_body_m} and {self.max_distance_from_body_m}"
            )
        if not self.min_height_above_ground_m < self.max_height_above_ground_m:
            raise InvalidInput(
                "need min_height_above_ground_m < max_height_above_ground_m, got "
                f"{self.min_height_above_ground_m} and {self.max_height_above_ground_m}"
            )
        if not -90.0 <= self.max_approach_elevation_deg <= 90.0:
            raise InvalidInput(
                f"max_approach_elevation_deg must be in [-90, 90], got {self.max_approach_elevation_deg}"
            )

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ReachabilityLimits:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise InvalidInput(f"unknown reachability limits {sorted(unknown)}")
        return cls(**{k: float(v) for k, v in d.items()})


SPOT_LIMITS = ReachabilityLimits()


@dataclass(frozen=True)
class RobotPlacement:
    """Where the robot is: its body pose and the ground height, in the world frame.

    Attributes
    ----------
    world_from_body : (4, 4) float
    ground_z : float
        Height of the ground in the world frame [m] (odom z of the feet when standing).
    """

    world_from_body: FloatArray = field(default_factory=lambda: np.eye(4))
    ground_z: float = 0.0


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reason: str


def check_hand_pose(
    world_from_hand: ArrayLike,
    placement: RobotPlacement,
    limits: ReachabilityLimits = SPOT_LIMITS,
    *,
    what: str = "hand",
) -> Verdict:
    """Is one commanded hand pose inside the limits? The reason names the limit and the value.

    Parameters
    ----------
    world_from_hand : (4, 4) float
        The hand pose to command [m].
    """
    t = check_transform(world_from_hand, name="world_from_hand")
    body = check_transform(placement.world_from_body, name="world_from_body")
    dist = float(np.linalg.norm(t[:3, 3] - body[:3, 3]))
    if dist > limits.max_distance_from_body_m:
        return Verdict(
            False, f"{what} {dist:.3f} m from the body > max {limits.max_distance_from_body_m} m"
        )
    if dist < limits.min_distance_from_body_m:
        return Verdict(
            False, f"{what} {dist:.3f} m from the body < min {limits.min_distance_from_body_m} m"
        )
    height = float(t[2, 3] - placement.ground_z)
    if height < limits.min_height_above_ground_m:
        return Verdict(
            False,
            f"{what} {height:.3f} m above the ground < min {limits.min_height_above_ground_m} m",
        )
    if height > limits.max_height_above_ground_m:
        return Verdict(
            False,
            f"{what} {height:.3f} m above the ground > max {limits.max_height_above_ground_m} m",
        )
    # World z is up in odom and vision: the elevation of the approach axis is asin(x_hand . z).
    elevation = float(np.degrees(np.arcsin(np.clip(t[2, 0], -1.0, 1.0))))
    if elevation > limits.max_approach_elevation_deg:
        return Verdict(
            False,
            f"{what} approach points {elevation:.1f} deg up > max "
            f"{limits.max_approach_elevation_deg} deg",
        )
    return Verdict(True, "reachable")


def check_grasp(
    world_from_grasp: ArrayLike,
    placement: RobotPlacement,
    limits: ReachabilityLimits = SPOT_LIMITS,
    pregrasp_m: float = 0.15,
) -> Verdict:
    """Both the grasp and its pre-grasp (backed off along -x) must be reachable."""
    grasp_hand = world_from_hand_for_grasp(world_from_grasp)
    v = check_hand_pose(grasp_hand, placement, limits, what="grasp")
    if not v.ok:
        return v
    pre_hand = world_from_hand_for_grasp(offset_along_approach(world_from_grasp, pregrasp_m))
    return check_hand_pose(pre_hand, placement, limits, what="pre-grasp")


class GraspRefused(FailedPrecondition):
    """None of the offered grasps passed the safety checks; ``reasons`` says why for each."""

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = reasons
        detail = "; ".join(f"#{i}: {r}" for i, r in enumerate(reasons)) or "no grasps offered"
        super().__init__(f"every grasp refused: {detail}")


def choose_grasp(
    world_from_grasps: ArrayLike,
    placement: RobotPlacement,
    limits: ReachabilityLimits = SPOT_LIMITS,
    pregrasp_m: float = 0.15,
) -> tuple[int, list[Verdict]]:
    """The first grasp, in the service's order (nearest first), that passes every check.

    Parameters
    ----------
    world_from_grasps : (k, 4, 4) float
        Candidate grasps, nearest first.

    Returns
    -------
    (index of the chosen grasp, the verdict of each grasp tried up to and including it)

    Raises
    ------
    GraspRefused
        When none passes; its message lists the reason of each.
    """
    grasps = np.asanyarray(world_from_grasps, dtype=np.float64).reshape(-1, 4, 4)
    verdicts: list[Verdict] = []
    for i, g in enumerate(grasps):
        v = check_grasp(g, placement, limits, pregrasp_m)
        verdicts.append(v)
        if v.ok:
            return i, verdicts
    raise GraspRefused([v.reason for v in verdicts])
