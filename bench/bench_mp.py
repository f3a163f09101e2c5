"""Marching Primitives speed and quality (issue 2): seconds, SQ count and volume IoU.

Meshes: the shared chair6 and chair2, and the 657k-face benchmark chair (chair2 scaled to
0.9 m and subdivided, ``core.shapes.large_test_chair``). Each gets one 100^3 SDF from
``pipeline.build_sdf``; MP then runs on that same SDF in several settings:

- **default**: this implementation (analytic Jacobian in a compiled kernel, active band
  only; the largest LM sample sets and band-pass windows on both cores, ``core._threads``);
- **workers=2**: the same with two threads for speculative region fits (same output, bit
  for bit);
- **shell offset 0**: the reference's semi-axis floor T and stop level -0.3 T applied to
  this exact SDF unchanged (``MPParams(shell_offset_voxels=0)``; the default moves them in by
  the one-voxel mesh2sdf shell, see the ``marching_primitives`` docstring), to show what the
  thin-part change does to SQ count and IoU;
- **reference optimiser**: the same algorithm with ``scipy.optimize.least_squares`` (TRF,
  3-point numerical Jacobian, ``max_nfev = 2``) on the MP row, as ``MPS.py`` does. This is
  the baseline of the ratios; it also shows what the reference's optimiser makes of this SDF.

- **default + refinement**: the default followed by the union refinement
  (``core.sq_refinement``, what ``pipeline.decompose_sdf`` runs), its time also shown alone.

Two IoUs: **grid IoU** is the voxel IoU on the 100^3 fitting grid against the SDF occupancy
(the reference's measure, ``metrics.volume_iou``); **true IoU** is the volume IoU estimated
at 10^6 random points against a 3x finer SDF of the mesh (``metrics.sampled_volume_iou``),
which does not depend on where the grid planes fall (on chair2 a 2x SDF reads 0.003 lower,
a 4x one 0.0004 higher). The "default + refinement" row's ratio
includes the refinement, which the reference does not have.

Wall seconds are the best of ``--repeat`` runs after one warm-up run (the warm-up pays the
one-off compile-cache load, printed as "first call"); CPU seconds are for the same run, so a
busy machine shows up as wall >> CPU. The reference's own figures on its inflated mesh2sdf
SDF (the figures the paper's authors' code gives on a 2-core CPU) are printed beside them.

**The reference itself** (``--reference-mps FILE``): SuperQ-GRASP's own
``grasp_pose_prediction/Marching_Primitives/MPS.py`` (github.com/TuXun1999/SuperQ-GRASP, commit
6e2fa501), run in this process on the same SDF in
its own input format (normalised grid, x-fastest flat order), with its own defaults
(``parseInputArgs``), ``--reference-repeat`` times (default 2; its best time is the baseline of
the ``x MPS`` column). Just before and just after each of its runs MP and the refinement are
timed again, best of ``--repeat``, and the ratios are printed run by run against both: the
machine's speed drifts by up to ~40% for seconds at a time, which a 0.3 s run feels and a
10-20 s reference run averages out. It is not part of this repository: fetch that file
yourself; it needs scikit-image and scikit-learn, e.g. ``pip install --target /tmp/refsite scikit-image
scikit-learn`` and ``--reference-site /tmp/refsite`` (appended to ``sys.path``, after this
project's numpy and scipy). Its ``rotm2eul`` is wrapped: scipy >= 1.15 rejects the
non-rotation matrices its element-wise ``axis * rotz(45)`` makes (scipy 1.10, its pin,
accepted them), so a rejected matrix is converted with ``assume_valid=True``. Its rows
print with their IoUs, and the ``x MPS`` column gives each setting's speed-up over it.

Run: ``.venv/bin/python bench/bench_mp.py`` (``--quick`` skips the reference optimiser on the
657k chair, the slowest line).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
import warnings
from pathlib import Path
from types import ModuleType

import numpy as np

from sqgrasp.core import pipeline
from sqgrasp.core.marching_primitives import MPParams, eul2rotm, marching_primitives
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.metrics import sampled_volume_iou, volume_iou
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.shapes import large_test_chair
from sqgrasp.core.sq_refinement import refine_superquadrics
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.evaluation.dataset import SHARED_DATA

DATA = SHARED_DATA  # the shared chairs, carried in the repository
# Reference MPS.py on a 2-core CPU, on its own mesh2sdf SDF: SQs, seconds, voxel IoU.
REFERENCE = {
    "chair6": (19, "7.5-9.3", 0.885),
    "chair2": (31, "16-18", 0.947),
    "chair2 657k": (36, "24-34", None),
}


def _mesh_path(name: str) -> Path:
    p = DATA / f"mp-{name}.obj"
    if not p.exists():
        raise FileNotFoundError(f"{p} is missing")
    return p


def _run(
    sdf: SDFGrid, params: MPParams, repeat: int
) -> tuple[float, float, list[Superquadric], float]:
    """Best wall seconds, its CPU seconds, the SQs, IoU."""
    best = (float("inf"), 0.0)
    sqs = []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        sqs = marching_primitives(sdf, params)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        if wall < best[0]:
            best = (wall, cpu)
    return best[0], best[1], sqs, volume_iou(sqs, sdf)


def _load_reference(path: Path, site: Path | None) -> ModuleType:
    """Import the reference MPS.py from ``path`` (module docstring), rotm2eul wrapped."""
    if site is not None:
        sys.path.append(str(site))
    spec = importlib.util.spec_from_file_location("reference_mps", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rotation = module.R  # scipy.spatial.transform.Rotation, as the reference imports it

    def rotm2eul(rot: np.ndarray) -> np.ndarray:
        with warnings.catch_warnings():  # scipy's gimbal-lock notice, as in the reference's runs
            warnings.simplefilter("ignore", UserWarning)
            try:
                return rotation.from_matrix(rot).as_euler("zyx", degrees=False)
            except ValueError:
                return rotation.from_matrix(rot, assume_valid=True).as_euler("zyx", degrees=False)

    module.rotm2eul = rotm2eul
    return module


def _run_reference(module: ModuleType, sdf: SDFGrid) -> tuple[float, float, list[Superquadric]]:
    """The reference MPS on ``sdf``: wall and CPU seconds, its SQs in the object frame [m].

    Its input: the grid normalised as this MP normalises it (half side 1, so its fixed
    semi-axis bound of 1 means the same), values clipped to +-1.2 spacing, flattened with x
    fastest, and the grid points in that order."""
    values = np.asarray(sdf.values, dtype=np.float64)
    shape = np.asarray(values.shape)
    half = 0.5 * sdf.spacing * float(shape.max() - 1)
    centre = sdf.origin + 0.5 * sdf.spacing * (shape - 1)
    spacing = sdf.spacing / half
    trunc = 1.2 * spacing
    axes = [
        (sdf.origin[d] + sdf.spacing * np.arange(shape[d]) - centre[d]) / half for d in range(3)
    ]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    grid = {
        "size": [int(n) for n in shape],
        "truncation": trunc,
        "interval": spacing,
        "points": np.stack([g.ravel(order="F") for g in (gx, gy, gz)]),
        "x": axes[0],
        "y": axes[1],
        "z": axes[2],
    }
    flat = np.clip(values / half, -trunc, trunc).ravel(order="F")
    para = module.parseInputArgs(grid, [])
    para.verbose = False
    w0, c0 = time.perf_counter(), time.process_time()
    rows = module.MPS(flat, grid, para)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    sqs = []
    for row in rows:  # [e1, e2, ax, ay, az, intrinsic ZYX Euler, t], normalised units
        object_from_sq = np.eye(4)
        object_from_sq[:3, :3] = eul2rotm(row[5:8])
        object_from_sq[:3, 3] = row[8:11] * half + centre
        eps = np.clip(row[0:2], 0.01, 2.0)  # its own floor on the exponents
        sqs.append(
            Superquadric(
                (float(eps[0]), float(eps[1])),
                tuple(float(v) for v in row[2:5] * half),
                object_from_sq,
            )
        )
    return wall, cpu, sqs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per setting (best is kept)")
    ap.add_argument("--quick", action="store_true", help="no reference optimiser on the 657k chair")
    ap.add_argument("--reference-mps", type=Path, help="the reference MPS.py (module docstring)")
    ap.add_argument(
        "--reference-site", type=Path, help="a folder with scikit-image and scikit-learn"
    )
    ap.add_argument(
        "--reference-repeat",
        type=int,
        default=2,
        help="runs of the reference MPS.py per mesh (the x MPS column uses the best)",
    )
    args = ap.parse_args()
    reference = (
        _load_reference(args.reference_mps, args.reference_site) if args.reference_mps else None
    )

    meshes = {
        "chair6": load_mesh(_mesh_path("chair6")),
        "chair2": load_mesh(_mesh_path("chair2")),
        "chair2 657k": large_test_chair(str(_mesh_path("chair2"))),
    }
    warm = pipeline.build_sdf(meshes["chair6"])
    w0 = time.perf_counter()
    refine_superquadrics(marching_primitives(warm, MPParams()), warm)
    print(
        f"first MP + refinement call in this process (compiled-kernel cache load + run, chair6): "
        f"{time.perf_counter() - w0:.2f} s\n"
    )

    header = (
        f"{'mesh':<12} {'setting':<22} {'SQs':>4} {'grid IoU':>8} {'true IoU':>8} {'wall s':>8} "
        f"{'cpu s':>8} {'x ref':>7} {'(cpu)':>7}" + (f" {'x MPS':>7}" if reference else "")
    )
    print(header)
    print("-" * len(header))
    for name, mesh in meshes.items():
        sdf = pipeline.build_sdf(mesh)
        # The true volume IoU: Monte Carlo against an SDF 3x as fine (metrics.sampled_volume_iou).
        fine = pipeline.build_sdf(
            mesh, pipeline.DecomposeParams(resolution=3 * sdf.values.shape[0])
        )
        settings = [
            ("default", MPParams(), args.repeat),
            ("workers=2", MPParams(workers=2), args.repeat),
            ("shell offset 0", MPParams(shell_offset_voxels=0.0), args.repeat),
        ]
        if not (args.quick and name == "chair2 657k"):
            settings.append(("reference optimiser", MPParams(workers=1, optimizer="reference"), 1))
        rows = [(label, *_run(sdf, p, rep)) for label, p, rep in settings[:1]]
        mp_wall, mp_cpu, mp_sqs = rows[0][1], rows[0][2], rows[0][3]
        # The refinement is timed right after MP, before the reference optimiser: after
        # scipy's BLAS calls an OpenBLAS thread spins for ~0.1 s on the other core, and the
        # refinement's 0.1 s runs then read up to 50% slow (CPU time twice the wall time).
        r_wall, r_cpu, refined = _refine(sdf, mp_sqs, args.repeat)
        rows += [(label, *_run(sdf, p, rep)) for label, p, rep in settings[1:]]
        ref_wall = rows[-1][1] if rows[-1][0] == "reference optimiser" else None
        ref_cpu = rows[-1][2] if ref_wall else None
        rows.insert(1, ("  refinement alone", r_wall, r_cpu, refined, None))
        rows.insert(
            2,
            (
                "default + refinement",
                mp_wall + r_wall,
                mp_cpu + r_cpu,
                refined,
                volume_iou(refined, sdf),
            ),
        )
        mps_wall = None
        pairs: list[tuple[float, tuple[float, float], tuple[float, float]]] = []
        if reference is not None and not (args.quick and name == "chair2 657k"):
            # Each reference run is bracketed by a fresh best-of-repeat of MP and the refinement
            # just before and just after it, so that each ratio compares runs seconds apart
            # (the machine's speed drifts by up to ~40% within minutes).
            for _ in range(args.reference_repeat):
                before = _mp_and_refinement(sdf, mp_sqs, args.repeat)
                wall, cpu, mps_sqs = _run_reference(reference, sdf)
                after = _mp_and_refinement(sdf, mp_sqs, args.repeat)
                if mps_wall is None or wall < mps_wall:
                    mps_wall, mps_cpu = wall, cpu
                pairs.append((wall, before, after))
            rows.append(("reference MPS.py", mps_wall, mps_cpu, mps_sqs, volume_iou(mps_sqs, sdf)))
        for label, wall, cpu, sqs, iou in rows:
            ratio = (
                f"{ref_wall / wall:7.1f} {ref_cpu / cpu:7.1f}"
                if ref_wall and iou is not None
                else "      -       -"
            )
            if reference is not None:
                ratio += f" {mps_wall / wall:7.1f}" if mps_wall and iou is not None else "       -"
            grid = f"{iou:8.4f}" if iou is not None else f"{'':>8}"
            true = f"{sampled_volume_iou(sqs, fine):8.4f}" if iou is not None else f"{'':>8}"
            print(
                f"{name:<12} {label:<22} {len(sqs):>4} {grid} {true} {wall:>8.3f} {cpu:>8.3f} {ratio}"
            )
        n_ref, secs, iou_ref = REFERENCE[name]
        iou_txt = f"{iou_ref:.3f}" if iou_ref else "-"
        print(
            f"{name:<12} {'(reference MPS.py)':<22} {n_ref:>4} {iou_txt:>8} {'':>8} {secs:>8}   (its own SDF)"
        )
        for wall, before, after in pairs:
            print(
                f"{'':<12} MPS.py run {wall:.2f} s: x MP, x MP + refinement, timed just before "
                f"{wall / before[0]:.1f}, {wall / sum(before):.1f}; just after {wall / after[0]:.1f}, "
                f"{wall / sum(after):.1f}"
            )
        print(f"{'':<12} faces {len(mesh.faces)}, inside voxels {int((sdf.values <= 0).sum())}\n")


def _mp_and_refinement(sdf: SDFGrid, sqs: list[Superquadric], repeat: int) -> tuple[float, float]:
    """Best wall seconds of MP (default settings) and of the refinement of ``sqs``, each of
    ``repeat`` runs."""
    return _run(sdf, MPParams(), repeat)[0], _refine(sdf, sqs, repeat)[0]


def _refine(
    sdf: SDFGrid, sqs: list[Superquadric], repeat: int
) -> tuple[float, float, list[Superquadric]]:
    """Best wall seconds of the union refinement, its CPU seconds, the refined SQs."""
    best, out = (float("inf"), 0.0), sqs
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        out = refine_superquadrics(sqs, sdf)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        best = min(best, (wall, cpu))
    return best[0], best[1], out


if __name__ == "__main__":
    main()
