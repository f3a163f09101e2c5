"""SDF speed and accuracy: chair6, chair2 and the 657k-face chair at 100^3, plus a sphere.

Run: ``taskset -c 0,1 .venv/bin/python bench/bench_sdf.py`` (2 cores). Prints, per mesh,
wall and CPU seconds (best of 3, after a warm-up that loads the compiled kernels) of
:func:`compute_sdf` and, as baselines measured in the same run:

- the previous method (k-d tree distance stage, :mod:`sqgrasp.core._sdf_kdtree`, with the
  same signs stage) on the same grid: ratio and how many values differ;
- trimesh's ``proximity.signed_distance`` on 2000 of the same band points, extrapolated to
  the band (trimesh needs a watertight mesh for its signs, so only its speed is compared).

Accuracy: a 20k-face icosphere (r = 0.3 m) at 48^3 against the analytic sphere distance.

Holes and open boundaries: occupancy IoU against the true solid, and seconds, with the
winding-number fallback and (baseline, same run) with the flood fill alone
(``build_sdf(..., winding=False)``), for a box with its bottom removed, holes 6 voxels
across in a box and 6 / 16 / 24 voxels across in a sphere, the NeRF-like degraded box
(``evaluation.degrade``, hole radius 3) with and without its bottom, and chair2 with a
10 cm hole (against the intact chair's SDF).
The load average is printed first: on a busy machine wall times are inflated, CPU seconds
less so.
"""

from __future__ import annotations

import os
import time

import numpy as np
import trimesh

from sqgrasp.core._sdf_kdtree import kdtree_distances
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.sdf import build_sdf, cell_distances, compute_sdf
from sqgrasp.core.shapes import box_mesh, large_test_chair
from sqgrasp.evaluation.dataset import SHARED_DATA
from sqgrasp.evaluation.degrade import DegradeParams, reconstruct_like_nerf

DATA = SHARED_DATA  # the shared chairs, carried in the repository


def timed(fn, *args):  # noqa: ANN001, ANN202 - bench helper
    t, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - t, time.process_time() - c


def best_of(n, fn, *args):  # noqa: ANN001, ANN202 - bench helper
    runs = [timed(fn, *args) for _ in range(n)]
    return runs[0][0], min(r[1] for r in runs), min(r[2] for r in runs)


def main() -> None:
    print(f"load average {os.getloadavg()}, CPUs usable {len(os.sched_getaffinity(0))}")
    meshes = {
        "chair6": load_mesh(DATA / "mp-chair6.obj"),
        "chair2": load_mesh(DATA / "mp-chair2.obj"),
        "chair2-657k": large_test_chair(str(DATA / "mp-chair2.obj")),
    }
    rng = np.random.default_rng(0)
    for name, mesh in meshes.items():
        compute_sdf(mesh, resolution=16)  # warm imports and compiled kernels
        g, wall, cpu = best_of(3, compute_sdf, mesh)
        old, owall, ocpu = best_of(3, build_sdf, mesh, 100, 0.125, 3.0, kdtree_distances)
        differ = np.abs(g.values - old.values) > 1e-12
        sign_differ = np.sign(g.values) != np.sign(old.values)
        band = np.flatnonzero(np.abs(g.values.ravel()) < g.truncation)
        pick = rng.choice(band, min(2000, len(band)), replace=False)
        _, bwall, _ = timed(trimesh.proximity.signed_distance, mesh, g.points()[pick])
        base = bwall * len(band) / len(pick)
        print(
            f"{name:12s} faces {len(mesh.faces):7d}  100^3: wall {wall:6.3f} s  cpu {cpu:6.3f} s  "
            f"stages (cpu) { {k: round(v, 3) for k, v in g.info['cpu_seconds'].items()} }"
        )
        print(
            f"{'':12s} previous method: wall {owall:6.3f} s  cpu {ocpu:6.3f} s  ratio wall {owall / wall:5.1f}x  "
            f"cpu {ocpu / cpu:5.1f}x;  values differing {int(differ.sum())} (signs {int(sign_differ.sum())}, "
            f"previous upper bounds {old.info['uncertified_points']}, now exact everywhere: "
            f"{g.info['uncertified_points'] == 0})"
        )
        print(
            f"{'':12s} trimesh on the {len(band)} band points (extrapolated) {base:7.2f} s  ratio {base / wall:6.1f}x; "
            f"inside {np.mean(g.values < 0):.4%}  near-surface signs {g.info['sign_decided']}"
        )
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    g = compute_sdf(sphere, resolution=48)
    analytic = np.linalg.norm(g.points(), axis=1) - 0.3
    v = g.values.ravel()
    band = np.abs(analytic) <= g.truncation - 0.01 * g.spacing
    err = np.abs(v[band] - analytic[band]) / g.spacing
    print(
        f"sphere 48^3: band points {band.sum()}, max |error| {err.max():.4f} voxel "
        f"(mesh chord error ~0.003 voxel), wrong signs {np.count_nonzero(np.sign(v) != np.sign(analytic))}"
    )
    holes()


