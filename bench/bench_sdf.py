"""SDF speed and accuracy: chair6, chair2 and the 657k-face chair at 100^3, plus a sphere.

Run: ``taskset -c 0,1 .venv/bin/python bench/bench_sdf.py`` (2 cores). Prints wall and CPU
seconds per mesh and, as the baseline measured in the same run, trimesh's
``proximity.signed_distance`` on 2000 of the same band points, extrapolated to the band
(a ratio; trimesh needs a watertight mesh for its signs, so only its speed is compared).
Accuracy: a 20k-face icosphere (r = 0.3 m) at 48^3 against the analytic sphere distance.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh

from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.sdf import compute_sdf
from sqgrasp.core.shapes import large_test_chair

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def timed(fn, *args):  # noqa: ANN001, ANN202 - bench helper
    t, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - t, time.process_time() - c


def main() -> None:
    meshes = {"chair6": load_mesh(DATA / "mp-chair6.obj"), "chair2": load_mesh(DATA / "mp-chair2.obj"),
              "chair2-657k": large_test_chair(str(DATA / "mp-chair2.obj"))}
    rng = np.random.default_rng(0)
    for name, mesh in meshes.items():
        compute_sdf(mesh, resolution=16)  # warm imports and caches
        g, wall, cpu = timed(compute_sdf, mesh)
        band = np.flatnonzero(np.abs(g.values.ravel()) < g.truncation)
        pick = rng.choice(band, min(2000, len(band)), replace=False)
        _, bwall, _ = timed(trimesh.proximity.signed_distance, mesh, g.points()[pick])
        base = bwall * len(band) / len(pick)
        print(f"{name:12s} faces {len(mesh.faces):7d}  100^3: wall {wall:6.3f} s  cpu {cpu:6.3f} s  "
              f"inside {np.mean(g.values < 0):.4%}  near-surface signs {g.info['sign_decided']}  "
              f"trimesh on the {len(band)} band points (extrapolated) {base:7.2f} s  ratio {base / wall:6.1f}x")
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
