"""SDF speed and accuracy: chair6, chair2 and the 657k-face chair at 100^3, plus a sphere.

Run: ``taskset -c 0,1 .venv/bin/python bench/bench_sdf.py`` (2 cores). Prints, per mesh,
wall and CPU seconds (best of 3, after a warm-up that loads the compiled kernels) of
:func:`compute_sdf` and, as baselines measured in the same run:

- the previous method (k-d tree distance stage, :mod:`sqgrasp.core._sdf_kdtree`, with the
  same signs stage) on the same grid: ratio and how many values differ;
- trimesh's ``proximity.signed_distance`` on 2000 of the same band points, extrapolated to
  the band (trimesh needs a watertight mesh for its signs, so only its speed is compared).

Accuracy: a 20k-face icosphere (r = 0.3 m) at 48^3 against the analytic sphere distance.
The load average is printed first: on a busy machine wall times are inflated, CPU seconds
less so.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import trimesh

from sqgrasp.core._sdf_kdtree import kdtree_distances
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.sdf import build_sdf, compute_sdf
from sqgrasp.core.shapes import large_test_chair

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def timed(fn, *args):  # noqa: ANN001, ANN202 - bench helper
    t, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - t, time.process_time() - c


def best_of(n, fn, *args):  # noqa: ANN001, ANN202 - bench helper
    runs = [timed(fn, *args) for _ in range(n)]
    return runs[0][0], min(r[1] for r in runs), min(r[2] for r in runs)


def main() -> None:
    print(f"load average {os.getloadavg()}, CPUs usable {len(os.sched_getaffinity(0))}")
    meshes = {"chair6": load_mesh(DATA / "mp-chair6.obj"), "chair2": load_mesh(DATA / "mp-chair2.obj"),
              "chair2-657k": large_test_chair(str(DATA / "mp-chair2.obj"))}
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
        print(f"{name:12s} faces {len(mesh.faces):7d}  100^3: wall {wall:6.3f} s  cpu {cpu:6.3f} s  "
              f"stages (cpu) { {k: round(v, 3) for k, v in g.info['cpu_seconds'].items()} }")
        print(f"{'':12s} previous method: wall {owall:6.3f} s  cpu {ocpu:6.3f} s  ratio wall {owall / wall:5.1f}x  "
              f"cpu {ocpu / cpu:5.1f}x;  values differing {int(differ.sum())} (signs {int(sign_differ.sum())}, "
              f"previous upper bounds {old.info['uncertified_points']}, now exact everywhere: "
              f"{g.info['uncertified_points'] == 0})")
        print(f"{'':12s} trimesh on the {len(band)} band points (extrapolated) {base:7.2f} s  ratio {base / wall:6.1f}x; "
              f"inside {np.mean(g.values < 0):.4%}  near-surface signs {g.info['sign_decided']}")
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    g = compute_sdf(sphere, resolution=48)
    analytic = np.linalg.norm(g.points(), axis=1) - 0.3
    v = g.values.ravel()
    band = np.abs(analytic) <= g.truncation - 0.01 * g.spacing
    err = np.abs(v[band] - analytic[band]) / g.spacing
    print(f"sphere 48^3: band points {band.sum()}, max |error| {err.max():.4f} voxel "
          f"(mesh chord error ~0.003 voxel), wrong signs {np.count_nonzero(np.sign(v) != np.sign(analytic))}")


if __name__ == "__main__":
    main()
