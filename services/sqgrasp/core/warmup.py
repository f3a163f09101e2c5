"""Load or build the compiled-kernel cache before the first real request.

The SDF, Marching Primitives, refinement and query kernels are numba functions cached on disk
(in a folder named by the core's source, ``core._numba_cache``). A fresh checkout or
container compiles them on first use (the README gives the time on 2 cores), which a client
would otherwise see as its first decomposition call: a 20 s deadline ran out in CI. With the
cache present this takes well under a second (loading it). ``scripts/bootstrap.sh`` runs it once after installing.

Run: ``.venv/bin/python -m sqgrasp.core.warmup``.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def warm_up() -> float:
    """Run every compiled kernel once on a small chair of boxes: its SDF at 32^3, MP, the
    refinement of several SQs, a nearest-grasp query, and winding numbers at its vertices
    (the SDF's hole fallback, which an intact mesh never reaches); returns the seconds taken."""
    from . import pipeline
    from ._sdf_winding import build_winding_tree, winding_numbers
    from .gripper import SPOT
    from .shapes import box_chair

    t0 = time.perf_counter()
    chair = box_chair()
    parts = pipeline.decompose(chair, pipeline.DecomposeParams(resolution=32))
    grasps = pipeline.plan_grasps(chair, parts.sdf, parts.superquadrics, SPOT)
    if grasps.valid.any():
        pipeline.make_query_index(grasps, parts.superquadrics).query(np.eye(4), k=5)
    tri = np.asarray(chair.vertices)[np.asarray(chair.faces)]
    lo, extent = chair.bounds[0], float(np.max(chair.extents))
    winding_numbers(build_winding_tree(tri, lo, extent, extent / 8), np.asarray(chair.vertices))
    return time.perf_counter() - t0


def load_query_kernels() -> float:
    """Load (or compile) the nearest-query kernels alone, by one query on a one-grasp index
    of a unit sphere: what a grasp replica needs before it reports SERVING (~0.1-0.5 s from
    the cache, no decomposition). Returns the seconds taken."""
    from .grasp_query import NearestGraspIndex
    from .grasp_set import GraspSet
    from .superquadric import Superquadric

    t0 = time.perf_counter()
    sphere = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), np.eye(4))
    grasps = GraspSet(np.eye(4)[None], np.zeros(1, np.int64), np.ones(1, bool), ["ok"], "spot")
    NearestGraspIndex(grasps, [sphere]).query(np.eye(4), k=1)
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.stdout.write(f"compiled kernels ready in {warm_up():.1f} s\n")
