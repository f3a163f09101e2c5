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
from typing import Any

import numpy as np

from .cli_args import engine_from_args, pose_arg
from .core.errors import SQGraspError
from .core.transforms import pq_from_matrix

log = logging.getLogger("sqgrasp")

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def _upload(engine: Any, args: argparse.Namespace) -> Any:
    path = Path(args.mesh)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise SystemExit(f"sqgrasp: cannot read mesh {path}: {err.strerror}") from None
    return engine.upload_mesh(data, path.suffix.lstrip("."), args.scale)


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
    rec = engine.decompose(mesh.mesh_id, resolution=args.resolution)
    sqs = [sq.to_dict() for sq in rec.superquadrics]
    payload = {
        "mesh_id": mesh.mesh_id,
        "superquadrics": sqs,
        "count": len(sqs),
        "iou": rec.iou,
        "seconds": rec.seconds,
        "wall_seconds": time.perf_counter() - t0,
        "artifact": rec.artifact.id,
    }
    _emit(
        args,
        payload,
        f"{len(sqs)} superquadrics, voxel IoU {rec.iou:.3f} on the SDF grid, {rec.seconds:.2f} s "
        f"(mesh {mesh.mesh_id})",
    )
    return 0


def _grasp_dict(object_from_grasp: np.ndarray) -> dict[str, Any]:
    pos, quat = pq_from_matrix(object_from_grasp)
    return {"position": pos.tolist(), "orientation": quat.tolist()}


def cmd_plan(args: argparse.Namespace) -> int:
    engine = engine_from_args(args)
    mesh = _upload(engine, args)
    rec = engine.plan_grasps(mesh.mesh_id, _gripper(args.gripper), resolution=args.resolution)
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
    engine = engine_from_args(args)
    mesh = _upload(engine, args)
    object_from_gripper = args.gripper_pose
    if args.world_from_object is not None:
        from .core.transforms import invert_transform

        object_from_gripper = invert_transform(args.world_from_object) @ object_from_gripper
    res = engine.nearest_grasps(
        mesh.mesh_id,
        object_from_gripper,
        k=args.k,
        gripper=_gripper(args.gripper),
        resolution=args.resolution,
    )
    grasps = [
        {
            **_grasp_dict(g.object_from_grasp),
            "superquadric": g.superquadric_index,
            "translation_distance": g.translation_distance,
            "rotation_distance_deg": float(np.degrees(g.rotation_distance)),
            "score": g.score,
            "reason": g.reason,
        }
        for g in res.grasps
    ]
    payload = {
        "mesh_id": mesh.mesh_id,
        "grasps": grasps,
        "superquadrics_tried": list(res.superquadrics_tried),
        "seconds": res.seconds,
    }
    lines = [f"{len(grasps)} nearest grasps (SQs tried {list(res.superquadrics_tried)}):"]
    lines += [
        f"  SQ {g['superquadric']:>2}  {g['translation_distance']:.3f} m  "
        f"{g['rotation_distance_deg']:6.1f} deg  {g['reason']}"
        for g in grasps
    ]
    _emit(args, payload, "\n".join(lines))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    scripts = sorted(BENCH_DIR.glob("bench_*.py"))
    if args.only:
        scripts = [s for s in scripts if any(o in s.stem for o in args.only)]
    if not scripts:
        raise SystemExit(f"sqgrasp: no benchmarks found in {BENCH_DIR}")
    saved = sys.argv
    try:
        for s in scripts:
            print(f"== {s.stem}", flush=True)
            sys.argv = [str(s)]  # each benchmark parses its own (default) arguments
            runpy.run_path(str(s), run_name="__main__")
    finally:
        sys.argv = saved
    return 0


def _mesh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("mesh", help="mesh file (obj, ply, stl, off, glb)")
    p.add_argument("--scale", type=float, default=1.0, help="metres per mesh unit (default 1)")
    p.add_argument("--resolution", type=int, default=100, help="SDF samples per axis (default 100)")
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

    p = sub.add_parser("query", help="nearest valid grasps to a gripper pose")
    _mesh_args(p)
    p.add_argument("--gripper", default="spot", help="gripper preset (spot, panda)")
    p.add_argument(
        "--gripper-pose",
        required=True,
        type=pose_arg,
        help="'x y z qw qx qy qz': object_from_gripper, or world_from_gripper with --world-from-object",
    )
    p.add_argument("--world-from-object", default=None, type=pose_arg, help="'x y z qw qx qy qz'")
    p.add_argument("--k", type=int, default=5)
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
