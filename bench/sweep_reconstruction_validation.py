"""SuperQ-GRASP's validation settings on reconstructed models, swept without re-decomposing.

What ``RECONSTRUCTION_VALIDATION``'s margin and shift buy: each setting replans the grasps of the
evaluation's reconstructed objects, queries them from the evaluation's views (k = 50, the
default ranking) and judges every answer on the ground truth, exactly as ``sqgrasp eval`` does
for SuperQ-GRASP. Decomposing is most of an evaluation's time and does not depend on these
settings, so the reconstructions, their superquadrics and SDFs, the ground truth's SDF and the
views are computed once into ``--cache`` (about 3 minutes for the 19 objects on 2 cores) and
each setting then takes about a minute. The row with the defaults reproduces the full
evaluation's SuperQ-GRASP figures.

Per setting: returned grasps valid on the ground truth (worst objects listed), mean mNum, mTD
[m], geodesic mRD [deg], and, given ``--baselines`` (an evaluation's ``results.csv``, whose
baselines do not depend on these settings), the objects on which SuperQ-GRASP is best on mTD and
on mRD (ties count as best, as in the report); and the planning time summed over the objects.

Not part of ``make bench`` (it is a sweep, not a speed figure). Run::

    .venv/bin/sqgrasp eval --out eval-out        # once, for the baselines' figures
    .venv/bin/python bench/sweep_reconstruction_validation.py --baselines eval-out/results.csv \\
        --setting 2:3 --setting 4:3 --setting 2:0 --setting 2:3:nofloor

Each setting keeps the evaluation's floor under the object (``EvalConfig.superq_floor``: no
finger below the ground truth's lowest z) unless it ends in ``:nofloor``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from sqgrasp.core.grasp_validation import (
    RECONSTRUCTION_VALIDATION,
    GraspValidator,
    level_floor,
)
from sqgrasp.core.pipeline import (
    ALGORITHM_VERSIONS,
    DecomposeParams,
    PlanParams,
    build_sdf,
    decompose,
    make_query_index,
    plan_grasps,
)
from sqgrasp.evaluation.dataset import dataset_names, load_object
from sqgrasp.evaluation.degrade import reconstruct_like_nerf
from sqgrasp.evaluation.harness import (
    METHODS,
    answer_poses,
    full_config,
    object_seed,
    object_views,
    superq_validation,
)
from sqgrasp.evaluation.metrics import evaluate_view, summarise

CFG = full_config()


def decomposed(name: str, cache: Path) -> dict:
    """The object's reconstruction, decomposition, ground-truth SDF and views, computed once
    into ``cache`` (the file is named by the SDF and MP versions, so a changed decomposition
    is recomputed)."""
    path = cache / f"{name}-sdf{ALGORITHM_VERSIONS['sdf']}-mp{ALGORITHM_VERSIONS['mp']}.pkl"
    if path.exists():
        with path.open("rb") as f:
            return pickle.load(f)  # noqa: S301 - our own cache file
    obj = load_object(name, seed=CFG.seed)
    seed = object_seed(CFG.seed, name)
    model = reconstruct_like_nerf(obj.mesh, seed=seed, params=CFG.degrade)
    dec = decompose(model, DecomposeParams(resolution=CFG.resolution))
    item = {
        "gt": obj.mesh,
        "model": model,
        "views": object_views(CFG, obj.mesh, seed),
        "gt_sdf": build_sdf(obj.mesh, DecomposeParams(resolution=CFG.resolution)),
        "sdf": dec.sdf,
        "sqs": dec.superquadrics,
    }
    cache.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        pickle.dump(item, f)
    print(f"  cached {name}", flush=True)
    return item


@functools.cache
def cached(name: str, cache: Path) -> dict:
    """``decomposed`` with the ground-truth judge, read and built once per run and kept for
    every setting."""
    item = dict(decomposed(name, cache))
    item["judge"] = GraspValidator(item["gt"], CFG.gripper, sdf=item["gt_sdf"])
    return item


def baseline_figures(path: Path | None) -> dict[str, list[tuple[float, float]]]:
    """Per object: (mTD, mRD) of every method but SuperQ-GRASP, from an eval's results.csv."""
    if path is None:
        return {}
    out: dict[str, list[tuple[float, float]]] = {}
    with path.open() as f:
        for r in csv.DictReader(f):
            if r["method"] != METHODS[0]:
                out.setdefault(r["object"], []).append((float(r["mTD"]), float(r["mRD"])))
    return out


