"""Grasp validation throughput (issue 2, paper Sec. IV-C): validations/s, split, set-up seconds.

Meshes: the 657k-face benchmark chair (shared chair2 at 0.9 m, subdivided) and chair2 itself.
Two candidate sets per mesh:

- **SQ candidates**: the mesh decomposed by ``sqgrasp.core.pipeline`` (SDF 100^3, Marching
  Primitives defaults) and sampled with ``sample_candidates``: what ``plan_grasps`` validates.
- **near-surface poses**: 2,000 seeded poses near random surface points (approach against a
  face normal with the palm 5-50 mm off, or jaws closing along the normal around a point under
  the surface, random roll): a harder mix for the collision test.

Baseline, in the same run, on a few candidates: the reference's per-candidate approach
rebuilt with the tools here -- a fresh ray-casting scene of the whole
mesh per candidate (embree via trimesh; the reference used Open3D's ``RaycastingScene``), the
240 gripper points tested for being inside by ray parity, then the closing-region triangle
crop with face-normal counts. It skips the reference's point-to-surface distance, so it is
cheaper than the reference and the ratio is conservative. The reference's own figure on the
657k-face chair (3.7 validations/s, timed on a 2-core CPU) is printed beside it.

Run: ``.venv/bin/python bench/bench_validation.py`` (or ``sqgrasp bench validation``).
"""

from __future__ import annotations

import time

import numpy as np
import trimesh

from sqgrasp.core import pipeline
from sqgrasp.core.grasp_sampling import SamplingParams, sample_candidates
from sqgrasp.core.grasp_set import REASONS
from sqgrasp.core.grasp_validation import GraspValidator, ValidationParams
from sqgrasp.core.gripper import SPOT, GripperSpec
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.shapes import large_test_chair
from sqgrasp.evaluation.dataset import SHARED_DATA

DATA = SHARED_DATA  # the shared chairs, carried in the repository
N_CANDIDATES = 2000
N_BASELINE = 3


