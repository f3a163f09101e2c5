"""Object pose from one camera image (perception.object_pose): accuracy, success and seconds.

Scenes: a suitcase-sized box (0.6 x 0.4 x 0.8 m) and the shared chair2, each with the
renderer's procedural texture, 24 reference views on two orbits, and 12 seeded novel query
views from Spot's hand camera (640 x 480, f = 552 px) at 1.3-2.6 m, azimuths anywhere,
elevations 5-40 deg. The object stands at a known world pose; the estimate is compared with it.

Baseline in the same run: PnP on the matches of the single closest reference (``pool=1``),
as the paper's code does (LoFTR there, SIFT here), against the default pool of the best 3.

Run: ``.venv/bin/python bench/bench_object_pose.py``
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import FailedPrecondition
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.model_builder.camera import SPOT_HAND_CAMERA, look_at
from sqgrasp.model_builder.render import render
from sqgrasp.perception.object_pose import estimate_object_pose, render_references

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def _queries(
    mesh: trimesh.Trimesh, cell: float, n: int, seed: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    centre = mesh.bounds.mean(axis=0)
    out = []
    for _ in range(n):
        a, e, r = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(5, 40)), rng.uniform(1.3, 2.6)
        eye = centre + r * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        object_from_camera = look_at(eye, centre)
        rgb, _ = render(mesh, SPOT_HAND_CAMERA, object_from_camera, cell=cell)
        out.append((rgb, object_from_camera))
    return out


def _fmt(values: list[float], stat, width: int) -> str:
    return f"{stat(values):{width}.2f}" if values else f"{'-':>{width}}"


def main() -> None:
    world_from_object = np.eye(4)
    world_from_object[:3, :3] = Rotation.from_euler("z", 37.0, degrees=True).as_matrix()
    world_from_object[:3, 3] = [2.0, -1.0, 0.0]
    scenes = {
        "box": trimesh.creation.box((0.6, 0.4, 0.8)),
        "chair2": load_mesh(DATA / "mp-chair2.obj"),
    }
    header = f"{'object':<8} {'pool':>4} {'found':>6} {'t med mm':>9} {'t max mm':>9} {'r med deg':>10} {'r max deg':>10} {'s/image':>8}"
    print(header)
    print("-" * len(header))
    for name, mesh in scenes.items():
        cell = float(mesh.extents.max()) / 30.0
        t0 = time.perf_counter()
        refs = render_references(mesh, SPOT_HAND_CAMERA, n=24, cell=cell)
        t_refs = time.perf_counter() - t0
        queries = _queries(mesh, cell, 12, seed=0)
        for pool in (1, 3):
            errs_t, errs_r, secs, found = [], [], [], 0
            for rgb, object_from_camera in queries:
                t0 = time.perf_counter()
                try:
                    est = estimate_object_pose(
                        rgb,
                        SPOT_HAND_CAMERA,
                        world_from_object @ object_from_camera,
                        refs,
                        pool=pool,
                    )
                except FailedPrecondition:
                    secs.append(time.perf_counter() - t0)
                    continue
                secs.append(time.perf_counter() - t0)
                found += 1
                errs_t.append(
                    1000 * np.linalg.norm(est.world_from_object[:3, 3] - world_from_object[:3, 3])
                )
                rel = est.world_from_object[:3, :3].T @ world_from_object[:3, :3]
                errs_r.append(np.degrees(Rotation.from_matrix(rel).magnitude()))
            print(
                f"{name:<8} {pool:>4} {found:>3}/{len(queries):<2} {_fmt(errs_t, np.median, 9)} "
                f"{_fmt(errs_t, np.max, 9)} {_fmt(errs_r, np.median, 10)} {_fmt(errs_r, np.max, 10)} "
                f"{np.median(secs):8.2f}"
            )
        print(
            f"{'':<8} 24 references rendered and their SIFT extracted in {t_refs:.1f} s (once per model)\n"
        )


if __name__ == "__main__":
    main()
