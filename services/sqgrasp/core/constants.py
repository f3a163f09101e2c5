"""Tolerances and defaults of the core, each with the reason for its value."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    # Below this a length is treated as zero (metres). Far below any gripper or voxel size.
    zero: float = 1e-12
    # Quaternion norm deviation accepted on input before we call it "not a rotation".
    quaternion_norm: float = 1e-3
    # Smallest superquadric exponent used in powers: eps -> 0 makes |x|^(2/eps) overflow.
    min_epsilon: float = 0.01
    # Floor of the inside-outside value before F^(-eps1/2): avoids division by zero at the centre.
    min_inside_outside: float = 1e-3


tol = Tolerances()

# Mesh intake limits: anything outside is rejected before work starts.
MAX_MESH_EXTENT_M = 50.0  # larger than any object a mobile manipulator grasps
MIN_MESH_EXTENT_M = 1e-3  # 1 mm: smaller means a wrong unit scale
MAX_MESH_FACES = 5_000_000  # ~0.5 GB of arrays; beyond that use a decimated mesh
MAX_MESH_BYTES = 512 * 1024 * 1024
