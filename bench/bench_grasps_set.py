"""Grasps on the broad shape set: valid SuperQ-GRASP grasps per object, worst first, and a re-check.

For every object of ``evaluation.shape_set`` (35 procedural large objects, clean / soup /
open / dense) it decomposes the mesh, plans Spot grasps on the SQs (``pipeline.plan_grasps``:
every candidate validated on the original mesh) and prints the candidates, the valid ones
and how many of the grasps the plan marks valid a freshly built validator of the same
original mesh refuses (the same checks, its own BVH and seeded samples): a check of the
plan's bookkeeping across its rounds (plane, fingertip, turned copies), which must be 0.
Nothing is asserted.

    .venv/bin/python bench/bench_grasps_set.py                 # all 35 objects
    .venv/bin/python bench/bench_grasps_set.py --objects box_a sign_board_a
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sqgrasp.core.grasp_validation import GraspValidator
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import decompose, plan_grasps
from sqgrasp.evaluation.shape_set import load_set_object, set_names


def _row(name: str) -> dict[str, float | int | str]:
    obj = load_set_object(name)
    t0 = time.perf_counter()
    dec = decompose(obj.mesh)
    plan = plan_grasps(obj.mesh, dec.sdf, dec.superquadrics, SPOT)
    seconds = time.perf_counter() - t0
    valid = plan.object_from_grasp[plan.valid]
    again = GraspValidator(obj.mesh, SPOT, sdf=dec.sdf)
    refused = int(np.count_nonzero(~again.validate(valid).valid)) if len(valid) else 0
    return {
        "name": name,
        "variant": obj.variant,
        "sqs": len(dec.superquadrics),
        "candidates": len(plan.valid),
        "valid": len(valid),
        "refused": refused,
        "seconds": seconds,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=None, help="set object names (default all)")
    args = ap.parse_args()
    rows = [_row(n) for n in (args.objects or set_names())]
    rows.sort(key=lambda r: (int(r["valid"]), str(r["name"])))
    print(
        f"{'object':18} {'variant':7} {'SQs':>4} {'candidates':>10} {'valid':>6} {'re-check refused':>16} {'s':>6}"
    )
    for r in rows:
        print(
            f"{r['name']!s:18} {r['variant']!s:7} {r['sqs']:>4} {r['candidates']:>10} "
            f"{r['valid']:>6} {r['refused']:>16} {float(r['seconds']):>6.2f}"
        )
    valid = [int(r["valid"]) for r in rows]
    print(
        f"all {len(rows)}: valid grasps min {min(valid)}, mean {np.mean(valid):.1f}, total "
        f"{sum(valid)}; objects with none: {sum(v == 0 for v in valid)}; refused on re-check: "
        f"{sum(int(r['refused']) for r in rows)}"
    )


if __name__ == "__main__":
    main()
