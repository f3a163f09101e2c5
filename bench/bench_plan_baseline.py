"""Planning time per object and validations per second: this checkout against a baseline, same run.

Issue 20's targets: planning per object at most 2x the code before its richer candidates
(``--baseline``, default ``9a10492``, the commit before them) and validations per second
unchanged. For each evaluation object this checkout makes the reconstructed model (as
``sqgrasp eval`` does), decomposes it once and writes the mesh, its SDF and the SQs to a
temporary folder; then both codes plan grasps on exactly those inputs, each in its own
process (the baseline from ``git archive`` of its ``services/``), alternating baseline and
current ``--rounds`` times so both see the same load; the least time of the rounds counts.

Per object and code: candidates validated (all rounds of ``plan_grasps``: plane candidates,
fingertip copies, turned copies), valid, planning seconds (validator set-up and
``plan_grasps``, as the evaluation's ``superq_plan`` stage, with the validation settings that
code's evaluation uses on a reconstructed model) and validations per second
(poses validated over the seconds inside ``GraspValidator.validate``), in the plan's own mix
of poses and on one fixed set (this checkout's plane candidates, validated by both codes'
validators: the mix differs, since turned copies of valid grasps all reach the antipodal
test while most plane candidates stop at a collision). Nothing is asserted;
the figures depend on the machine's load, so read the ratios.

    .venv/bin/python bench/bench_plan_baseline.py                    # all 19 objects
    .venv/bin/python bench/bench_plan_baseline.py --objects chair_1 cart_1 --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

from sqgrasp.core.grasp_sampling import SamplingParams, sample_candidates
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import DecomposeParams, decompose
from sqgrasp.evaluation.dataset import dataset_names, load_object
from sqgrasp.evaluation.degrade import DegradeParams, reconstruct_like_nerf
from sqgrasp.evaluation.harness import object_seed

REPO = Path(__file__).resolve().parents[1]
BASELINE = "9a10492"

#: Run in each code's own process: plan on the saved inputs, print one JSON line per object.
CHILD = r"""
import json, sys, time
import numpy as np, trimesh
from sqgrasp.core.grasp_validation import GraspValidator, ValidationParams
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import PlanParams, plan_grasps
from sqgrasp.evaluation.harness import EvalConfig

# The validation the code's evaluation plans a reconstructed model with (before
# RECONSTRUCTION_VALIDATION: the paper's ValidationParams()).
PARAMS = getattr(EvalConfig(objects=("x",)), "superq_validation", ValidationParams())
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.superquadric import Superquadric

def plan(path):
    d = np.load(path)
    mesh = trimesh.Trimesh(d["vertices"], d["faces"], process=False)
    sdf = SDFGrid(d["sdf"], d["origin"], float(d["spacing"]), float(d["truncation"]))
    sqs = [Superquadric(tuple(e), tuple(s), p) for e, s, p in zip(d["eps"], d["scale"], d["pose"])]
    t0 = time.perf_counter()
    v = GraspValidator(mesh, SPOT, sdf=sdf, params=PARAMS)
    inner, tally = v.validate, {"poses": 0, "seconds": 0.0}
    def counted(g):
        t = time.perf_counter()
        r = inner(g)
        tally["seconds"] += time.perf_counter() - t
        tally["poses"] += len(r.valid)
        return r
    v.validate = counted
    gs = plan_grasps(mesh, sdf, sqs, SPOT, PlanParams(validation=PARAMS), validator=v)
    seconds = time.perf_counter() - t0
    t = time.perf_counter()
    inner(d["fixed"])  # the same poses for both codes
    fixed_s = time.perf_counter() - t
    return {"candidates": len(gs.valid), "valid": int(gs.valid.sum()), "plan_s": seconds,
            "validated": tally["poses"], "validate_s": tally["seconds"],
            "fixed": len(d["fixed"]), "fixed_s": fixed_s}

paths = sys.argv[1:]
plan(paths[0])  # warm-up: first-call costs (imports, caches) are not planning time
for p in paths:
    print(json.dumps({"path": p, **plan(p)}), flush=True)