def _without(mesh: trimesh.Trimesh, keep: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


def holes() -> None:
    half = np.array([0.3, 0.2, 0.25])
    in_box = lambda p: np.all(np.abs(p) <= half, axis=1)  # noqa: E731 - bench helper
    box = box_mesh(2 * half).subdivide().subdivide().subdivide().subdivide()
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    in_sphere = lambda p: np.linalg.norm(p, axis=1) < 0.3  # noqa: E731 - bench helper
    sp64 = 0.6 * 1.25 / 63
    nerf = reconstruct_like_nerf(box_mesh(2 * half), seed=1, params=DegradeParams(hole_radius=3.0))
    nerf_flat = reconstruct_like_nerf(box_mesh(2 * half), seed=1)
    chair = load_mesh(DATA / "mp-chair2.obj")
    c = chair.triangles_center
    q = c[np.argmin(np.linalg.norm(c - chair.bounds.mean(axis=0), axis=1))]
    chair_truth = compute_sdf(chair).values.ravel() < 0
    cases = [
        (
            "box, open bottom",
            64,
            _without(box, box.triangles_center[:, 2] > -half[2] + 1e-9),
            in_box,
        ),
        (
            "box, hole 6 vox",
            64,
            _without(
                box, np.linalg.norm(box.triangles_center - [0.05, 0, half[2]], axis=1) > 3 * sp64
            ),
            in_box,
        ),
        *[
            (
                f"sphere, hole {2 * r} vox",
                64,
                _without(
                    sphere, np.linalg.norm(sphere.triangles_center - [0, 0, 0.3], axis=1) > r * sp64
                ),
                in_sphere,
            )
            for r in (3, 8, 12)
        ],
        ("nerf box, holes r=3", 100, nerf, in_box),
        (
            "nerf box, no bottom",
            100,
            _without(nerf_flat, nerf_flat.triangles_center[:, 2] > nerf_flat.bounds[0][2] + 0.01),
            in_box,
        ),
        (
            "chair2, 10 cm hole",
            100,
            _without(chair, np.linalg.norm(c - q, axis=1) > 0.1),
            lambda p: chair_truth,
        ),
    ]
    for name, res, mesh, truth_fn in cases:
        build_sdf(mesh, 16, 0.125, 3.0, cell_distances)  # warm
        row = []
        for winding in (True, False):
            g, wall, _ = best_of(3, build_sdf, mesh, res, 0.125, 3.0, cell_distances, winding)
            s, t = g.values.ravel() < 0, truth_fn(g.points())
            row.append((float((s & t).sum() / (s | t).sum()), wall))
        print(
            f"{name:22s} {res}^3 faces {len(mesh.faces):6d}  IoU {row[0][0]:.4f} in {row[0][1]:.3f} s;  "
            f"fill alone IoU {row[1][0]:.4f} in {row[1][1]:.3f} s"
        )


if __name__ == "__main__":
    main()
