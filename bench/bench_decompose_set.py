"""Decomposition on the broad shape set: coverage, IoUs and speed, worst object first.

For every object of ``evaluation.shape_set`` (35 procedural large objects, clean / soup /
open / dense variants, ground truth from their watertight parts) it prints the SQ count,
the grid IoU (voxel IoU against the object's own 100^3 SDF, what ``decompose`` reports),
the true volume IoU against the parts (random points, independent of the SDF), surface and
volume coverage within 1 cm, the tightness (the fraction of the SQ union's own surface within
1 cm of the mesh: measured to 300,000 area-uniform mesh samples, so a little low, never
high), and the time of SDF + Marching Primitives + refinement +
thin parts. Rows are sorted by true IoU, worst first, with the set's minimum and mean.

Speed rows (the same run, so ratios hold on a noisy machine): the 100k-face and the
700k-face slatted chairs through the default decomposition, beside Marching Primitives and
the refinement alone (the previous default, no thin-part pass) and beside that at
``resolution=200`` (the other way to see thin parts). Nothing is asserted.

    .venv/bin/python bench/bench_decompose_set.py            # the whole set + speed rows
    .venv/bin/python bench/bench_decompose_set.py --quick    # 8 objects + speed rows
    .venv/bin/python bench/bench_decompose_set.py --speed-only
    .venv/bin/python bench/bench_decompose_set.py --seeds 101 102   # 38 objects never tuned on
    .venv/bin/python bench/bench_decompose_set.py --seeds 201 --turned  # each turned at random

``--turned`` turns each object (and its ground truth) by a random rotation seeded by its
place in the list, as a scan or an export may give it (``core.grid_frame``), and prints
beside each, from the same run, the turned object decomposed with the grid never turned
(the behaviour before) and the SQ count of the object upright.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from sqgrasp.core.coverage import surface_samples
from sqgrasp.core.grid_frame import GridFrameParams
from sqgrasp.core.metrics import union_surface_samples
from sqgrasp.core.pipeline import DecomposeParams, decompose
from sqgrasp.core.thin_parts import ThinPartParams
from sqgrasp.evaluation.shape_set import (
    SetObject,
    fresh_specs,
    load_set_object,
    load_spec,
    set_names,
    true_volume_iou,
)

QUICK = (
    "slat_chair_b", "ladder_a", "tube_rack_b", "bookshelf_a", "sign_board_a",
    "clothes_rack_a", "bucket_a", "chair_a",
)  # fmt: skip
NO_THIN = DecomposeParams(thin=ThinPartParams(enabled=False))
OWN_FRAME = DecomposeParams(frame=GridFrameParams(min_gain=2.0))  # the grid never turned
TIGHT_M = 0.01  # [m] the band of "tight"
TARGETS = {"grid": 0.9, "true": 0.85, "tight": 0.9}  # issue 13's; coverage 0.95


def _tightness(sqs: list, mesh: object) -> float:
    """Fraction of the SQ union's surface within ``TIGHT_M`` of the mesh surface."""
    on_sqs = union_surface_samples(sqs, 20_000, seed=0)
    on_mesh, _ = surface_samples(mesh, 300_000, seed=1)  # type: ignore[arg-type]
    dist, _ = cKDTree(on_mesh).query(on_sqs)
    return float(np.mean(dist <= TIGHT_M)) if len(dist) else 1.0


