"""``sqgrasp eval``: run the Table I protocol and write the report.

    sqgrasp eval --out DIR [--objects NAME_OR_MESH ...] [--scale S] [--quick]
                 [--variant reconstructed|built|original] [--built-capture plain|room]
                 [--build-views N] [--build-width PX] [--build-resolution R]
                 [--build-steps S] [--build-threads T]

Without ``--objects`` every dataset object is run (``--objects list`` prints their names);
a mesh file (obj, ply, stl, off, glb; z up; ``--scale`` metres per unit) runs that mesh.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.constants import DEFAULT_RESOLUTION

if TYPE_CHECKING:
    from ..core.grasp_validation import ValidationParams
    from .built import BuildParams

# The harness (numpy, trimesh, the core) is imported when the command runs, so building the
# CLI's parser stays cheap; the choices below are checked again by EvalConfig.
VARIANTS = ("reconstructed", "built", "original")
CAPTURES = ("plain", "room")  # built.CAPTURES
BUILD_FLAGS = (  # (flag, BuildParams field, help); the parsed value is args.build_<field>
    ("--build-views", "n_views", "views rendered per object"),
    ("--build-width", "width", "image width [px] (height 3/4 of it)"),
    ("--build-resolution", "resolution", "radiance field cells along the longest side"),
    ("--build-steps", "iterations", "training steps of the field"),
    ("--build-threads", "threads", "torch threads during the build"),
)
QUICK_HELP = "3 small objects (box_1, table_1, mp_chair6), 2 views, coarse grids"


def _command_line(args: argparse.Namespace) -> str:
    """The parsed command written back (for the report), defaults left out."""
    parts = ["sqgrasp", "eval", "--out", args.out]
    if args.objects:
        parts += ["--objects", *args.objects]
    if args.quick:
        parts.append("--quick")
    for flag, value, default in (
        ("--scale", args.scale, 1.0),
        ("--views", args.views, None),
        ("--resolution", args.resolution, None),
        ("--samples", args.samples, None),
        ("--variant", args.variant, "reconstructed"),
        ("--gripper", args.gripper, "spot"),
        ("--seed", args.seed, 0),
        ("--superq-margin-mm", args.superq_margin_mm, None),
        ("--superq-shift-mm", args.superq_shift_mm, None),
        ("--built-capture", args.built_capture, None),
        *((flag, getattr(args, f"build_{field}"), None) for flag, field, _ in BUILD_FLAGS),
    ):
        if value != default:
            parts += [flag, str(value)]
    if args.superq_exact_validation:
        parts.append("--superq-exact-validation")
    if args.superq_no_floor:
        parts.append("--superq-no-floor")
    if args.no_pictures:
        parts.append("--no-pictures")
    return " ".join(shlex.quote(str(p)) for p in parts)


def superq_validation_of(args: argparse.Namespace) -> ValidationParams:
    """SuperQ-GRASP's validation on a model that is not the ground truth, from the flags:
    ``RECONSTRUCTION_VALIDATION`` or (``--superq-exact-validation``) the paper's, with
    ``--superq-margin-mm`` as its margin and ``--superq-shift-mm`` as its shift when given."""
    from dataclasses import replace

    from ..core.grasp_validation import RECONSTRUCTION_VALIDATION, ValidationParams

    base = ValidationParams() if args.superq_exact_validation else RECONSTRUCTION_VALIDATION
    if args.superq_margin_mm is not None:
        base = replace(base, margin_m=args.superq_margin_mm / 1000.0)  # checked on replace
    if args.superq_shift_mm is not None:
        base = replace(base, shift_m=args.superq_shift_mm / 1000.0)
    return base


def build_params_of(args: argparse.Namespace) -> BuildParams | None:
    """The built variant's settings from the flags: the pose-free ``ROOM_BUILD`` for
    ``--built-capture room``, else the plain capture's (``QUICK_BUILD`` with ``--quick``),
    each ``--build-*`` flag replacing its field; None when no such flag is given."""
    from dataclasses import replace

    from .built import ROOM_BUILD, BuildParams
    from .harness import QUICK_BUILD

    given = {field: getattr(args, f"build_{field}") for _, field, _ in BUILD_FLAGS}
    changes = {field: value for field, value in given.items() if value is not None}
    if args.built_capture is None and not changes:
        return None
    if args.built_capture == "room":
        base = ROOM_BUILD
    else:
        base = QUICK_BUILD if args.quick else BuildParams()
    return replace(base, **changes)  # checked again on replace


def cmd_eval(args: argparse.Namespace) -> int:
    from ..core.gripper import gripper_from_name
    from .dataset import dataset_names
    from .harness import full_config, quick_config, run
    from .report import result_rows, write_report
    from .sampler import SamplerParams

    if args.objects == ["list"]:
        sys.stdout.write("\n".join(dataset_names()) + "\n")
        return 0
    overrides: dict[str, object] = {
        "scale": args.scale,
        "variant": args.variant,
        "seed": args.seed,
        "gripper": gripper_from_name(args.gripper),
        "pictures": not args.no_pictures,
    }
    if args.views is not None:
        overrides["n_views"] = args.views
    if args.resolution is not None:
        overrides["resolution"] = args.resolution
    if args.samples is not None:
        overrides["sampler"] = SamplerParams(n_samples=args.samples)
    overrides["superq_validation"] = superq_validation_of(args)
    overrides["superq_floor"] = not args.superq_no_floor
    build = build_params_of(args)
    if build is not None:
        overrides["build"] = build
    objects = tuple(args.objects) if args.objects else None
    cfg = (quick_config if args.quick else full_config)(objects, **overrides)

    def progress(message: str) -> None:
        if args.verbose:
            sys.stderr.write(message + "\n")

    t0 = time.perf_counter()
    results = run(cfg, progress)
    wall = time.perf_counter() - t0
    command = _command_line(args)
    files = write_report(results, cfg, Path(args.out), command, wall)
    for r in result_rows(results):
        sys.stdout.write(
            f"{r['object']:<18} {r['method']:<14} mNum {r['mNum']:6.2f}  "
            f"mTD {r['mTD']:5.2f} m  mRD {r['mRD']:6.2f} deg  "
            f"views_ok {r['views_ok']}/{r['views']}\n"
        )
    sys.stdout.write(f"wrote {len(files)} files to {args.out} ({wall:.1f} s)\n")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "eval", help="Table I protocol: SuperQ-GRASP vs sampler baselines, report"
    )
    p.add_argument("--out", required=True, help="output folder (report.md, CSVs, PNGs)")
    p.add_argument(
        "--objects",
        nargs="+",
        default=None,
        help="dataset object names or mesh files ('list' prints the names; default all)",
    )
    p.add_argument("--scale", type=float, default=1.0, help="metres per mesh-file unit (default 1)")
    p.add_argument("--quick", action="store_true", help=f"small run: {QUICK_HELP}")
    p.add_argument(
        "--views", type=int, default=None, help="viewpoints per object (even; default 8)"
    )
    p.add_argument(
        "--resolution",
        type=int,
        default=None,
        help=f"SDF samples per axis (default {DEFAULT_RESOLUTION})",
    )
    p.add_argument("--samples", type=int, default=None, help="sampler baseline samples per cloud")
    p.add_argument(
        "--variant",
        choices=VARIANTS,
        default="reconstructed",
        help="mesh the methods see: NeRF-like reconstruction (default), the model "
        "builder's mesh of rendered views (built), or the original",
    )
    p.add_argument(
        "--built-capture",
        choices=CAPTURES,
        default=None,
        help="with --variant built: how the views are captured: 'plain' (default; the object "
        "alone on a plain background, known poses) or 'room' (pose-free: the object standing "
        "in a textured room, built without poses or masks by pycolmap, mask-free isolation and "
        "a known camera distance, then aligned by its recovered cameras; 60 views of "
        "256x192 px, a 128-cell field, 900 steps)",
    )
    for flag, field, text in BUILD_FLAGS:
        p.add_argument(
            flag,
            dest=f"build_{field}",
            metavar="N",
            type=int,
            default=None,
            help=f"with --variant built: {text} (default: the capture's)",
        )
    p.add_argument(
        "--superq-margin-mm",
        type=float,
        default=None,
        help="SuperQ-GRASP's extra gripper clearance [mm] on a reconstructed or built model "
        "(ValidationParams.margin_m; default RECONSTRUCTION_VALIDATION's 2)",
    )
    p.add_argument(
        "--superq-shift-mm",
        type=float,
        default=None,
        help="the hand's position error [mm] SuperQ-GRASP's grasps on a reconstructed or built "
        "model must survive (ValidationParams.shift_m; default RECONSTRUCTION_VALIDATION's 3, "
        "0: no such check)",
    )
    p.add_argument(
        "--superq-exact-validation",
        action="store_true",
        help="SuperQ-GRASP validates a reconstructed or built model with the paper's settings, "
        "as if it were exact (default: RECONSTRUCTION_VALIDATION's averaged normals, 27 deg "
        "cone, 2 mm clearance, 10 contacts per jaw, 3 mm shifts)",
    )
    p.add_argument(
        "--superq-no-floor",
        action="store_true",
        help="SuperQ-GRASP on a reconstructed or built model does not refuse a gripper "
        "reaching below the floor the object stands on (EvalConfig.superq_floor)",
    )
    p.add_argument("--gripper", default="spot", help="gripper preset (spot, panda)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-pictures", action="store_true", help="skip the PNGs")
    p.add_argument("--verbose", action="store_true", help="progress on stderr")
    p.set_defaults(func=cmd_eval)
