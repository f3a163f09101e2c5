"""The object frame of an uploaded mesh: which file axis is up, and an optional rigid transform.

The services work in the object frame, z up (the viewer, the simulated robot and the demo's
gripper poses assume it). Many mesh files are y-up (OBJ and glTF convention; the shared
chairs are). An upload names the file's up axis and/or gives ``object_from_mesh``; the mesh
is stored already in the object frame, and both are recorded in its metadata.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .constants import UP_AXES
from .errors import InvalidInput
from .transforms import check_transform

# Rotations (3, 3) taking each file axis to +z: quarter turns about x or y (a half turn about
# x for -z), so the other axes stay axis-aligned and the frame stays right-handed.
_UP_ROTATIONS: dict[str, NDArray[np.float64]] = {
    "z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # +90 deg about x: y -> z
    "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),  # -90 deg about x: -y -> z
    "x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),  # -90 deg about y: x -> z
    "-x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),  # +90 deg about y: -x -> z
}


def object_from_mesh_transform(
    up_axis: str | None = None, object_from_mesh: ArrayLike | None = None
) -> NDArray[np.float64]:
    """The (4, 4) rigid transform taking mesh coordinates (metres) into the object frame.

    up_axis : the file's up axis (one of ``UP_AXES``; None or "" = z), turned to +z first.
    object_from_mesh : a (4, 4) rigid transform applied after that turn (None = identity).
    Raises InvalidInput naming the bad value.
    """
    axis = (up_axis or "z").strip().lower()
    if axis not in _UP_ROTATIONS:
        raise InvalidInput(f"up_axis must be one of {UP_AXES}, got {up_axis!r}")
    turn = np.eye(4)
    turn[:3, :3] = _UP_ROTATIONS[axis]
    if object_from_mesh is None:
        return turn
    return check_transform(object_from_mesh, name="object_from_mesh") @ turn


def is_identity(t: NDArray[np.float64]) -> bool:
    """True when ``t`` (4, 4) leaves every point where it is (to 1e-12)."""
    return bool(np.abs(np.asarray(t) - np.eye(4)).max() <= 1e-12)
