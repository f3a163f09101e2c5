"""Locating stored objects in hand-camera images (perception.locate): accuracy, refusals, seconds.

Scenes: the shared chairs (mp-chair2, mp-chair6) and one object of each of five categories
of ``evaluation/objects.py`` (cart, bucket, box, suitcase, table; seed 0), each with the
references the service makes for an uploaded mesh (``perception.references``: 80 views
and 40 nearer ones rendered with the procedural texture, default lighting). Queries: Spot's hand camera
(640 x 480, f = 552 px) at 1.2-2.5 m from the object's centre, any azimuth, elevations
5-50 deg, under another light (direction, ambient and brightness changed); every third view
has 20% of the object's pixels covered by a flat occluder 0.3 m in front of it (in the
colour and the depth). Refusals: a view of another object (the next scene's) and a blank
frame, against each object's references.

Figures per object, without and with the depth image: median and worst rotation error
[deg], median translation error as a share of the distance, the share of views within
5 deg / 5%, the views found but outside them (``off``: a wrong pose given; the rest of the
views not within were refused), refusals of wrong objects / blank frames, median wall and CPU seconds per locate (the CPU time is what an idle 2-core machine
would take: the work is single-threaded but for numpy's matrix products).
Baseline in the same run: the colour-only pose from the single closest reference
(``pool=1``, as the paper's code), on the same views.

Run: ``.venv/bin/python bench/bench_locate.py [--views N] [--objects a b ...] [--seed S ...]``
(the default, 12 views per object, takes ~10 min on 2 cores; each further seed reuses the
references, made once per object).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import FailedPrecondition
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.evaluation.objects import BUILDERS
from sqgrasp.model_builder.camera import SPOT_HAND_CAMERA, look_at
from sqgrasp.model_builder.render import render
from sqgrasp.perception.locate import locate
from sqgrasp.perception.object_pose import sift_features, solve_pnp
from sqgrasp.perception.references import (
    N_VIEWS,
    ReferenceSet,
    rendered_references,
    texture_cell,
)

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
SUN = np.array([-0.6, -0.3, 0.75])
QUERY_LIGHT = {"light": SUN / np.linalg.norm(SUN), "ambient": 0.2, "gain": 0.85}
OCCLUDED_SHARE = 0.2
MODES = ("pool=1", "colour", "depth")


def scenes(names: list[str] | None) -> dict[str, trimesh.Trimesh]:
    out = {
        "chair2": load_mesh(DATA / "mp-chair2.obj"),
        "chair6": load_mesh(DATA / "mp-chair6.obj"),
    }
    for cat in ("cart", "bucket", "box", "suitcase", "table"):
        out[cat] = BUILDERS[cat](np.random.default_rng(0))
    return {k: v for k, v in out.items() if not names or k in names}


def occlude(rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cover OCCLUDED_SHARE of the object's pixels from its left edge with a flat grey board
    0.3 m in front of the object."""
    seen = depth > 0
    cols = np.cumsum(seen.sum(axis=0)) / max(1, seen.sum())
    c1 = int(np.searchsorted(cols, OCCLUDED_SHARE)) + 1
    rows = np.flatnonzero(seen.any(axis=1))
    rgb, depth = rgb.copy(), depth.copy()
    r0, r1 = rows[0], rows[-1] + 1
    rgb[r0:r1, :c1] = 128
    near = depth[seen].min() - 0.3
    depth[r0:r1, :c1] = max(near, 0.2)
    return rgb, depth


def queries(mesh: trimesh.Trimesh, n: int, seed: int) -> list[tuple]:
    """(rgb, depth, object_from_camera, distance, occluded) of n seeded hand-camera views."""
    rng = np.random.default_rng(seed)
    centre, cell = mesh.bounds.mean(axis=0), texture_cell(mesh)
    out = []
    for i in range(n):
        a, e, r = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(5, 50)), rng.uniform(1.2, 2.5)
        eye = centre + r * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        pose = look_at(eye, centre + rng.normal(0, 0.05, 3))  # not always dead centre
        rgb, depth = render(mesh, SPOT_HAND_CAMERA, pose, cell=cell, **QUERY_LIGHT)
        occluded = i % 3 == 2
        if occluded:
            rgb, depth = occlude(rgb, depth)
        out.append((rgb, depth, pose, r, occluded))
    return out


