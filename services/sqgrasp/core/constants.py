"""Tolerances and defaults of the core, each with the reason for its value."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    # Below this a length is treated as zero (metres). Far below any gripper or voxel size.
    zero: float = 1e-12
    # The one tolerance of every rotation a caller gives (core.transforms): a quaternion's norm
    # may be off 1, and a rotation matrix's max |R^T R - I| off 0, by this much. float32
    # rounding is ~1e-7 and four printed decimals ~1e-4; a hand-typed or misordered value is
    # off by far more.
    rotation: float = 1e-3
    # Smallest superquadric exponent used in powers: eps -> 0 makes |x|^(2/eps) overflow.
    min_epsilon: float = 0.01
    # Floor of the inside-outside value before F^(-eps1/2): avoids division by zero at the centre.
    min_inside_outside: float = 1e-3


tol = Tolerances()

# SDF samples per axis unless a caller asks otherwise: the reference's 100 (every interface's
# default: pipeline.DecomposeParams, the engine, the wire's 0, the CLI, the evaluation).
DEFAULT_RESOLUTION = 100

# The most grasps one nearest query answers: a robot picks one of a handful; more is a client
# bug or a scraping loop (the engine, the wire and the CLI share it).
MAX_K = 100

# Mesh intake limits: anything outside is rejected before work starts.
MAX_MESH_EXTENT_M = 50.0  # larger than any object a mobile manipulator grasps
MIN_MESH_EXTENT_M = 1e-3  # 1 mm: smaller means a wrong unit scale
#: Up axes an uploaded mesh file may name (core.mesh_frame turns it to the object's +z).
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")
MAX_MESH_FACES = 5_000_000  # ~0.5 GB of arrays; beyond that use a decimated mesh
MAX_MESH_BYTES = 512 * 1024 * 1024
# Metres per file unit an upload may give: micrometres to 1000 km files. Beyond them the
# extent bounds above would need coordinates float32 files cannot hold.
MIN_MESH_SCALE, MAX_MESH_SCALE = 1e-6, 1e6
# SDF samples per axis: below 8 no superquadric fits; 512^3 float64 samples are 1 GiB.
MIN_RESOLUTION, MAX_RESOLUTION = 8, 512

# Pose intake: a position component beyond this is a unit or parsing error (10 km: far beyond
# any arm's workspace or odometry frame), and would overflow the query's squared distances.
MAX_POSITION_M = 1e4
