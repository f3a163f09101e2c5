"""``sqgrasp`` command line: decompose, plan and query a mesh; serve; worker; robot; eval; locate; bench.

The mesh commands run on the embedded local artifact store (``--store``, default
``.sqgrasp/store``), so a second call on the same mesh reuses the SDF, superquadrics and
grasp set instead of recomputing them.
"""

from __future__ import annotations

import argparse
import json
import logging
import runpy
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .cli_args import engine_from_args, pose_arg
from .core.constants import DEFAULT_RESOLUTION, UP_AXES
from .core.errors import SQGraspError
from .core.ranking import DEFAULT_ROTATION_WEIGHT_M_PER_RAD, RANKINGS

# Heavy modules (numpy, scipy, trimesh, the engine) load inside the commands that use them,
# so ``sqgrasp --help`` and argument errors answer at once.
if TYPE_CHECKING:
    import numpy as np

log = logging.getLogger("sqgrasp")

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def _upload(engine: Any, args: argparse.Namespace) -> Any:
    path = Path(args.mesh)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise SystemExit(f"sqgrasp: cannot read mesh {path}: {err.strerror}") from None
    return engine.upload_mesh(
        data,
        path.suffix.lstrip("."),
        args.scale,
        up_axis=args.up_axis,
        object_from_mesh=args.object_from_mesh,
    )


def _wait(engine: Any, rec: Any, what: str) -> None:
    """If the engine answered a job, show its progress (stderr) until it ends; a failed job
    ends the command with the job's message."""
    from .jobs.progress_display import follow
    from .jobs.records import JobRecord

    if not isinstance(rec, JobRecord):
        return
    # The job runs on a thread of this process; no time limit but the job's own.
    final = follow(engine.watch_job(rec.id, timeout=float("inf")), what)
    if final.state != "succeeded":
        raise SystemExit(f"sqgrasp: {what} failed: {final.message}")


def _superquadrics(engine: Any, mesh_id: str, resolution: int) -> Any:
    """The mesh's superquadric record, computed as a job with progress when not stored."""
    rec = engine.decompose(mesh_id, resolution=resolution, as_job=True)
    _wait(engine, rec, "decompose")
    return engine.get_superquadrics(mesh_id, resolution)


def _grasp_plan(engine: Any, mesh_id: str, gripper: Any, resolution: int) -> Any:
    """The mesh's grasp-plan record for ``gripper``, planned as a job with progress when not
    stored (its superquadrics first, if they are not stored either)."""
    from .engine import GraspPlanRecord

    rec = engine.plan_grasps(mesh_id, gripper, as_job=True, resolution=resolution)
    _wait(engine, rec, "plan")
    rec = engine.plan_grasps(mesh_id, gripper, resolution=resolution)
    if not isinstance(rec, GraspPlanRecord):  # stored by the job that just succeeded
        raise RuntimeError(f"the grasps of {mesh_id} are missing after their job succeeded")
    return rec


def _gripper(name: str) -> Any:
    from .core.gripper import gripper_from_name

    return gripper_from_name(name)