def errors(est_object_from_camera: np.ndarray, true_object_from_camera: np.ndarray) -> tuple:
    """(rotation [deg], translation [m]) of the object's pose in the camera frame."""
    a, b = np.linalg.inv(est_object_from_camera), np.linalg.inv(true_object_from_camera)
    rot = np.degrees(Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude())
    return float(rot), float(np.linalg.norm(a[:3, 3] - b[:3, 3]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--objects", nargs="*", default=None)
    ap.add_argument("--reference-views", type=int, default=N_VIEWS)
    ap.add_argument(
        "--seed", type=int, nargs="+", default=[1], help="the query views' seeds (default 1)"
    )
    ap.add_argument(
        "--modes",
        nargs="+",
        default=list(MODES),
        choices=MODES,
        help="pool=1 (the baseline), colour, depth (default all)",
    )
    args = ap.parse_args()
    print(
        f"cores {os.cpu_count()}, load {os.getloadavg()[0]:.1f} (s: wall seconds per locate; cpu s: this process's CPU seconds, the wall time on an idle machine)"
    )
    meshes = scenes(args.objects)
    names = list(meshes)
    header = (
        f"{'object':<9} {'seed':>4} {'mode':<10} {'found':>6} {'r med':>6} {'r max':>6} {'t med %':>7} "
        f"{'5deg/5%':>8} {'off':>4} {'wrong':>6} {'blank':>6} {'s med':>6} {'s max':>6} "
        f"{'cpu s':>6}"
    )
    print(header + "\n" + "-" * len(header))
    blank = np.full((SPOT_HAND_CAMERA.height, SPOT_HAND_CAMERA.width, 3), 255, np.uint8)
    for j, name in enumerate(names):
        t0 = time.perf_counter()
        refs = rendered_references(meshes[name], n_views=args.reference_views)
        t_refs = time.perf_counter() - t0
        for seed in args.seed:
            other = names[(j + 1) % len(names)]
            run_seed(name, other, meshes, refs, args.views, seed, blank, args.modes)
        print(
            f"{'':<9} references: {len(refs.views)} views, {refs.keypoints} keypoints, {t_refs:.1f} s (once per object)"
        )


def run_seed(
    name: str,
    other_name: str,
    meshes: dict[str, trimesh.Trimesh],
    refs: ReferenceSet,
    n_views: int,
    seed: int,
    blank: np.ndarray,
    modes: list[str],
) -> None:
    """One row per mode: ``name``'s views of ``seed`` against its references ``refs``, and
    ``other_name``'s views (the same seed) and a blank frame, to be refused."""
    views = {k: queries(meshes[k], n_views, seed=seed) for k in {name, other_name}}
    other = views[other_name] if other_name != name else []
    for mode in modes:
        rot, rel, secs, cpu, found = [], [], [], [], 0
        for rgb, depth, pose, dist, _ in views[name]:
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                if mode == "pool=1":
                    sol = solve_pnp(sift_features(rgb), list(refs.views), SPOT_HAND_CAMERA, pool=1)
                    est = np.linalg.inv(sol.camera_from_object)
                else:
                    d = depth if mode == "depth" else None
                    est = locate(rgb, SPOT_HAND_CAMERA, np.eye(4), refs, depth=d).object_from_camera
            except FailedPrecondition:
                secs.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                rot.append(180.0)
                rel.append(1.0)
                continue
            secs.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            found += 1
            r, t = errors(est, pose)
            rot.append(r)
            rel.append(t / dist)
        wrong = blank_ok = 0
        if mode != "pool=1":
            for rgb, depth, *_ in other:
                try:
                    locate(
                        rgb,
                        SPOT_HAND_CAMERA,
                        np.eye(4),
                        refs,
                        depth=depth if mode == "depth" else None,
                    )
                except FailedPrecondition:
                    wrong += 1
            try:
                locate(
                    blank,
                    SPOT_HAND_CAMERA,
                    np.eye(4),
                    refs,
                    depth=np.zeros(blank.shape[:2]) if mode == "depth" else None,
                )
            except FailedPrecondition:
                blank_ok = 1
        rot_a, rel_a = np.array(rot), np.array(rel)
        within = np.mean((rot_a <= 5.0) & (rel_a <= 0.05))
        # Found but outside 5 deg / 5 %: a wrong pose given (a refusal is 180 deg, 100 %).
        off = found - int(np.count_nonzero((rot_a <= 5.0) & (rel_a <= 0.05)))
        print(
            f"{name:<9} {seed:>4} {mode:<10} {found:>3}/{len(rot):<2} {np.median(rot_a):6.2f} "
            f"{rot_a.max():6.2f} {100 * np.median(rel_a):7.3f} {100 * within:7.0f}% {off:>4} "
            + (
                f"{wrong:>3}/{len(other):<2} {blank_ok:>4}/1 "
                if mode != "pool=1"
                else f"{'-':>6} {'-':>6} "
            )
            + f"{np.median(secs):6.2f} {np.max(secs):6.2f} {np.median(cpu):6.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
