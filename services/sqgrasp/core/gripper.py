"""Parametric parallel-jaw gripper, in the grasp frame.

Grasp frame (Spot hand convention): origin at the palm centre between the finger bases;
+x the approach direction (from the palm toward the object); z the jaw closing axis;
y = z x x. Fingers run from x = 0 to x = finger_length, their inner faces at z = +-opening/2.
The palm sits behind the origin (x < 0) and the wrist behind the palm.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInput

FloatArray = NDArray[np.float64]

# Every gripper dimension lies in [MIN_DIMENSION_M, MAX_DIMENSION_M]: below 1 mm a jaw,
# finger or palm is not a physical part (a 2e-313 m finger made the collision boxes
# degenerate and was planned anyway); above 2 m it is no hand a mobile manipulator carries.
MIN_DIMENSION_M = 1e-3
MAX_DIMENSION_M = 2.0


@dataclass(frozen=True)
class GripperSpec:
    """All lengths in metres."""

    name: str
    opening: float  # W: distance between the jaws' inner faces, fully open
    finger_length: float  # L: along +x from the palm
    finger_thickness: float  # T: finger extent along y
    finger_width: float  # finger extent along z (jaw thickness)
    palm_depth: float  # palm extent along -x behind the origin
    palm_thickness: float  # palm extent along y
    wrist_length: float  # wrist extent along -x behind the palm
    wrist_radius: float  # half-size of the (square) wrist section

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if k == "name":
                continue
            if isinstance(v, bool) or not (
                isinstance(v, (int, float))
                and np.isfinite(v)
                and MIN_DIMENSION_M <= v <= MAX_DIMENSION_M
            ):
                raise InvalidInput(
                    f"gripper.{k} must be in [{MIN_DIMENSION_M}, {MAX_DIMENSION_M}] m, got {v!r}"
                )

    def boxes(self) -> list[tuple[str, FloatArray, FloatArray]]:
        """Solid parts as (name, centre (3,), full extents (3,)) in the grasp frame [m]."""
        w, ll, t, fw = self.opening, self.finger_length, self.finger_thickness, self.finger_width
        zf = w / 2 + fw / 2
        palm_z = w + 2 * fw
        return [
            ("finger_pos", np.array([ll / 2, 0.0, zf]), np.array([ll, t, fw])),
            ("finger_neg", np.array([ll / 2, 0.0, -zf]), np.array([ll, t, fw])),
            (
                "palm",
                np.array([-self.palm_depth / 2, 0.0, 0.0]),
                np.array([self.palm_depth, self.palm_thickness, palm_z]),
            ),
            (
                "wrist",
                np.array([-self.palm_depth - self.wrist_length / 2, 0.0, 0.0]),
                np.array([self.wrist_length, 2 * self.wrist_radius, 2 * self.wrist_radius]),
            ),
        ]

    def closing_region(self) -> tuple[FloatArray, FloatArray]:
        """(lower (3,), upper (3,)) corners of the box between the jaws, grasp frame [m]."""
        return (
            np.array([0.0, -self.finger_thickness / 2, -self.opening / 2]),
            np.array([self.finger_length, self.finger_thickness / 2, self.opening / 2]),
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# The paper's Spot values (W = L = 0.09 m, T = 0.089 m); palm/wrist sizes approximate the
# Spot arm's gripper body behind the finger bases.
SPOT = GripperSpec(
    name="spot",
    opening=0.09,
    finger_length=0.09,
    finger_thickness=0.089,
    finger_width=0.012,
    palm_depth=0.05,
    palm_thickness=0.089,
    wrist_length=0.09,
    wrist_radius=0.045,
)
# Franka Emika Panda hand: 80 mm stroke, ~54 mm fingers, ~20 mm finger pads.
PANDA = GripperSpec(
    name="panda",
    opening=0.08,
    finger_length=0.054,
    finger_thickness=0.02,
    finger_width=0.012,
    palm_depth=0.066,
    palm_thickness=0.06,
    wrist_length=0.1,
    wrist_radius=0.04,
)
PRESETS: dict[str, GripperSpec] = {g.name: g for g in (SPOT, PANDA)}


def gripper_from_name(name: str) -> GripperSpec:
    try:
        return PRESETS[name]
    except KeyError:
        raise InvalidInput(f"unknown gripper preset {name!r}; known: {sorted(PRESETS)}") from None


def gripper_from_dict(d: dict[str, Any]) -> GripperSpec:
    """A preset name plus optional overrides, or full dimensions."""
    base = gripper_from_name(d["name"]) if d.get("name") in PRESETS else None
    fields = dict(base.to_dict()) if base else {"name": d.get("name") or "custom"}
    unknown = set(d) - set(GripperSpec.__dataclass_fields__)
    if unknown:
        raise InvalidInput(f"unknown gripper fields {sorted(unknown)}")
    fields.update({k: v for k, v in d.items() if v is not None})
    try:
        return GripperSpec(**fields)
    except TypeError as err:
        raise InvalidInput(f"gripper spec incomplete: {err}") from None
