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

The issue-16 targets (``--target``, ``--pose-free``): chair2 scaled to 0.9 m, 60 views of
256 x 192 px (the Spot hand camera scaled), the coarse-to-fine sparse field beside today's
dense 64^3 builder; IoU here is ``mesh_volume_iou`` at 160^3, Chamfer ``mesh_chamfer``.
Measured 2026-12-24 (``--target --pose-free``, 2 threads, load average 1.9-3.6): sparse
field IoU 0.602, Chamfer 8.0 mm = 0.68 % of the diagonal, 215 s CPU, 115 s wall; today's
builder in the same run IoU 0.491, 14.7 mm = 1.26 %, 62 s CPU. The textured room, same run:
pycolmap registered 60 of 60 (35 s CPU), camera centres RMS 1.6 mm (max 3.1 mm) after a
similarity (pycolmap was not bit-repeatable between runs then: 1.7 / 3.2 mm in another; it is
since d31df11, one thread and a seeded RANSAC); the known
camera distance gave the scale within 0.05 %; the mesh on those poses with the generator's
masks: IoU 0.503, Chamfer 9.9 mm = 0.85 %. (2026-12-21, before the surface rule was made
conservative about the pixel grid and unseen space outside: IoU 0.526 / 0.491; pose-free
0.382, 3.4 %.) What holds the sparse IoU at 0.60 is the field's depth, not the rule: with
the true depth maps in its place the same rule gives 0.973 (``coarse_to_fine``'s docstring);
more training helps: 900 steps (the same build run from a script; ``--steps 900`` now) gave
the known-pose chair IoU 0.681, Chamfer 0.56 %,
194 s wall, 372 s CPU (load 1.6-1.9; the pose-free part not run); a 2 cm texture cell
instead of the default 7.5 cm, 300 steps: 0.607 (no gain). Since then the default budget
is 900 steps of 1024 rays (was 300 of 2048): the sparse variant built by a script on the
same views (1 torch thread, load 7-11) gave IoU 0.669, Chamfer 0.60 %, 213 s CPU (2048 x
300: 0.602, 0.68 %, ~170 s CPU before the faster corner gather); 1024 x 600 0.641, 512 x
1200 0.656. A distortion loss (mip-NeRF 360's, per sample spacing) lowered it: weight 1e-3
0.499, 1e-2 0.454 (it pulls the weight to the front of the hull); 70 % of the steps at the
finest level instead of 40 %: 0.593. ``--target`` on 6922a75 (2 threads, 22:10-22:31 UTC,
load 4.7-7.8): sparse field IoU 0.669, Chamfer 7.0 mm = 0.60 %, 525 s CPU, 886 s wall;
today's builder in the same run IoU 0.491, 1.26 % (as before), 200 s CPU, 310 s wall, where
it took 62 s CPU / 39 s wall at load 1.9-3.6: that load inflates wall time about 8x, so the
sparse build is about 110-120 s wall on a quiet 2-core machine (an estimate). Rerun at
22:41-22:47 (load 1.3-3.1): sparse 0.669 / 0.60 %, 362 s CPU, 304 s wall (just over the
5 minutes); the dense row 90 s CPU, 75 s wall (1.9x its 39 s of before). Two 2-thread runs
gave 300,832 and 300,840 faces (the same IoU and Chamfer): not bit-repeatable with 2
threads (the corner gather's backward is; the cause is elsewhere, not found). Still so on
d31df11 (2026-12-25: 300,832 and 300,840 faces again, IoU 0.669 both, 315 / 325 s wall beside
an eval), while the pose-free room builds (128 cells) are bit-identical since pycolmap is;
torch.use_deterministic_algorithms(True) objects to no op, and 30-step builds of the same chair
are identical, so the drift builds up over the long run (MKL's alignment-dependent paths are
a guess, not checked). 512 rays x
1800 steps (script, 1 thread, load 3.5): IoU 0.681, Chamfer 0.58 %, 242 s CPU.

2026-12-25: most of the chair's false volume (31 % of the build) is one fog slab under the
seat that only the low ring sees through; its colour matches the seat behind it. Starting the
sparse field nearly clear (raw -6.9 instead of -3) and carrying to the next level only
vertices with optical depth 0.5 per voxel (instead of 0.02) gave IoU 0.825, Chamfer 0.30 %
here (1 thread, 154 s CPU) and pose-free without masks 0.585 / 0.70 %, but hollowed solids
(a box's inside is never seen, stays clear and is cut: box_1 in the room 0.918 -> 0.458;
also carrying what is hidden behind the depth in every view: 0.805, chair 0.762), so it was
reverted (a420c47). End to end on the six-object room capture (``sqgrasp eval --variant built
--built-capture room --objects box_1 chair_1 folding_chair_1 mp_chair2 mp_chair6 table_1``),
SuperQ-GRASP's mNum on the built mesh over its mNum on the true one averaged 72.2 % on main,
76.0 % with the clear start and 73.5 % with the hidden vertices carried too (chair_1 68 -> 56 %);
box_1 stays at 0-12 % either way. Its room-built mesh (before a8574e3) is porous and bumpy: its
side walls a median 9 mm inside the true ones, its base bulging out (14 mm at the 90th
percentile), genus 174. Marching Primitives fits it with 272 small SQs, whose candidates nearly
all collide with the model itself (20,455 of 20,457; the handle gap stays open). Most of the
pores were cones carved by one view's isolation mask; two silhouette votes (a8574e3) give 76.0 %
on the six, box_1 7 %.

Run: ``.venv/bin/python bench/bench_model.py`` (``--quick`` for a smaller setting;
``--target [--pose-free] --threads 1`` for the chair2 targets).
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
from sqgrasp.model_builder.build import BuildOptions, ImageInput, build_model, decode_image
from sqgrasp.model_builder.camera import SPOT_HAND_CAMERA, orbit_poses
from sqgrasp.model_builder.quality import mesh_chamfer, mesh_volume_iou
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
        levels=1,  # the dense field; the coarse-to-fine one is measured by run_chair_target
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


def chair_09() -> trimesh.Trimesh:
    """chair2, z up, scaled to 0.9 m tall (0.46 x 0.59 x 0.90 m), centred."""
    chair = objects()["chair2 (0.39x0.51x0.77 m)"]
    chair.apply_scale(0.9 / chair.extents.max())
    chair.apply_translation(-chair.bounds.mean(axis=0))
    return chair


def _measure(name: str, built: trimesh.Trimesh, truth: trimesh.Trimesh, cpu: float, wall: float):
    diag = float(np.linalg.norm(truth.extents))
    iou = mesh_volume_iou(built, truth, resolution=160)
    chamfer = mesh_chamfer(built, truth)
    print(
        f"  {name:44s} IoU {iou:.3f}  Chamfer {1000 * chamfer:5.1f} mm = {100 * chamfer / diag:.2f} % "
        f"of the diagonal  CPU {cpu:6.1f} s  wall {wall:6.1f} s  faces {len(built.faces)}"
    )


def run_chair_target(
    threads: int, n_views: int, pose_free: bool, steps: int = FieldParams().iterations
) -> None:
    """The issue's targets: chair2 at 0.9 m, ``n_views`` views of 256 x 192 px.

    Known poses on a plain background: the coarse-to-fine sparse field (defaults: 64 -> 128 ->
    256 cells, 900 steps of 1024 rays) beside today's builder (dense 64^3, 128 px images). Then, with
    ``pose_free``, the same chair standing in the textured room (``synthetic.room_capture``):
    pycolmap's poses (registered views, camera centres after a similarity to the truth), and
    the mesh built on them with the scale from one known camera distance, aligned to the
    truth by that similarity: once with the generator's masks, once without (the object
    isolated by the region the cameras look at, ``model_builder.isolate``).
    """
    torch.set_num_threads(threads)
    chair = chair_09()
    intr = SPOT_HAND_CAMERA.scaled(256 / SPOT_HAND_CAMERA.width)
    half_fov = np.arctan(0.5 * intr.height / intr.fy)
    radius = 0.5 * float(np.linalg.norm(chair.extents)) / np.sin(0.9 * half_fov)
    poses = orbit_poses(n_views, radius, ELEVATIONS)
    imgs = views(chair, intr, poses)
    print(
        f"\nchair2 at 0.9 m, {n_views} views {intr.width}x{intr.height}, ring radius "
        f"{radius:.2f} m, torch threads {threads}, device {select_device('cpu')}"
    )
    variants = {
        "coarse-to-fine sparse field (default)": BuildOptions(
            max_image_side=256,
            field=FieldParams(iterations=steps),
        ),
        "today's builder (dense 64^3, 128 px)": BuildOptions(
            field=FieldParams(
                resolution=64, levels=1, samples_per_ray=64, rays_per_batch=4096, iterations=300
            )
        ),
    }
    for name, opts in variants.items():
        opts = replace(opts, field=replace(opts.field, device="cpu", seed=0))
        t0, c0 = time.perf_counter(), time.process_time()
        res = build_model(imgs, intr, opts)
        _measure(name, res.mesh, chair, time.process_time() - c0, time.perf_counter() - t0)
    if not pose_free:
        return
    from sqgrasp.model_builder.poses import align_cameras, estimate_poses
    from sqgrasp.model_builder.synthetic import room_capture

    cap = room_capture(chair, intr, n_views, seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    pixels = [decode_image(v, intr) for v in cap.images]
    est = estimate_poses(pixels, intr, seed=0)
    ok = [i for i, p in enumerate(est.world_from_camera) if p is not None]
    fit = align_cameras(est.world_from_camera, list(cap.poses))
    print(
        f"  textured room: pycolmap registered {len(ok)} of {n_views} views in "
        f"{time.perf_counter() - t0:.0f} s (CPU {time.process_time() - c0:.0f} s); camera "
        f"centres after a similarity: RMS {1000 * fit.rms_m:.1f} mm, "
        f"max {1000 * fit.max_m:.1f} mm"
    )
    i, j = ok[0], ok[len(ok) // 2]
    known = float(np.linalg.norm(cap.poses[i][:3, 3] - cap.poses[j][:3, 3]))
    unposed = [ImageInput(v.name, v.data) for v in cap.images]
    opts = BuildOptions(max_image_side=256, camera_distance=(i, j, known))
    standing = chair.copy()
    standing.apply_transform(cap.world_from_object)  # the chair as it stands in the room
    for label, masks in (("masks", cap.masks), ("no masks: region", None)):
        t0, c0 = time.perf_counter(), time.process_time()
        res = build_model(unposed, intr, opts, masks=masks)
        # The mesh is metric in the build's SfM frame: the similarity of its own camera centres
        # to the true ones (its scale is what the known distance left, up to the fit) takes it
        # to the truth's frame.
        own = align_cameras(res.world_from_camera, list(cap.poses))
        mesh = res.mesh.copy()
        mesh.apply_transform(own.to_known)
        print(
            f"  scale source: {res.info['scale_source']}; residual scale factor {own.scale:.4f}; "
            f"isolation: {res.info['isolation']}"
        )
        _measure(
            f"pose-free (pycolmap poses, known distance, {label})",
            mesh,
            standing,
            time.process_time() - c0,
            time.perf_counter() - t0,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer, smaller views and a coarser grid")
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument(
        "--resolution", type=int, default=None, help="grid side (default 64; 40 with --quick)"
    )
    ap.add_argument(
        "--target",
        action="store_true",
        help="the issue's chair2 targets (60 views of 256 x 192 px) instead of the box/chair rows",
    )
    ap.add_argument("--views", type=int, default=60, help="views of the --target chair")
    ap.add_argument("--pose-free", action="store_true", help="with --target: the textured room too")
    ap.add_argument(
        "--steps",
        type=int,
        default=FieldParams().iterations,
        help="with --target: training steps of the sparse field (default: %(default)s)",
    )
    args = ap.parse_args()
    if args.target:
        run_chair_target(args.threads, args.views, args.pose_free, args.steps)
    else:
        run(args.quick, args.threads, args.resolution)


if __name__ == "__main__":
    main()
