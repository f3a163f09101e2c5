"""Schemathesis over the REST app's OpenAPI with every check: the generation strategies for
the API's file contents, the fit of positive cases to the rules no JSON schema can state,
and the runner shared by ``test_rest_schema.py`` (bounded) and ``scripts/schemathesis_run.py``
(>= 10,000 cases).

What a JSON schema cannot state, and how positive cases meet it:

- file contents: a mesh upload's ``file`` part is a real mesh (OBJ, PLY ascii/binary, STL
  ascii/binary, OFF, GLB) generated for the part's media type (``upload_form.MEDIA_TYPES``,
  registered with schemathesis); base64 image fields (``format: image-base64`` /
  ``png-base64``) are real PNG or JPEG files.
- rules across fields (:func:`fit_positive`): the mesh file is in the format the ``format``
  field names, and 1 mm to 50 m across after the drawn ``scale``; a model-building
  request's images all have the size its intrinsics state, and distinct names; every
  quaternion is unit (the API refuses one whose norm is off 1 by more than 1e-3).

Negative cases are left as schemathesis makes them: each breaks the schema somewhere, and
the API must refuse it (``negative_data_rejection``).
"""

from __future__ import annotations

import base64
import io
import json
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import schemathesis
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from PIL import Image
from schemathesis import GenerationMode
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.core.failures import FailureGroup

from sqgrasp.api.upload_form import MEDIA_TYPES
from sqgrasp.core.constants import MAX_MESH_EXTENT_M, MIN_MESH_EXTENT_M

# --- meshes ----------------------------------------------------------------------------------
# trimesh export names per wire format; PLY and STL in both encodings.
_EXPORTS = {
    "obj": ("obj",),
    "ply": ("ply", "ply_ascii"),
    "stl": ("stl", "stl_ascii"),
    "off": ("off",),
    "glb": ("glb",),
}


def _ascii_ply(mesh: trimesh.Trimesh) -> bytes:
    """ASCII PLY with every coordinate as Python prints it (trimesh's ASCII PLY has a fixed
    number of decimals, which a mesh far under a file unit across does not survive)."""
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    lines = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(v)}",
        "property double x",
        "property double y",
        "property double z",
        f"element face {len(f)}",
        "property list uchar int vertex_indices",
        "end_header",
        *(" ".join(repr(float(c)) for c in row) for row in v),
        *("3 " + " ".join(str(int(i)) for i in row) for row in f),
    ]
    return ("\n".join(lines) + "\n").encode()


def _export(mesh: trimesh.Trimesh, how: str) -> bytes:
    if how == "ply_ascii":
        return _ascii_ply(mesh)
    # the text formats with all 17 significant digits: the mesh may be 1e-9 file units across
    extra = {"digits": 17} if how in ("obj", "off") else {}
    out = mesh.export(file_type=how, **extra)
    return out.encode() if isinstance(out, str) else bytes(out)


@st.composite
def mesh_files(draw: st.DrawFn, fmt: str, scale: float = 1.0) -> bytes:
    """A closed mesh file of format ``fmt``: a box, an icosphere or a cylinder, stretched and
    moved, whose extent times ``scale`` is within the intake's [1 mm, 50 m] (with margin)."""
    kind = draw(st.sampled_from(["box", "sphere", "cylinder"]))
    if kind == "box":
        mesh = trimesh.creation.box((1.0, 1.0, 1.0))
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=draw(st.integers(0, 2)), radius=0.5)
    else:
        mesh = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=draw(st.integers(3, 12)))
    stretch = np.array([draw(st.floats(0.2, 1.0)) for _ in range(3)])
    stretch /= stretch.max()
    # log-uniform metres across, then in file units
    lo, hi = math.log(2 * MIN_MESH_EXTENT_M), math.log(0.8 * MAX_MESH_EXTENT_M)
    metres = math.exp(draw(st.floats(lo, hi)))
    size = metres / scale
    offset = np.array([draw(st.floats(-2.0, 2.0)) for _ in range(3)]) * size
    mesh.vertices = mesh.vertices * stretch * size + offset
    return _export(mesh, draw(st.sampled_from(_EXPORTS[fmt])))


def register_media_types() -> None:
    """A real mesh for each mesh media type of the upload's file part (scale 1)."""
    for media_type, fmt in MEDIA_TYPES.items():
        schemathesis.openapi.media_type(media_type, mesh_files(fmt))


# --- images ------------------------------------------------------------------------------
@st.composite
def image_files(
    draw: st.DrawFn, size: tuple[int, int] | None = None, single_channel: bool = False
) -> bytes:
    """PNG (or JPEG, for colour) bytes of ``size`` (w, h) px, default 8..16 px a side."""
    w, h = size if size is not None else (draw(st.integers(8, 16)), draw(st.integers(8, 16)))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    shape = (h, w) if single_channel else (h, w, 3)
    pixels = rng.integers(0, 256, size=shape, dtype=np.uint8)
    fmt = "PNG" if single_channel else draw(st.sampled_from(["PNG", "JPEG"]))
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format=fmt)
    return buf.getvalue()


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def register_formats() -> None:
    """The base64 file fields of the JSON bodies (``format`` in api.schemas)."""
    schemathesis.openapi.format("image-base64", image_files().map(_b64))
    schemathesis.openapi.format("png-base64", image_files(single_channel=True).map(_b64))


