"""Grasp validation throughput (issue 2, paper Sec. IV-C): validations/s, split, BVH seconds.

Meshes: the 657k-face benchmark chair (shared chair2 at 0.9 m, subdivided) and chair2 itself.
Candidates: ~2,000 seeded poses near the surface (approach against a surface normal, palm 5-50
mm off the surface, random roll), the regime of SQ grasp candidates. Baseline, in the same
run: the reference's approach re-implemented naively on a handful of candidates -- a freshly
built trimesh proximity query per candidate, signed distance of 240 gripper points, then the
closing-region triangle crop with face-normal counts.

Run: ``.venv/bin/python bench/bench_validation.py`` (or ``sqgrasp bench validation``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh

from sqgrasp.core.grasp_validation import GraspValidator, ValidationParams
from sqgrasp.core.gripper import SPOT, GripperSpec
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.shapes import large_test_chair

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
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


def poses_near_surface(mesh: trimesh.Trimesh, n: int, seed: int,
                       gripper: GripperSpec = SPOT) -> np.ndarray:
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
    segs = [np.array([-ll, 0, 0]) * (1 - s),
            np.array([0, 0, w / 2]) + s * np.array([ll, 0, 0]),
            np.array([0, 0, -w / 2]) + s * np.array([ll, 0, 0]),
            np.array([0, 0, w / 2]) + s * np.array([0, 0, -w])]
    base = np.vstack(segs)
    return np.vstack([base + [0, dy, 0] for dy in (-t / 2, 0.0, t / 2)])


def naive_validate(mesh: trimesh.Trimesh, gripper: GripperSpec, g: np.ndarray,
                   k: int = 5, theta: float = np.pi / 6) -> bool:
    """The reference's per-candidate approach: rebuild the query, 240 points, triangle crop."""
    fresh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)  # nothing cached
    pts = trimesh.transform_points(gripper_points(gripper), g)
    d = trimesh.proximity.signed_distance(fresh, pts)  # > 0 inside
    collision = bool(np.any(-d < 0.03 * gripper.opening))
    lo, hi = gripper.closing_region()
    local = trimesh.transform_points(fresh.vertices, np.linalg.inv(g))
    vin = np.all((local >= lo) & (local <= hi), axis=1)
    faces = vin[fresh.faces].all(axis=1)
    nz = fresh.face_normals[faces] @ g[:3, 2]
    antipodal = (nz > np.cos(theta)).sum() >= k and (nz < -np.cos(theta)).sum() >= k
    return (not collision) and antipodal


def sdf_or_none(mesh: trimesh.Trimesh) -> SDFGrid | None:
    try:
        from sqgrasp.core.sdf import compute_sdf  # lands with the SDF task
    except ImportError:
        return None
    return compute_sdf(mesh)


def bench(name: str, mesh: trimesh.Trimesh, gripper: GripperSpec = SPOT) -> None:
    t0 = time.perf_counter()
    sdf = sdf_or_none(mesh)
    sdf_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    v = GraspValidator(mesh, gripper, sdf=sdf, params=ValidationParams())
    build_s = time.perf_counter() - t0
    g = poses_near_surface(mesh, N_CANDIDATES, seed=0)
    v.validate(g[:50])  # warm-up
    t0 = time.perf_counter()
    r = v.validate(g)
    total = time.perf_counter() - t0
    reasons = {k: int((r.reason == k).sum()) for k in ("ok", "collision", "antipodal", "width")}
    n_free = N_CANDIDATES - reasons["collision"]
    print(f"{name}: {len(mesh.faces)} faces, sdf={f'yes {sdf_s:.2f}s' if sdf else 'no'}; "
          f"setup {build_s:.2f} s (BVH {v.collider.bvh_seconds:.2f} s, samples "
          f"{v.sample_seconds:.2f} s, {v.n_samples} samples)")
    print(f"  {N_CANDIDATES} candidates in {total * 1e3:.0f} ms = {N_CANDIDATES / total:,.0f} /s; "
          f"collision {r.timings['collision_s'] * 1e3:.0f} ms "
          f"({r.timings['collision_s'] / N_CANDIDATES * 1e6:.0f} us/cand), antipodal "
          f"{r.timings['antipodal_s'] * 1e3:.0f} ms on {n_free} free "
          f"({r.timings['antipodal_s'] / max(n_free, 1) * 1e6:.0f} us/cand); {reasons}")
    t0 = time.perf_counter()
    for i in range(N_BASELINE):
        naive_validate(mesh, gripper, g[i])
    naive = (time.perf_counter() - t0) / N_BASELINE
    print(f"  naive baseline: {naive:.3f} s/cand ({1 / naive:.2f} /s) on {N_BASELINE} candidates;"
          f" speed-up x{naive * N_CANDIDATES / total:,.0f}")


def main() -> None:
    chair2 = DATA / "mp-chair2.obj"
    bench("chair2 (657k faces, 0.9 m)", large_test_chair(str(chair2)))
    bench("chair2 (original)", load_mesh(chair2))


if __name__ == "__main__":
    main()