def _turned(obj: SetObject, seed: int) -> SetObject:
    """``obj`` and its solids turned by a random rotation (seeded) about the origin."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    return dataclasses.replace(
        obj,
        mesh=obj.mesh.copy().apply_transform(pose),
        solids=[s.copy().apply_transform(pose) for s in obj.solids],
    )


def _row(obj: SetObject) -> dict[str, float | str | int]:
    t0 = time.perf_counter()
    dec = decompose(obj.mesh)
    seconds = time.perf_counter() - t0
    return {
        "name": obj.name,
        "variant": obj.variant,
        "faces": len(obj.mesh.faces),
        "sqs": len(dec.superquadrics),
        "grid": dec.iou,
        "true": true_volume_iou(dec.superquadrics, obj.solids),
        "surface": dec.coverage.surface,
        "volume": dec.coverage.volume,
        "tight": _tightness(dec.superquadrics, obj.mesh),
        "uncovered": len(dec.coverage.uncovered),
        "seconds": seconds,
    }


def _timed(mesh: object, params: DecomposeParams, repeat: int) -> tuple[float, int, float]:
    best, n, iou = float("inf"), 0, 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        dec = decompose(mesh, params)  # type: ignore[arg-type]
        best = min(best, time.perf_counter() - t0)
        n, iou = len(dec.superquadrics), dec.iou
    return best, n, iou


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 objects instead of 35")
    ap.add_argument("--repeat", type=int, default=2, help="best of N for the speed rows")
    ap.add_argument("--speed-only", action="store_true", help="only the speed rows")
    ap.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        help="instead of the set: every category at these seeds, objects nobody tuned on",
    )
    ap.add_argument("--turned", action="store_true", help="each object turned at random (seeded)")
    args = ap.parse_args()

    names = [] if args.speed_only else list(QUICK) if args.quick else set_names()
    objects = (
        (load_spec(s) for s in fresh_specs(args.seeds))
        if args.seeds
        else (load_set_object(n) for n in names)
    )
    rows = []
    for k, obj in enumerate(objects):  # built one at a time: a dense object is ~100 MB
        shown = _turned(obj, k) if args.turned else obj
        rows.append(_row(shown))
        r = rows[-1]
        upright = ""
        if args.turned:  # the same run's baselines: the grid never turned, and upright
            t0 = time.perf_counter()
            own = decompose(shown.mesh, OWN_FRAME).superquadrics
            own_s = time.perf_counter() - t0
            own_iou = true_volume_iou(own, shown.solids)
            upright = (
                f"; grid never turned: true IoU {own_iou:.3f}, {len(own)} SQs ({own_s:.1f} s);"
                f" upright {len(decompose(obj.mesh).superquadrics)} SQs"
            )
        print(
            f"  {r['name']}: true IoU {r['true']:.3f}, {r['sqs']} SQs ({r['seconds']:.1f} s)"
            f"{upright}",
            flush=True,
        )
    rows.sort(key=lambda r: float(r["true"]))
    if rows:
        print("\nobject            variant  faces    SQs  grid IoU  true IoU  surface  volume  "
              "tight  uncovered  seconds")  # fmt: skip
        for r in rows:
            print(f"{r['name']:<17} {r['variant']:<7} {r['faces']:>7} {r['sqs']:>5}  "
                  f"{r['grid']:>8.3f}  {r['true']:>8.3f}  {r['surface']:>7.3f}  {r['volume']:>6.3f}  "
                  f"{r['tight']:>5.3f}  {r['uncovered']:>9}  {r['seconds']:>7.2f}")  # fmt: skip
        for key in ("grid", "true", "surface", "volume", "tight"):
            vals = [float(r[key]) for r in rows]
            print(
                f"{key:>8}: min {min(vals):.3f}  mean {sum(vals) / len(vals):.3f}  "
                f"objects below target: {sum(v < TARGETS.get(key, 0.95) for v in vals)}"
            )

    print(f"\nspeed (best of {args.repeat}, same run): SDF + MP + refinement (+ thin parts)")
    for name in ("slat_chair_e", "slat_chair_c"):  # 100k and 700k faces
        mesh = load_set_object(name).mesh
        t_new, n_new, iou_new = _timed(mesh, DecomposeParams(), args.repeat)
        t_old, n_old, iou_old = _timed(mesh, NO_THIN, args.repeat)
        t_200, n_200, iou_200 = _timed(
            mesh, DecomposeParams(resolution=200, thin=ThinPartParams(enabled=False)), 1
        )
        print(f"  {name} ({len(mesh.faces)} faces): default {t_new:.2f} s ({n_new} SQs, grid IoU "
              f"{iou_new:.3f}); without thin parts {t_old:.2f} s ({n_old}, {iou_old:.3f}, "
              f"x{t_new / t_old:.2f}); resolution 200 {t_200:.2f} s ({n_200}, {iou_200:.3f}, "
              f"default is x{t_200 / t_new:.1f} faster)")  # fmt: skip


if __name__ == "__main__":
    main()