"""


def _inputs(names: list[str], folder: Path) -> list[Path]:
    """The reconstructed model, its SDF and SQs per object, as the evaluation makes them."""
    paths = []
    for name in names:
        obj = load_object(name)
        model = reconstruct_like_nerf(obj.mesh, seed=object_seed(0, name), params=DegradeParams())
        dec = decompose(model, DecomposeParams())
        sqs = dec.superquadrics
        path = folder / f"{name}.npz"
        np.savez(
            path,
            vertices=np.asarray(model.vertices),
            faces=np.asarray(model.faces),
            sdf=dec.sdf.values,
            origin=dec.sdf.origin,
            spacing=dec.sdf.spacing,
            truncation=dec.sdf.truncation,
            eps=np.array([s.epsilon for s in sqs]),
            scale=np.array([s.scale for s in sqs]),
            pose=np.array([s.object_from_sq for s in sqs]),
            fixed=sample_candidates(sqs, SPOT, SamplingParams())[0],
        )
        print(f"  {name}: {len(sqs)} SQs", file=sys.stderr, flush=True)
        paths.append(path)
    return paths


def _baseline_tree(rev: str, folder: Path) -> Path:
    """``services/`` of ``rev`` extracted under ``folder`` (no worktree is registered)."""
    archive = folder / "baseline.tar"
    with archive.open("wb") as f:
        subprocess.run(["git", "-C", str(REPO), "archive", rev, "services"], stdout=f, check=True)
    with tarfile.open(archive) as t:
        t.extractall(folder / "baseline", filter="data")
    return folder / "baseline" / "services"


def _run(services: Path, paths: list[Path]) -> dict[str, dict[str, float]]:
    env = {**os.environ, "PYTHONPATH": str(services)}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, *map(str, paths)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {Path(r.pop("path")).stem: r for r in rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=None, help="dataset names (default all)")
    ap.add_argument("--baseline", default=BASELINE, help=f"git revision (default {BASELINE})")
    ap.add_argument("--rounds", type=int, default=2, help="alternating runs of each code")
    args = ap.parse_args()
    names = args.objects or list(dataset_names())
    with tempfile.TemporaryDirectory(prefix="sqgrasp-bench-plan-") as tmp:
        folder = Path(tmp)
        print("inputs (reconstruct, decompose):", file=sys.stderr)
        paths = _inputs(names, folder)
        trees = {"baseline": _baseline_tree(args.baseline, folder), "current": REPO / "services"}
        best: dict[str, dict[str, dict[str, float]]] = {"baseline": {}, "current": {}}
        for r in range(args.rounds):
            for code, tree in trees.items():
                print(f"round {r + 1}: {code}", file=sys.stderr, flush=True)
                for name, row in _run(tree, paths).items():
                    kept = best[code].get(name)
                    if kept is None or row["plan_s"] < kept["plan_s"]:
                        best[code][name] = row
    _print(names, best, args.baseline)


def _print(names: list[str], best: dict[str, dict[str, dict[str, float]]], rev: str) -> None:
    b, c = best["baseline"], best["current"]
    print(f"baseline {rev} against the current checkout (least of the rounds)")
    print(
        f"{'object':22} {'validated b/c':>15} {'valid b/c':>13} {'plan s b/c':>13} "
        f"{'ratio':>6} {'same-pose valid./s b/c':>23} {'ratio':>6}"
    )
    ratios, rates = [], []
    for n in names:
        rb = b[n]["fixed"] / b[n]["fixed_s"]
        rc = c[n]["fixed"] / c[n]["fixed_s"]
        ratio = c[n]["plan_s"] / b[n]["plan_s"]
        ratios.append(ratio)
        rates.append(rc / rb)
        print(
            f"{n:22} {b[n]['validated']:>7.0f}/{c[n]['validated']:<7.0f} "
            f"{b[n]['valid']:>6.0f}/{c[n]['valid']:<6.0f} "
            f"{b[n]['plan_s']:>6.2f}/{c[n]['plan_s']:<6.2f} {ratio:>6.2f} "
            f"{rb:>11.0f}/{rc:<11.0f} {rc / rb:>6.2f}"
        )
    tb = sum(b[n]["plan_s"] for n in names)
    tc = sum(c[n]["plan_s"] for n in names)

    def rate(rows: dict[str, dict[str, float]], poses: str, secs: str) -> float:
        return sum(rows[n][poses] for n in names) / sum(rows[n][secs] for n in names)

    fb, fc = rate(b, "fixed", "fixed_s"), rate(c, "fixed", "fixed_s")
    mb, mc = rate(b, "validated", "validate_s"), rate(c, "validated", "validate_s")
    print(
        f"all: plan {tb:.1f} s / {tc:.1f} s = {tc / tb:.2f}x (per object {min(ratios):.2f}-"
        f"{max(ratios):.2f}x, median {float(np.median(ratios)):.2f}x); validations/s on the "
        f"same poses {fb:.0f} / {fc:.0f} = {fc / fb:.2f}x (per object median "
        f"{float(np.median(rates)):.2f}x); in each plan's own mix {mb:.0f} / {mc:.0f} = "
        f"{mc / mb:.2f}x"
    )


if __name__ == "__main__":
    main()