def run_setting(
    margin_mm: float, shift_mm: float, names: list[str], cache: Path, base: dict, floor: bool
) -> str:
    """One setting's row (see the module docstring); ``floor``: the evaluation's floor under
    each object (``EvalConfig.superq_floor``)."""
    cfg = dataclasses.replace(
        CFG,
        superq_floor=floor,
        superq_validation=dataclasses.replace(
            RECONSTRUCTION_VALIDATION, margin_m=margin_mm / 1000.0, shift_m=shift_mm / 1000.0
        ),
    )
    returned = valid = best_td = best_rd = 0
    summaries, short, plan_s = [], [], 0.0
    for name in names:
        d = cached(name, cache)
        t0 = time.perf_counter()
        params = superq_validation(cfg, floor_plane=level_floor(float(d["gt"].bounds[0, 2])))
        gs = plan_grasps(d["model"], d["sdf"], d["sqs"], CFG.gripper, PlanParams(validation=params))
        plan_s += time.perf_counter() - t0
        index = make_query_index(gs, d["sqs"])
        judge = d["judge"]
        views = []
        for v in d["views"]:
            poses = answer_poses(index.query(v.object_from_gripper, k=CFG.top_k).grasps)
            ok = judge.validate(poses).valid
            returned, valid = returned + len(poses), valid + int(ok.sum())
            if not ok.all():
                short.append(f"{name} {int((~ok).sum())}")
            views.append(evaluate_view(v.object_from_gripper, poses, ok))
        s = summarise(views)
        summaries.append(s)
        # A NaN baseline (no valid view) never beats: `not (nan < x)`.
        others = base.get(name, [])
        best_td += all(not (td < s.mTD) for td, _ in others)
        best_rd += all(not (rd < s.mRD) for _, rd in others)
    wins = f"best on mTD / mRD {best_td} / {best_rd} of {len(names)}, " if base else ""
    fails = ", ".join(short[:8]) or "none"
    return (
        f"margin {margin_mm:g} mm, shift {shift_mm:g} mm, {'floor' if floor else 'no floor'}: "
        f"valid on the GT {valid} of {returned} "
        f"({100.0 * valid / max(returned, 1):.2f} %), mean mNum "
        f"{np.mean([s.mNum for s in summaries]):.1f}, mTD "
        f"{np.nanmean([s.mTD for s in summaries]):.3f} m, mRD "
        f"{np.nanmean([s.mRD for s in summaries]):.1f} deg, {wins}planning {plan_s:.1f} s; "
        f"views with refused grasps: {fails}"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cache", type=Path, default=Path("eval-cache"), help="cache folder")
    p.add_argument("--objects", nargs="*", default=None, help="default: every dataset object")
    p.add_argument("--baselines", type=Path, help="an eval's results.csv (best-on counts)")
    p.add_argument(
        "--setting",
        action="append",
        default=None,
        help="MARGIN_MM:SHIFT_MM[:nofloor] (repeatable; default: RECONSTRUCTION_VALIDATION's "
        "2:3 with the evaluation's floor; nofloor: without it)",
    )
    args = p.parse_args(argv)
    names = list(args.objects or dataset_names())
    base = baseline_figures(args.baselines)
    for spec in args.setting or ["2:3"]:
        fields = spec.split(":")
        try:
            if fields[2:] not in ([], ["nofloor"]):
                raise ValueError(spec)
            margin_mm, shift_mm = float(fields[0]), float(fields[1])
        except (ValueError, IndexError):
            p.error(f"--setting {spec!r}: expected MARGIN_MM:SHIFT_MM[:nofloor], e.g. 2:3")
        floor = len(fields) == 2
        print(run_setting(margin_mm, shift_mm, names, args.cache, base, floor), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