def _emit(args: argparse.Namespace, payload: dict[str, Any], summary: str) -> None:
    if args.json:
        json.dump(payload, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(summary)


def cmd_decompose(args: argparse.Namespace) -> int:
    engine = engine_from_args(args)
    t0 = time.perf_counter()
    mesh = _upload(engine, args)
    rec = _superquadrics(engine, mesh.mesh_id, args.resolution)
    sqs = [sq.to_dict() for sq in rec.superquadrics]
    payload = {
        "mesh_id": mesh.mesh_id,
        "superquadrics": sqs,
        "count": len(sqs),
        "iou": rec.iou,
        "coverage": rec.coverage,
        "seconds": rec.seconds,
        "wall_seconds": time.perf_counter() - t0,
        "artifact": rec.artifact.id,
    }
    _emit(
        args,
        payload,
        f"{len(sqs)} superquadrics, voxel IoU {rec.iou:.3f} on the SDF grid, "
        + (
            f"{100 * rec.coverage['surface']:.1f}% of the surface covered "
            f"({len(rec.coverage['uncovered_parts'])} uncovered parts), "
            if rec.coverage
            else ""
        )
        + f"{rec.seconds:.2f} s (mesh {mesh.mesh_id})",
    )
    return 0


def _grasp_dict(object_from_grasp: np.ndarray) -> dict[str, Any]:
    from .core.transforms import pq_from_matrix

    pos, quat = pq_from_matrix(object_from_grasp)
    return {"position": pos.tolist(), "orientation": quat.tolist()}


def cmd_plan(args: argparse.Namespace) -> int:
    engine = engine_from_args(args)
    mesh = _upload(engine, args)
    rec = _grasp_plan(engine, mesh.mesh_id, _gripper(args.gripper), args.resolution)
    gs = rec.grasp_set
    grasps = [
        {
            **_grasp_dict(gs.object_from_grasp[i]),
            "superquadric": int(gs.superquadric_index[i]),
            "valid": bool(gs.valid[i]),
            "reason": str(gs.reason[i]),
        }
        for i in range(len(gs.valid))
    ]
    payload = {
        "mesh_id": mesh.mesh_id,
        "grasp_set_id": rec.grasp_set_id,
        "candidates": len(grasps),
        "valid": rec.valid,
        "rejected": rec.rejected,
        "superquadrics": rec.superquadrics,
        "grasps": grasps,
        "seconds": rec.seconds,
    }
    _emit(
        args,
        payload,
        f"{rec.valid} valid of {len(grasps)} candidates on {rec.superquadrics} SQs "
        f"(rejected: {rec.rejected}), {rec.seconds:.2f} s",
    )
    return 0


def cmd_query(args: argparse.Namespace) -> int:
    import numpy as np

    engine = engine_from_args(args)
    mesh = _upload(engine, args)
    object_from_gripper = args.gripper_pose
    if args.world_from_object is not None:
        from .core.transforms import invert_transform

        object_from_gripper = invert_transform(args.world_from_object) @ object_from_gripper
    gripper = _gripper(args.gripper)
    # Plan first (a job with progress if the grasps are not stored), so the query below is
    # a lookup: it never answers "being planned, query again".
    plan = _grasp_plan(engine, mesh.mesh_id, gripper, args.resolution)
    res = engine.nearest_grasps(
        mesh.mesh_id,
        object_from_gripper,
        k=args.k,
        gripper=gripper,
        resolution=args.resolution,
        rotation_weight=args.rotation_weight,
        ranking=args.ranking,
    )
    grasps = [
        {
            **_grasp_dict(g.object_from_grasp),
            "superquadric": g.superquadric_index,
            "translation_distance": g.translation_distance,
            "rotation_distance_deg": float(np.degrees(g.rotation_distance)),
            "wrist_rotation_deg": float(np.degrees(g.wrist_rotation)),
            "score": g.score,
            "reason": g.reason,
        }
        for g in res.grasps
    ]
    payload = {
        "mesh_id": mesh.mesh_id,
        "grasps": grasps,
        "superquadrics_tried": list(res.superquadrics_tried),
        "rotation_weight": res.rotation_weight,
        "ranking": res.ranking,
        "seconds": res.seconds,
    }
    lines = [
        f"{len(grasps)} nearest grasps (SQs tried {list(res.superquadrics_tried)}; score = "
        f"translation + {res.rotation_weight:g} m/rad x "
        f"{'wrist turn' if res.ranking == 'arm' else 'rotation'}):"
    ]
    lines += [
        f"  SQ {g['superquadric']:>2}  {g['translation_distance']:.3f} m  "
        f"{g['rotation_distance_deg']:6.1f} deg  wrist {g['wrist_rotation_deg']:6.1f} deg  "
        f"{g['reason']}"
        for g in grasps
    ]
    if not grasps:  # say why, rather than print an empty list
        why = ", ".join(f"{n} {reason}" for reason, n in sorted(plan.rejected.items()))
        lines.append(
            f"  no valid grasp on this mesh for the {gripper.name} gripper: all {plan.candidates} "
            f"candidates were refused ({why or 'none sampled'}); `sqgrasp plan` lists them"
        )
    _emit(args, payload, "\n".join(lines))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    scripts = sorted(BENCH_DIR.glob("bench_*.py"))
    if args.only:
        scripts = [s for s in scripts if any(o in s.stem for o in args.only)]
    if not scripts:
        raise SystemExit(f"sqgrasp: no benchmarks found in {BENCH_DIR}")
    saved_argv, saved_path = sys.argv, list(sys.path)
    # As ``python bench/bench_x.py`` would: the benchmarks' folder first on the path, so they
    # import their shared module (``_common``).
    sys.path.insert(0, str(BENCH_DIR))
    try:
        for s in scripts:
            print(f"== {s.stem}", flush=True)
            sys.argv = [str(s)]  # each benchmark parses its own (default) arguments
            runpy.run_path(str(s), run_name="__main__")
    finally:
        sys.argv = saved_argv
        sys.path[:] = saved_path
    return 0


def _mesh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("mesh", help="mesh file (obj, ply, stl, off, glb)")
    p.add_argument("--scale", type=float, default=1.0, help="metres per mesh unit (default 1)")
    p.add_argument(
        "--up-axis",
        choices=UP_AXES,
        default=None,
        help="the mesh file's up axis, turned to the object frame's +z (e.g. y for the shared "
        "chairs); default z",
    )
    p.add_argument(
        "--object-from-mesh",
        type=pose_arg,
        default=None,
        metavar="'x y z qw qx qy qz'",
        help="rigid transform from the (scaled, up-axis turned) mesh into the object frame: "
        "metres, unit quaternion scalar first",
    )
    p.add_argument(
        "--resolution",
        type=int,
        default=DEFAULT_RESOLUTION,
        help=f"SDF samples per axis (default {DEFAULT_RESOLUTION})",
    )
    p.add_argument(
        "--store", default=None, help="artifact store dir or redis:// URL (default .sqgrasp/store)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sqgrasp", description=__doc__.splitlines()[0])
    parser.add_argument("--log-level", default="WARNING")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("decompose", help="mesh -> SDF -> Marching Primitives -> superquadrics")
    _mesh_args(p)
    p.set_defaults(func=cmd_decompose)

    p = sub.add_parser(
        "plan", help="sample grasps on the superquadrics and validate them on the mesh"
    )
    _mesh_args(p)
    p.add_argument("--gripper", default="spot", help="gripper preset (spot, panda)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser(
        "query",
        help="nearest valid grasps to a gripper pose (angles printed in degrees)",
        description="The nearest valid grasps to a gripper pose. Poses in and out: metres and "
        "unit quaternions (w, x, y, z); the printed rotation distances are in degrees.",
    )
    _mesh_args(p)
    p.add_argument("--gripper", default="spot", help="gripper preset (spot, panda)")
    p.add_argument(
        "--gripper-pose",
        required=True,
        type=pose_arg,
        metavar="'x y z qw qx qy qz'",
        help="object_from_gripper (or world_from_gripper with --world-from-object): position in "
        "metres, then a unit quaternion scalar first (w x y z; refused unless its norm is "
        "within 1e-3 of 1). ROS prints x y z w: reorder it",
    )
    p.add_argument(
        "--world-from-object",
        type=pose_arg,
        default=None,
        metavar="'x y z qw qx qy qz'",
        help="the object's pose in the world (metres, unit quaternion w x y z)",
    )
    p.add_argument("--k", type=int, default=5, help="how many grasps (default 5)")
    p.add_argument(
        "--rotation-weight",
        type=float,
        default=None,
        help=f"metres per radian in the score (default {DEFAULT_ROTATION_WEIGHT_M_PER_RAD})",
    )
    p.add_argument(
        "--ranking",
        choices=RANKINGS,
        default=None,
        help="the score's angle: 'pose' (geodesic, the default) or 'arm' (the Spot wrist's turn)",
    )
    p.set_defaults(func=cmd_query)

    p = sub.add_parser("bench", help="run the benchmarks in bench/ (figures printed)")
    p.add_argument("only", nargs="*", help="substrings of benchmark names to run")
    p.set_defaults(func=cmd_bench)

    from .api.cli import register as register_serve
    from .evaluation.cli import register as register_eval
    from .jobs.cli import register as register_worker
    from .perception.cli import register as register_locate
    from .robot.cli import register as register_robot

    for register in (
        register_serve,
        register_worker,
        register_robot,
        register_eval,
        register_locate,
    ):
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .logging_setup import setup_logging

    setup_logging(args.log_level)
    try:
        return int(args.func(args) or 0)
    except SQGraspError as err:
        print(f"sqgrasp: {type(err).__name__}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
