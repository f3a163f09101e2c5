"""``sqgrasp locate``: the object's pose in the world from one camera image.

    sqgrasp locate MODEL --image view.png --intrinsics "fx fy cx cy" \
        --world-from-camera "x y z qw qx qy qz" --references refs/ [--json]

``--object MESH_ID`` instead of MODEL takes a model built by the service (``--store``): its
mesh and its own views (the images it was built from, with their poses) are the references.
Otherwise ``--references DIR`` holds ``references.json``, a list of ``{"image": "name.png",
"object_from_camera": "x y z qw qx qy qz"}`` (photos of the object with their poses in the
model's frame, e.g. the model-building images), optionally with ``"intrinsics": "fx fy cx
cy"`` when they differ from the query's; their depth is ray-cast on MODEL. Without it,
``--render-references N`` renders N views of MODEL with the renderer's procedural texture,
which matches only images made by that renderer (synthetic scenes, tests).
The printed ``world_from_object`` is what ``sqgrasp robot --world-from-object`` takes.

``sqgrasp locate --example DIR --object MESH_ID`` writes a ready request for the service's
``POST /v1/objects/{id}:locate`` (a simulated hand-camera frame, as ``robot --sim
--camera`` renders it) and prints the curl that sends it.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..cli_args import engine_from_args, pose_arg, pose_text
from ..core.errors import InvalidInput

# numpy, PIL, trimesh and the camera model load in the command, not for ``sqgrasp --help``.
if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from ..model_builder.camera import Intrinsics


def _image(path: Path) -> NDArray[np.uint8]:
    import numpy as np
    from PIL import Image

    try:
        with Image.open(io.BytesIO(path.read_bytes())) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except OSError as err:
        raise InvalidInput(f"cannot read image {path}: {err}") from None


def _intrinsics(text: str, rgb: NDArray[np.uint8]) -> Intrinsics:
    from ..model_builder.camera import Intrinsics

    try:
        fx, fy, cx, cy = (float(v) for v in text.replace(",", " ").split())
    except ValueError:
        raise InvalidInput(f"intrinsics want 4 numbers 'fx fy cx cy' [px], got {text!r}") from None
    return Intrinsics(rgb.shape[1], rgb.shape[0], fx, fy, cx, cy)


def _references(args: argparse.Namespace, mesh: Any, intr: Intrinsics) -> list[Any]:
    from .object_pose import reference_from_image, render_references

    if args.references is None:
        return render_references(mesh, intr, n=args.render_references)
    root = Path(args.references)
    try:
        entries = json.loads((root / "references.json").read_text())
    except (OSError, ValueError) as err:
        raise InvalidInput(f"cannot read {root / 'references.json'}: {err}") from None
    if not isinstance(entries, list) or not entries:
        raise InvalidInput(f"{root / 'references.json'} must be a non-empty list")
    out = []
    for i, e in enumerate(entries):
        try:
            rgb = _image(root / e["image"])
            pose = pose_arg(e["object_from_camera"])
            k = _intrinsics(e["intrinsics"], rgb) if "intrinsics" in e else intr
        except (KeyError, TypeError, argparse.ArgumentTypeError) as err:
            raise InvalidInput(f"references.json entry {i}: {err}") from None
        out.append(reference_from_image(mesh, rgb, k, pose))
    return out


def _from_store(args: argparse.Namespace, views: bool = True) -> tuple[Any, Any]:
    """The mesh of ``--object`` and, if ``views`` and without ``--references``, its views."""
    engine = engine_from_args(args)
    try:
        mesh = engine.load_mesh(args.object)
        views = engine.model_views(args.object) if views and args.references is None else None
    finally:
        engine.close()
    return mesh, views


def make_example(args: argparse.Namespace) -> int:
    """``--example DIR``: a hand-camera frame of ``--object`` as the simulated robot sees it
    (standing at the ``--seed`` pose on the ground ahead, the camera at the look pose), as
    the body of ``POST /v1/objects/{id}:locate`` (DIR/request.json) and its PNGs; prints the
    curl that sends it and the true pose the answer should match."""
    from google.protobuf import json_format

    from ..robot.camera import SimulatedHandCamera, locate_request, look_hand_pose
    from ..robot.cli import random_object_pose
    from ..robot.sim import spot_standing_body

    if args.object is None:
        raise InvalidInput("--example needs --object MESH_ID (the object on the service)")
    mesh, _ = _from_store(args, views=False)
    body = spot_standing_body()
    truth = random_object_pose(mesh.bounds[0], mesh.bounds[1], body, 0.0, args.seed)
    frame = SimulatedHandCamera(mesh, truth, depth=True).capture(look_hand_pose(body))
    req = locate_request(args.object, frame)
    out = Path(args.example)
    out.mkdir(parents=True, exist_ok=True)
    (out / "frame.png").write_bytes(req.image)
    (out / "depth.png").write_bytes(req.depth)
    doc = json_format.MessageToDict(req)
    doc.pop("objectId")
    if args.no_depth:
        doc.pop("depth")
        doc.pop("depthScale")
    (out / "request.json").write_text(json.dumps(doc))
    (out / "truth.json").write_text(json.dumps({"world_from_object": pose_text(truth)}))
    sys.stdout.write(
        f"wrote {out}/request.json ({'colour' if args.no_depth else 'colour and depth'}), "
        f"frame.png, depth.png; the true world_from_object is {pose_text(truth)}\n"
        f"curl -fsS -H 'content-type: application/json' -d @{out}/request.json "
        f"http://127.0.0.1:8080/v1/objects/{args.object}:locate\n"
    )
    return 0


def cmd_locate(args: argparse.Namespace) -> int:
    from ..core.mesh_io import load_mesh
    from ..model_builder.camera import Intrinsics
    from .object_pose import estimate_object_pose, references_from_views

    if args.example is not None:
        return make_example(args)
    missing = [
        f"--{n.replace('_', '-')}"
        for n in ("image", "intrinsics", "world_from_camera")
        if getattr(args, n) is None
    ]
    if missing:
        raise InvalidInput(f"locate needs {', '.join(missing)} (or --example DIR)")
    if (args.model is None) == (args.object is None):
        raise InvalidInput(
            "give either MODEL (a mesh file) or --object MESH_ID (a model built by the service)"
        )
    t0 = time.perf_counter()
    mesh, views = (
        _from_store(args)
        if args.object is not None
        else (load_mesh(args.model, scale=args.scale), None)
    )
    rgb = _image(Path(args.image))
    intr = _intrinsics(args.intrinsics, rgb)
    if views is not None:
        refs = references_from_views(
            mesh, views.names, views.data, views.object_from_camera, Intrinsics(**views.intrinsics)
        )
    else:
        refs = _references(args, mesh, intr)
    t1 = time.perf_counter()
    est = estimate_object_pose(rgb, intr, args.world_from_camera, refs)
    payload = {
        "world_from_object": pose_text(est.world_from_object),
        "object_from_camera": pose_text(est.object_from_camera),
        "references": list(est.references),
        "matches": est.matches,
        "inliers": est.inliers,
        "rms_error_px": est.rms_error_px,
        "seconds": {"references": t1 - t0, "estimate": time.perf_counter() - t1},
    }
    if args.json:
        json.dump(payload, sys.stdout)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(
            f"world_from_object {payload['world_from_object']} ({est.inliers} inliers of "
            f"{est.matches} matches, {est.rms_error_px:.2f} px RMS)\n"
        )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "locate",
        help="the object's world pose from one camera image",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "model",
        nargs="?",
        default=None,
        help="the object's mesh (obj, ply, stl, off, glb), its frame is the object frame",
    )
    p.add_argument(
        "--object", default=None, help="instead of MODEL: the mesh id of a model the service built"
    )
    p.add_argument("--store", default=None, help="artifact store dir or redis:// URL, for --object")
    p.add_argument("--scale", type=float, default=1.0, help="metres per mesh unit (default 1)")
    p.add_argument("--image", default=None, help="the camera image (png, jpeg)")
    p.add_argument("--intrinsics", default=None, help="'fx fy cx cy' [px] of that image")
    p.add_argument(
        "--world-from-camera",
        default=None,
        type=pose_arg,
        help="'x y z qw qx qy qz': the camera's pose in the world (OpenCV axes)",
    )
    p.add_argument(
        "--references", default=None, help="directory with references.json and its images"
    )
    p.add_argument(
        "--render-references",
        type=int,
        default=24,
        help="without --references: render this many textured views of the model (synthetic only)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--example",
        metavar="DIR",
        default=None,
        help="with --object: write a simulated hand-camera frame of it as a ready "
        "POST /v1/objects/{id}:locate body (DIR/request.json) and print the curl",
    )
    p.add_argument("--seed", type=int, default=0, help="--example: the object's pose seed")
    p.add_argument(
        "--no-depth", action="store_true", help="--example: colour only (no depth image)"
    )
    p.set_defaults(func=cmd_locate)