def _frames(x: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random unit vectors z perpendicular to the unit rows of x, and y = z x x."""
    helper = np.where(np.abs(x[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(x, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(x, u)
    phi = rng.uniform(0, 2 * np.pi, len(x))[:, None]
    z = np.cos(phi) * u + np.sin(phi) * w
    return z, np.cross(z, x)


def poses_near_surface(
    mesh: trimesh.Trimesh, n: int, seed: int, gripper: GripperSpec = SPOT
) -> np.ndarray:
    """(n, 4, 4) seeded grasp poses near random surface points.

    Half approach against the surface normal with the palm 5-50 mm off the surface; half close
    the jaws along the normal around a point 0-30 mm under the surface, approaching from a
    random side (the poses SQ sampling produces on thin parts).
    """
    rng = np.random.default_rng(seed)
    p, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normal = mesh.face_normals[face]
    g = np.tile(np.eye(4), (n, 1, 1))
    h = n // 2
    x = -normal[:h]
    z, y = _frames(x, rng)
    g[:h, :3, 0], g[:h, :3, 1], g[:h, :3, 2] = x, y, z
    g[:h, :3, 3] = p[:h] + normal[:h] * rng.uniform(0.005, 0.05, h)[:, None]
    z = normal[h:]
    x, y = _frames(z, rng)
    x, y = y, -x  # right-handed with z = the normal
    centre = p[h:] - z * rng.uniform(0.0, 0.03, n - h)[:, None]
    g[h:, :3, 0], g[h:, :3, 1], g[h:, :3, 2] = x, np.cross(z, x), z
    g[h:, :3, 3] = centre - x * (0.5 * gripper.finger_length)
    return g


def gripper_points(gripper: GripperSpec, per_segment: int = 20) -> np.ndarray:
    """The reference's 240 gripper points (4 segments x 20 x 3 y-offsets), grasp frame."""
    w, ll, t = gripper.opening, gripper.finger_length, gripper.finger_thickness
    s = np.linspace(0, 1, per_segment)[:, None]
    segs = [
        np.array([-ll, 0, 0]) * (1 - s),
        np.array([0, 0, w / 2]) + s * np.array([ll, 0, 0]),
        np.array([0, 0, -w / 2]) + s * np.array([ll, 0, 0]),
        np.array([0, 0, w / 2]) + s * np.array([0, 0, -w]),
    ]
    base = np.vstack(segs)
    return np.vstack([base + [0, dy, 0] for dy in (-t / 2, 0.0, t / 2)])


def naive_validate(
    mesh: trimesh.Trimesh, gripper: GripperSpec, g: np.ndarray, k: int = 5, theta: float = np.pi / 6
) -> bool:
    """The reference's per-candidate approach: a fresh ray scene, 240 points, triangle crop."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    fresh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)  # nothing cached
    pts = trimesh.transform_points(gripper_points(gripper), g)
    collision = bool(np.any(RayMeshIntersector(fresh).contains_points(pts)))
    lo, hi = gripper.closing_region()
    local = trimesh.transform_points(fresh.vertices, np.linalg.inv(g))
    vin = np.all((local >= lo) & (local <= hi), axis=1)
    faces = vin[fresh.faces].all(axis=1)
    nz = fresh.face_normals[faces] @ g[:3, 2]
    antipodal = (nz > np.cos(theta)).sum() >= k and (nz < -np.cos(theta)).sum() >= k
    return (not collision) and antipodal


REFERENCE_PER_S = 3.7  # the reference's 0.27 s per candidate on the 657k-face chair


def run_set(label: str, v: GraspValidator, g: np.ndarray) -> float:
    """Validate g (after a warm-up), print the figures; returns seconds per candidate."""
    v.validate(g[:50])
    t0 = time.perf_counter()
    r = v.validate(g)
    total = time.perf_counter() - t0
    n = len(g)
    reasons = {k: int((r.reason == k).sum()) for k in REASONS}
    n_free = n - reasons["collision"]
    print(
        f"  {label}: {n} candidates in {total * 1e3:.0f} ms = {n / total:,.0f} /s; collision "
        f"{r.timings['collision_s'] * 1e3:.0f} ms ({r.timings['collision_s'] / n * 1e6:.0f} "
        f"us/cand), antipodal {r.timings['antipodal_s'] * 1e3:.0f} ms on {n_free} free "
        f"({r.timings['antipodal_s'] / max(n_free, 1) * 1e6:.0f} us/cand); {reasons}"
    )
    return total / n


def bench(name: str, mesh: trimesh.Trimesh, gripper: GripperSpec = SPOT) -> None:
    t0 = time.perf_counter()
    dec = pipeline.decompose(mesh)
    dec_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    v = GraspValidator(mesh, gripper, sdf=dec.sdf, params=ValidationParams())
    build_s = time.perf_counter() - t0
    print(
        f"{name}: {len(mesh.faces)} faces; decompose {dec_s:.2f} s (SDF {dec.seconds['sdf']:.2f} s,"
        f" {len(dec.superquadrics)} SQs); validator set-up {build_s:.2f} s (BVH "
        f"{v.collider.bvh_seconds:.2f} s, {v.n_samples} surface samples {v.sample_seconds:.2f} s)"
    )
    sq_poses, _ = sample_candidates(dec.superquadrics, gripper, SamplingParams())
    per = run_set("SQ candidates", v, sq_poses)
    run_set("near-surface poses", v, poses_near_surface(mesh, N_CANDIDATES, seed=0))
    t0 = time.perf_counter()
    for i in range(N_BASELINE):
        naive_validate(mesh, gripper, sq_poses[i])
    naive = (time.perf_counter() - t0) / N_BASELINE
    print(
        f"  baseline (fresh ray scene per candidate): {naive:.3f} s/cand ({1 / naive:.2f} /s) on "
        f"{N_BASELINE} SQ candidates; ratio x{naive / per:,.0f} on SQ candidates"
        + (
            f"; x{1 / (per * REFERENCE_PER_S):,.0f} against the reference's {REFERENCE_PER_S} /s"
            if len(mesh.faces) > 500_000
            else ""
        )
    )


def main() -> None:
    chair2 = DATA / "mp-chair2.obj"
    bench("chair2 (657k faces, 0.9 m)", large_test_chair(str(chair2)))
    bench("chair2 (original)", load_mesh(chair2))


if __name__ == "__main__":
    main()
