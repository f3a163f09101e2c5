"""Model building speed and quality: seconds per stage and volume IoU, box and chair.

Per object: synthetic views are rendered (ray-cast, textured, Lambert; rings below, level
with and above the object so the underside is seen), then ``build_model`` runs with the
given poses in two variants, in the same run, on the same views:

- **hull** (the default): the silhouettes' visual hull starts the density empty outside it,
  rays are sampled only in the hull's bounding box, and training draws only the pixels whose
  rays can meet it (foreground plus a 2-pixel rim).
- **dense** (baseline, ``BuildOptions(hull=False)``): no prior; every pixel trained, the
  samples spread over the whole object box -- the plain voxel radiance field.

Both use the same grid, samples, batch and iterations, so their seconds per step are alike
and the ratios that matter are the IoU and the bounds error; a third row runs the hull
variant with half the iterations to show how much training it needs. A 3-step build first
warms torch up.

Measured (2-core CPU shared with other jobs, so seconds vary by up to 3x between runs; IoU
and bounds are deterministic and the same with 1 or 2 threads), 24 views of 128 x 96, 64^3,
200 steps: box -- hull 9.1 s train + 2.3 s carve, IoU 0.946, bounds within 1.2 cm; dense
10.3 s, IoU 0.483, bounds 20.9 cm off (phantom density that no view clears). chair2 --
hull IoU 0.498, bounds 1.3 cm; dense 0.013. The chair's slats and legs are 1-2 voxels
(1.8 cm) and 1-2 pixels thick here: the evaluation's NeRF-like degradation of the same chair
(``evaluation.degrade``, 96^3) scores 0.64 against it. IoU is against the true mesh
(``quality.mesh_volume_iou``, 64^3). torch runs with 2 intra-op threads; the device is chosen
automatically (CUDA when torch sees a GPU).

Run: ``.venv/bin/python bench/bench_model.py`` (``--quick`` for a smaller setting).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import trimesh

from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.model_builder.build import BuildOptions, build_model
from sqgrasp.model_builder.camera import SPOT_HAND_CAMERA, orbit_poses
from sqgrasp.model_builder.quality import mesh_volume_iou
from sqgrasp.model_builder.radiance_field import FieldParams, select_device
from sqgrasp.model_builder.synthetic import views

CHAIR = Path(__file__).resolve().parents[1] / "tests" / "data" / "mp-chair2.obj"
ELEVATIONS = (-30.0, 10.0, 50.0)


def objects() -> dict[str, trimesh.Trimesh]:
    box = trimesh.creation.box((0.4, 0.3, 0.2))
    chair = load_mesh(CHAIR)
    chair.apply_transform(
        trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])
    )  # y-up -> z-up
    chair.apply_translation(-chair.bounds.mean(axis=0))
    return {"box 0.4x0.3x0.2 m": box, "chair2 (0.39x0.51x0.77 m)": chair}


def run(quick: bool, threads: int, resolution: int | None) -> None:
    torch.set_num_threads(threads)
    n_views = 18 if quick else 24
    side = 96 if quick else 128
    intr = SPOT_HAND_CAMERA.scaled(side / SPOT_HAND_CAMERA.width)
    field = FieldParams(
        resolution=resolution or (40 if quick else 64),
        samples_per_ray=48,
        rays_per_batch=2048,
        iterations=100 if quick else 200,
        seed=0,
    )
    base = BuildOptions(max_image_side=side, field=field)
    variants = {
        "hull": base,
        "dense (baseline)": replace(base, hull=False),
        "hull, half the iterations": replace(
            base, field=replace(field, iterations=field.iterations // 2)
        ),
    }
    print(
        f"device {select_device(field.device)}, torch threads {torch.get_num_threads()}, {n_views} views "
        f"{intr.width}x{intr.height}, grid {field.resolution}^3, {field.samples_per_ray} samples/ray, "
        f"{field.rays_per_batch} rays/step, {field.iterations} steps"
    )
    # Warm-up: torch's first steps (allocator, kernels) are not what is being measured.
    objs = objects()
    warm = objs["box 0.4x0.3x0.2 m"]
    build_model(
        views(warm, intr, orbit_poses(6, 1.2, ELEVATIONS)),
        intr,
        replace(base, field=replace(field, iterations=3)),
    )
    for name, mesh in objs.items():
        # The bounding sphere spans 90% of the narrower field of view.
        half_fov = np.arctan(0.5 * intr.height / intr.fy)
        radius = 0.5 * float(np.linalg.norm(mesh.extents)) / np.sin(0.9 * half_fov)
        poses = orbit_poses(n_views, radius, ELEVATIONS)
        t0 = time.perf_counter()
        imgs = views(mesh, intr, poses)
        render_s = time.perf_counter() - t0
        print(
            f"\n{name}: camera ring radius {radius:.2f} m, render {render_s:.2f} s "
            f"({1000 * render_s / n_views:.1f} ms/view)"
        )
        print(
            f"  {'variant':28s} {'hull s':>7s} {'train s':>8s} {'carve s':>8s} {'mesh s':>7s} {'total s':>8s} "
            f"{'IoU':>6s} {'bounds err cm':>14s} {'faces':>6s}"
        )
        rows = {}
        for vname, opts in variants.items():
            res = build_model(imgs, intr, opts)
            sec = res.info["seconds"]
            total = sum(sec.values())
            iou = mesh_volume_iou(res.mesh, mesh)
            err = 100 * float(np.abs(res.mesh.bounds - mesh.bounds).max())
            rows[vname] = (total, iou, err)
            print(
                f"  {vname:28s} {sec['hull']:7.2f} {sec['train']:8.2f} {sec['carve']:8.2f} {sec['mesh']:7.2f} {total:8.2f} "
                f"{iou:6.3f} {err:14.1f} {len(res.mesh.faces):6d}"
            )
        h, d = rows["hull"], rows["dense (baseline)"]
        print(
            f"  ratios hull/dense: time {h[0] / d[0]:.2f}, IoU {h[1] / d[1]:.3f}, "
            f"bounds error {h[2] / max(d[2], 1e-9):.2f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer, smaller views and a coarser grid")
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument(
        "--resolution", type=int, default=None, help="grid side (default 64; 40 with --quick)"
    )
    args = ap.parse_args()
    run(args.quick, args.threads, args.resolution)


if __name__ == "__main__":
    main()