def register_all() -> None:
    register_media_types()
    register_formats()


# --- positive cases: the rules across fields ------------------------------------------------
def _mesh_format(body: dict[str, Any], content_types: dict[str, str] | None) -> str | None:
    given_fmt = str(body.get("format") or "").lstrip(".").lower()
    if given_fmt:
        return "glb" if given_fmt == "gltf" else given_fmt
    media = (content_types or {}).get("file", "")
    return MEDIA_TYPES.get(media)


def _unit_quaternions(value: Any) -> None:
    """Scale every ``orientation`` object in a JSON body to unit length, in place (the API
    refuses a quaternion whose norm is off 1 by more than 1e-3, a rule no schema states)."""
    if isinstance(value, list):
        for item in value:
            _unit_quaternions(item)
        return
    if not isinstance(value, dict):
        return
    for key, item in value.items():
        if key == "orientation" and isinstance(item, dict):
            # proto3 JSON: an absent or null component is 0
            q = {k: item.get(k) or 0.0 for k in "wxyz"}
            if not all(isinstance(v, int | float) and math.isfinite(v) for v in q.values()):
                continue
            norm = math.sqrt(sum(float(v) ** 2 for v in q.values()))
            if norm > 0:
                item.update({k: float(v) / norm for k, v in q.items() if k in item or v})
        else:
            _unit_quaternions(item)


def fit_positive(case: Any) -> st.SearchStrategy[Any]:
    """``case`` (a positive one) with the rules across fields met, drawn anew where needed."""
    path = case.operation.path
    body = case.body
    _unit_quaternions(body)
    if isinstance(body, dict) and isinstance(body.get("object_from_mesh"), str):
        try:
            pose = json.loads(body["object_from_mesh"])
        except ValueError:
            pose = None
        if isinstance(pose, dict):
            _unit_quaternions(pose)
            body["object_from_mesh"] = json.dumps(pose)
    if path == "/v1/meshes" and isinstance(body, dict) and "file" in body:
        fmt = _mesh_format(body, case.multipart_content_types)
        if fmt is None:
            return st.just(case)
        scale = float(body.get("scale", 1.0))

        def with_mesh(data: bytes) -> Any:
            body["file"] = data
            return case

        return mesh_files(fmt, scale).map(with_mesh)
    if path == "/v1/models" and isinstance(body, dict) and body.get("images"):
        images = body["images"]
        intrinsics = body["options"]["intrinsics"]
        first = base64.b64decode(images[0]["data"])
        with Image.open(io.BytesIO(first)) as im:
            w, h = im.size
        intrinsics["width"], intrinsics["height"] = w, h
        for i, image in enumerate(images):
            image["imageName"] = f"{image['imageName']}-{i}"

        def with_images(datas: list[bytes]) -> Any:
            for image, data in zip(images[1:], datas, strict=True):
                image["data"] = _b64(data)
            return case

        return st.lists(
            image_files((w, h)), min_size=len(images) - 1, max_size=len(images) - 1
        ).map(with_images)
    return st.just(case)


# --- the run --------------------------------------------------------------------------------
@dataclass
class Tally:
    """Counts of a run: cases (per operation and mode), statuses, failures per check."""

    cases: Counter[tuple[str, str]] = field(default_factory=Counter)
    statuses: Counter[int] = field(default_factory=Counter)
    failures: Counter[str] = field(default_factory=Counter)
    examples: dict[str, str] = field(default_factory=dict)
    unsatisfiable: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        return sum(self.cases.values())

    @property
    def server_errors(self) -> int:
        return sum(n for s, n in self.statuses.items() if s >= 500)


def all_checks() -> list[Callable[..., Any]]:
    load_all_checks()
    return list(CHECKS.get_all())


def run_operation(
    schema: Any,
    path: str,
    method: str,
    mode: GenerationMode,
    examples: int,
    tally: Tally,
    seed: int = 0,
) -> None:
    """``examples`` cases of one operation in one mode, each response checked by every check
    separately (so a failure is counted under its check)."""
    op = schema[path][method]
    strategy = op.as_strategy(generation_mode=mode)
    if mode is GenerationMode.POSITIVE:
        strategy = strategy.flatmap(fit_positive)
    checks = all_checks()
    label = f"{method} {path}"

    @given(data=st.data())
    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        derandomize=seed == 0,
        suppress_health_check=list(HealthCheck),
    )
    def run(data: st.DataObject) -> None:
        case = data.draw(strategy)
        response = case.call()
        tally.cases[(label, mode.value)] += 1
        tally.statuses[response.status_code] += 1
        for check in checks:
            try:
                case.validate_response(response, checks=[check])
            except FailureGroup as err:
                tally.failures[check.__name__] += 1
                tally.examples.setdefault(f"{check.__name__} {label} {mode.value}", str(err)[:2000])

    try:
        if seed:
            from hypothesis import seed as hypothesis_seed

            hypothesis_seed(seed)(run)()
        else:
            run()
    except Unsatisfiable:
        # An operation without parameters or body has no negative case.
        tally.unsatisfiable.append(f"{label} {mode.value}")
