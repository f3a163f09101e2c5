"""The mesh upload form (``POST /v1/meshes``, multipart): its OpenAPI and its parser, in one
place, so the schema states exactly what the parser accepts.

Fields: ``file`` (the mesh file, required), ``scale`` (metres per file unit), ``format``,
``up_axis`` and ``object_from_mesh`` (a JSON Pose). The mesh format is the ``format`` field,
else the file name's extension, else the file part's media type (:data:`MEDIA_TYPES`).
What the schema cannot state is the file's content: a parseable mesh of that format whose
extent after ``scale`` is within the mesh intake's bounds (``core.mesh_io``); that is refused
with 400 naming what is wrong.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError
from starlette.datastructures import FormData, UploadFile

from superq.v1 import common_pb2

from ..core.constants import MAX_MESH_SCALE, MIN_MESH_SCALE
from ..core.errors import InvalidInput
from ..core.mesh_io import SUPPORTED_FORMATS
from . import convert
from .schemas import model_for

FIELDS = ("file", "scale", "format", "up_axis", "object_from_mesh")

#: the file part's media type -> the mesh format, when neither ``format`` nor the file name
#: says it (model/obj, model/stl and model/gltf-binary are registered; PLY and OFF have none).
MEDIA_TYPES = {
    "model/obj": "obj",
    "model/stl": "stl",
    "model/gltf-binary": "glb",
    "model/x-ply": "ply",
    "model/x-off": "off",
}


def _any_case(word: str) -> str:
    return "".join(f"[{c.lower()}{c.upper()}]" if c.isalpha() else re.escape(c) for c in word)


# The format names core.mesh_io accepts (any case, an optional leading dot, gltf for glb);
# "" means "not given". Written without inline flags: JSON Schema patterns are ECMA-262.
_FORMATS = (*SUPPORTED_FORMATS, "gltf")
FORMAT_PATTERN = rf"^(\.?({'|'.join(_any_case(f) for f in _FORMATS)}))?$"
# up_axis: x, y, z, -x, -y, -z in any case, blanks around allowed; "" means z.
UP_AXIS_PATTERN = r"^[ \t]*(-?[xyzXYZ])?[ \t]*$"

_PoseIn = model_for(common_pb2.Pose.DESCRIPTOR, request=True)

OPENAPI_REQUEST_BODY: dict[str, Any] = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "title": "UploadMeshForm",
                "required": ["file"],
                "additionalProperties": False,
                "properties": {
                    "file": {
                        "type": "string",
                        "format": "binary",
                        "description": f"the mesh file ({', '.join(SUPPORTED_FORMATS)}): its "
                        "format is the `format` field, else the file name's extension, else "
                        f"the part's media type ({', '.join(MEDIA_TYPES)})",
                    },
                    "scale": {
                        "type": "number",
                        "minimum": MIN_MESH_SCALE,
                        "maximum": MAX_MESH_SCALE,
                        "default": 1.0,
                        "description": "metres per file unit (0.001 for millimetres); the "
                        "mesh must then be 1 mm to 50 m across",
                    },
                    "format": {
                        "type": "string",
                        "pattern": FORMAT_PATTERN,
                        "description": "file format, any case: obj, ply, stl, off, glb "
                        "(gltf = glb); default: the file name's extension",
                    },
                    "up_axis": {
                        "type": "string",
                        "pattern": UP_AXIS_PATTERN,
                        "description": "the file's up axis, turned to the object frame's +z: "
                        "x, y, z, -x, -y or -z, any case (blank or absent: z; the shared "
                        "chairs are y)",
                    },
                    "object_from_mesh": {
                        "allOf": [{"$ref": "#/components/schemas/PoseIn"}],
                        "description": "optional rigid transform from the scaled, up-turned "
                        "mesh into the object frame, as a JSON Pose: position in metres, "
                        "orientation a unit quaternion (w, x, y, z)",
                    },
                },
            },
            "encoding": {
                "file": {"contentType": ", ".join(MEDIA_TYPES)},
                "object_from_mesh": {"contentType": "application/json"},
            },
        }
    },
}
#: models the request body refers to, which app.openapi adds to the components.
REFERENCED_MODELS = (_PoseIn,)


@dataclass(frozen=True)
class Upload:
    file: UploadFile
    file_type: str
    scale: float
    up_axis: str | None
    object_from_mesh: NDArray[np.float64] | None


def _text(form: FormData, name: str) -> str | None:
    values = form.getlist(name)
    if not values:
        return None
    if len(values) > 1:
        raise InvalidInput(f"{name}: given {len(values)} times")
    value = values[0]
    if not isinstance(value, str):
        raise InvalidInput(f"{name}: a form field, not a file")
    return value


# A JSON number, as the schema's "type: number" means (Python's float() also takes "inf",
# " 1", "1_0", which the schema does not).
_NUMBER = r"-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?"


def _scale(text: str | None) -> float:
    if text is None:
        return 1.0
    if not re.fullmatch(_NUMBER, text):
        raise InvalidInput(f"scale: not a number: {text[:40]!r}")
    scale = float(text)
    if not (np.isfinite(scale) and MIN_MESH_SCALE <= scale <= MAX_MESH_SCALE):
        raise InvalidInput(
            f"scale: metres per file unit must be in [{MIN_MESH_SCALE:g}, {MAX_MESH_SCALE:g}], "
            f"got {text[:40]!r}"
        )
    return scale


def _object_from_mesh(text: str | None) -> NDArray[np.float64] | None:
    if text is None:
        return None
    try:
        pose = _PoseIn.model_validate_json(text)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ()))
        raise InvalidInput(
            f"object_from_mesh{'.' + where if where else ''}: {first.get('msg', 'invalid')}"
        ) from None
    msg = convert.from_json(
        pose.model_dump(by_alias=True, exclude_none=True),
        common_pb2.Pose(),
        what="object_from_mesh",
    )
    return convert.matrix_from_pose(msg, name="object_from_mesh")


def _file_type(file: UploadFile, given: str | None) -> str:
    if given:
        return given
    name = file.filename or ""
    if "." in name:
        return name.rsplit(".", 1)[-1]
    media = (file.content_type or "").split(";", 1)[0].strip().lower()
    if media in MEDIA_TYPES:
        return MEDIA_TYPES[media]
    raise InvalidInput(
        f"format: cannot tell the mesh format of file {file.filename!r} (media type "
        f"{media or 'none'!r}); pass `format`"
    )


def parse(form: FormData) -> Upload:
    """The upload form -> its checked fields; InvalidInput naming the first bad one."""
    unknown = sorted(set(form.keys()) - set(FIELDS))
    if unknown:
        raise InvalidInput(f"unknown form fields {unknown}; expected {', '.join(FIELDS)}")
    files = form.getlist("file")
    if len(files) != 1 or not isinstance(files[0], UploadFile):
        raise InvalidInput("file: required, one file part (the mesh)")
    fmt = _text(form, "format")
    if fmt is not None and not re.fullmatch(FORMAT_PATTERN, fmt):
        raise InvalidInput(
            f"format: mesh format {fmt[:40]!r} not supported; use one of {SUPPORTED_FORMATS}"
        )
    up_axis = _text(form, "up_axis")
    if up_axis is not None and not re.fullmatch(UP_AXIS_PATTERN, up_axis):
        raise InvalidInput(f"up_axis must be one of x, y, z, -x, -y, -z, got {up_axis[:40]!r}")
    return Upload(
        file=files[0],
        file_type=_file_type(files[0], fmt),
        scale=_scale(_text(form, "scale")),
        up_axis=(up_axis or "").strip(" \t") or None,  # blank: z
        object_from_mesh=_object_from_mesh(_text(form, "object_from_mesh")),
    )
