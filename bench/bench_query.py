"""Nearest-grasp query latency (issue 2, paper Sec. IV-C last paragraph): p50/p99 for k = 10.

Object: the shared chair2 decomposed by ``sqgrasp.core.pipeline`` (SDF 100^3, Marching
Primitives defaults), candidates sampled and validated with the Spot gripper, then
``NearestGraspIndex`` built once. Queries: seeded gripper poses (uniform random rotation) at
0.05-1.5 m beyond the object's bounding sphere, i.e. from touching the chair to a robot
standing back. Baseline in the same run, interleaved pose by pose: a brute-force ranking of
*all* valid grasps by the same score (no SQ ordering, no answer objects), vectorised numpy.
Wall-clock and thread-CPU percentiles are both printed (see ``main``).

Run: ``.venv/bin/python bench/bench_query.py`` (or ``sqgrasp bench query``).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from sqgrasp.core import pipeline
from sqgrasp.core.grasp_query import DEFAULT_ROTATION_WEIGHT_M_PER_RAD, NearestGraspIndex
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.transforms import ROLL_180_ABOUT_X
from sqgrasp.evaluation.dataset import SHARED_DATA

DATA = SHARED_DATA  # the shared chairs, carried in the repository
N_QUERIES = 2000
K = 10


def gripper_poses(centre: np.ndarray, reach: float, n: int, seed: int) -> np.ndarray:
    """(n, 4, 4) seeded object_from_gripper poses around the object [m]."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    g = np.tile(np.eye(4), (n, 1, 1))
    g[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    g[:, :3, 3] = centre + d * (reach + rng.uniform(0.05, 1.5, n))[:, None]
    return g


def brute_force(
    positions: np.ndarray,
    rotations: np.ndarray,
    twins: np.ndarray,
    pose: np.ndarray,
    k: int,
    w: float,
) -> np.ndarray:
    """Indices of the k best valid grasps over the whole set by translation + w * angle.

    ``twins`` (the roll twins' rotations) are precomputed once, as the index does.
    """
    t = np.linalg.norm(positions - pose[:3, 3], axis=1)
    c1 = np.einsum("ij,nij->n", pose[:3, :3], rotations)
    c2 = np.einsum("ij,nij->n", pose[:3, :3], twins)
    ang = np.arccos(np.clip((np.maximum(c1, c2) - 1.0) * 0.5, -1.0, 1.0))
    score = t + w * ang
    best = np.argpartition(score, k)[:k] if len(score) > k else np.arange(len(score))
    return best[np.argsort(score[best], kind="stable")]


def percentiles(seconds: list[float]) -> tuple[float, float]:
    a = np.asarray(seconds) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main() -> None:
    mesh = load_mesh(DATA / "mp-chair2.obj")
    t0 = time.perf_counter()
    dec = pipeline.decompose(mesh)
    t1 = time.perf_counter()
    gs = pipeline.plan_grasps(mesh, dec.sdf, dec.superquadrics, SPOT)
    t2 = time.perf_counter()
    index = NearestGraspIndex(gs, dec.superquadrics)
    t3 = time.perf_counter()
    print(
        f"chair2: {len(mesh.faces)} faces -> {len(dec.superquadrics)} SQs (decompose "
        f"{t1 - t0:.2f} s), {len(gs)} candidates, {gs.n_valid} valid (plan {t2 - t1:.2f} s), "
        f"index {1e3 * (t3 - t2):.1f} ms; {gs.reason_counts()}"
    )

    lo, hi = mesh.bounds
    poses = gripper_poses(0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)), N_QUERIES, seed=0)
    for p in poses[:50]:  # warm-up
        index.query(p, K)
    pos = np.ascontiguousarray(index.positions)
    rot = np.ascontiguousarray(index.rotations)
    twins = np.ascontiguousarray(rot @ ROLL_180_ABOUT_X)
    w = DEFAULT_ROTATION_WEIGHT_M_PER_RAD
    # Wall clock, and this thread's CPU time: on a shared machine the wall-clock tail is the
    # scheduler's (both methods alike), the CPU-time tail is the code's. Interleaved per pose.
    ours, base, ours_cpu, base_cpu = [], [], [], []
    tried: list[int] = []
    for p in poses:
        c, s = time.thread_time(), time.perf_counter()
        ans = index.query(p, K)
        ours.append(time.perf_counter() - s)
        ours_cpu.append(time.thread_time() - c)
        tried.append(len(ans.superquadrics_tried))
        c, s = time.thread_time(), time.perf_counter()
        brute_force(pos, rot, twins, p, K, w)
        base.append(time.perf_counter() - s)
        base_cpu.append(time.thread_time() - c)
    for label, a, b in (("wall", ours, base), ("cpu", ours_cpu, base_cpu)):
        o50, o99 = percentiles(a)
        b50, b99 = percentiles(b)
        print(
            f"  [{label}] NearestGraspIndex.query k={K}: p50 {o50:.3f} ms, p99 {o99:.3f} ms; "
            f"brute-force ranking of all {index.n_valid} valid grasps: p50 {b50:.3f} ms, "
            f"p99 {b99:.3f} ms; ratio brute/index p50 x{b50 / o50:.2f}, p99 x{b99 / o99:.2f}"
        )
    print(f"  {N_QUERIES} poses, SQs tried per query: mean {np.mean(tried):.2f}, max {max(tried)}")


if __name__ == "__main__":
    main()
