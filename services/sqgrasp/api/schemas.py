"""Pydantic models generated from the proto descriptors: the REST bodies, documented in OpenAPI.

One generator instead of hand-written mirrors, so the REST schema cannot drift from the
proto. Models follow the proto3 JSON mapping:

- field names in lowerCamelCase (requests also accept the proto snake_case names);
- 64-bit integers are strings in responses (requests take a number or a decimal string);
  the API's counts are 32-bit, so they are JSON numbers;
- bytes are base64 strings; enums their value names.

Request models are strict (no coercion: ``"0.8"`` is not a number, ``1`` is not a bool,
unknown fields are rejected, NaN/Infinity are rejected); response models describe exactly
what :func:`sqgrasp.api.convert.to_json` prints (fields without presence always printed).
Descriptions (frames, units, quaternion order) are the proto comments (:mod:`.proto_docs`).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Path
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from pydantic import (
    AliasChoices,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    create_model,
    model_validator,
)

from ..core.constants import (
    DEFAULT_RESOLUTION,
    MAX_K,
    MAX_POSITION_M,
    MAX_RESOLUTION,
    MIN_RESOLUTION,
)
from ..core.gripper import MAX_DIMENSION_M, MIN_DIMENSION_M, PRESETS
from ..core.transforms import QUAT_COMPONENT_MAX, QUAT_LARGEST_MIN
from ..model_builder.service import (
    MAX_BUILD_ITERATIONS,
    MAX_FIELD_RESOLUTION,
    MAX_IMAGES,
    MIN_FIELD_RESOLUTION,
    MIN_IMAGES,
)
from .convert import GRIPPER_DIMENSIONS
from .proto_docs import comment

_U32 = 2**32 - 1
_U64 = 2**64 - 1
_JSON_INT = 2**53 - 1  # the largest integer every JSON parser reads exactly
_I32 = 2**31 - 1
_I64 = 2**63 - 1
# Exactly what protobuf's JSON parser decodes (either base64 alphabet, padding optional), so a
# string the schema admits is never refused by the parser: groups of four characters and a
# last group of two or three (one more than a multiple of four is not base64).
_B64 = "[A-Za-z0-9+/_-]"
_BASE64 = rf"^(?:{_B64}{{4}})*(?:{_B64}{{2,3}})?={{0,2}}$"
# The same, at least one byte: files and images.
_BASE64_NONEMPTY = rf"^(?:{_B64}{{4}})*(?:{_B64}{{4}}|{_B64}{{2,3}})={{0,2}}$"

_REQUEST_CONFIG = ConfigDict(extra="forbid", strict=True)
_RESPONSE_CONFIG = ConfigDict(extra="forbid")

_cache: dict[tuple[str, bool, tuple[str, ...], str], type[BaseModel]] = {}


def _integral(value: Any) -> Any:
    """A JSON number with no fraction (``65.0``) as the int it is: JSON Schema's "integer"
    admits it and so does protobuf's JSON parser; the strict int check then sees an int."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _int(lo: int, hi: int) -> Any:
    """A request integer in [lo, hi]: strict (no strings, no bools), integral floats taken.
    The bounds come before the validator, so the JSON schema states them."""
    return Annotated[int, Field(ge=lo, le=hi), BeforeValidator(_integral)]


def _scalar(field: FieldDescriptor, request: bool) -> Any:
    t = field.type
    if t in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        return Annotated[float, Field(allow_inf_nan=False)] if request else float
    if t in (FieldDescriptor.TYPE_UINT32, FieldDescriptor.TYPE_FIXED32):
        return _int(0, _U32) if request else Annotated[int, Field(ge=0, le=_U32)]
    if t in (
        FieldDescriptor.TYPE_INT32,
        FieldDescriptor.TYPE_SINT32,
        FieldDescriptor.TYPE_SFIXED32,
    ):
        return _int(-_I32 - 1, _I32) if request else Annotated[int, Field(ge=-_I32 - 1, le=_I32)]
    if t in (FieldDescriptor.TYPE_UINT64, FieldDescriptor.TYPE_FIXED64):
        if request:
            # As a JSON number only up to 2^53 - 1: beyond it a number is a float to most
            # parsers (2^64 - 1 reads as 2^64, over the bound). Larger values as strings,
            # of at most 19 digits (every one of them a uint64).
            return _int(0, _JSON_INT) | Annotated[str, Field(pattern=r"^[0-9]{1,19}$")]
        return Annotated[str, Field(pattern=r"^[0-9]+$")]
    if t in (
        FieldDescriptor.TYPE_INT64,
        FieldDescriptor.TYPE_SINT64,
        FieldDescriptor.TYPE_SFIXED64,
    ):
        if request:
            return _int(-_JSON_INT, _JSON_INT) | Annotated[str, Field(pattern=r"^-?[0-9]{1,18}$")]
        return Annotated[str, Field(pattern=r"^-?[0-9]+$")]
    if t == FieldDescriptor.TYPE_BOOL:
        return bool
    if t == FieldDescriptor.TYPE_STRING:
        return str
    if t == FieldDescriptor.TYPE_BYTES:
        return Annotated[str, Field(pattern=_BASE64, description="base64")]
    if t == FieldDescriptor.TYPE_ENUM:
        return Literal[tuple(v.name for v in field.enum_type.values)]
    raise TypeError(f"unsupported proto field type {t} for {field.full_name}")


# --- what the API refuses, stated in the request schema ------------------------------------
# Each rule is the same bound the API layer and the core check (convert, wire_pose,
# core.transforms, model_builder.service), so a request the OpenAPI admits is one the API
# accepts, and one it refuses is refused with 400 by the model before any work.
def _zero_or_int(lo: int, hi: int, what: str) -> Any:
    """0 (the default) or an integer in [lo, hi]: OpenAPI ``anyOf [const 0, [lo, hi]]``."""
    return Annotated[
        Annotated[Literal[0] | Annotated[int, Field(ge=lo, le=hi)], BeforeValidator(_integral)],
        Field(description=f"0 ({what}) or {lo}..{hi}"),
    ]


def _zero_or_float(lo: float, hi: float) -> Any:
    """0 (the default) or a number in [lo, hi]."""
    return (
        Annotated[float, Field(ge=0.0, le=0.0, allow_inf_nan=False)]
        | Annotated[float, Field(ge=lo, le=hi, allow_inf_nan=False)]
    )


def _bounded(lo: float, hi: float) -> Any:
    return Annotated[float, Field(ge=lo, le=hi, allow_inf_nan=False)]


def _encoded_file(fmt: str, what: str) -> Any:
    """Base64 bytes of a file, at least one byte. ``format`` names the file kind (OpenAPI
    formats are open: a validator that does not know it only checks the pattern)."""
    return Annotated[
        str,
        Field(
            pattern=_BASE64_NONEMPTY,
            description=f"base64 of {what}",
            json_schema_extra={"format": fmt},
        ),
    ]


_GRIPPER_DIMENSION = _zero_or_float(MIN_DIMENSION_M, MAX_DIMENSION_M)
_POSITION = _bounded(-MAX_POSITION_M, MAX_POSITION_M)
_QUAT_COMPONENT = _bounded(-QUAT_COMPONENT_MAX, QUAT_COMPONENT_MAX)
_INTRINSIC_SIZE = _int(8, 8192)
_FOCAL = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]

#: request field (proto full name) -> its type, replacing the proto's plain scalar.
_REQUEST_TYPES: dict[str, Any] = {
    "superq.v1.DecomposeParameters.resolution": _zero_or_int(
        MIN_RESOLUTION, MAX_RESOLUTION, f"the default, {DEFAULT_RESOLUTION}"
    ),
    "superq.v1.GripperSpec.preset": Literal[("", *sorted(PRESETS))],
    **{f"superq.v1.GripperSpec.{d}": _GRIPPER_DIMENSION for d in GRIPPER_DIMENSIONS},
    **{f"superq.v1.Vector3.{a}": _POSITION for a in "xyz"},
    **{f"superq.v1.Quaternion.{a}": _QUAT_COMPONENT for a in "wxyz"},
    "superq.v1.NearestGraspsRequest.k": _int(0, MAX_K),
    "superq.v1.NearestGraspsRequest.rotation_weight": Annotated[
        float, Field(ge=0.0, allow_inf_nan=False)
    ],
    "superq.v1.LocateRequest.image": _encoded_file("image-base64", "a PNG or JPEG file"),
    "superq.v1.LocateRequest.depth": _encoded_file("png-base64", "a single-channel PNG"),
    "superq.v1.LocateRequest.mask": _encoded_file("png-base64", "a single-channel PNG"),
    "superq.v1.LocateRequest.depth_scale": _bounded(0.0, 1.0),
    "superq.v1.ImageChunk.image_name": Annotated[str, Field(min_length=1)],
    "superq.v1.ImageChunk.data": _encoded_file("image-base64", "a PNG or JPEG file"),
    "superq.v1.BuildOptions.metres_per_unit": Annotated[float, Field(ge=0.0, allow_inf_nan=False)],
    "superq.v1.BuildOptions.iterations": _int(0, MAX_BUILD_ITERATIONS),
    "superq.v1.BuildOptions.field_resolution": _zero_or_int(
        MIN_FIELD_RESOLUTION, MAX_FIELD_RESOLUTION, "the builder's default"
    ),
    "superq.v1.CameraIntrinsics.fx": _FOCAL,
    "superq.v1.CameraIntrinsics.fy": _FOCAL,
}
#: request model name -> its fields the API requires (proto3 has no "required"; an absent
#: field is its zero, which these refuse).
_REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    # An unset orientation is the zero quaternion, which is no rotation.
    "PoseIn": ("orientation",),
    "ImageChunkIn": ("image_name", "data"),
    "BuildOptionsIn": ("intrinsics",),
    "CameraIntrinsicsIn": ("fx", "fy"),
    "BuildCameraIntrinsicsIn": ("width", "height", "fx", "fy"),
}
#: nested request messages whose rules differ by where they are: a locate request's
#: intrinsics may leave the size 0 ("the image's"), model building's may not.
_NESTED_MODEL_NAMES: dict[str, str] = {
    "superq.v1.BuildOptions.intrinsics": "BuildCameraIntrinsicsIn",
}
#: repeated request fields: (min items, max items).
_REQUEST_ITEMS: dict[str, tuple[int, int]] = {
    "superq.v1.BuildModelRequest.images": (MIN_IMAGES, MAX_IMAGES),
}


def _image_pose_rule() -> dict[str, Any]:
    """An image that says it has a pose carries it: ``hasPose: true`` needs
    ``worldFromCamera`` (an unset one would be the zero quaternion)."""
    schema = {
        "anyOf": [
            {"properties": {"hasPose": {"enum": [False, None]}}},
            {
                "required": ["worldFromCamera"],
                "properties": {"worldFromCamera": {"type": "object"}},
            },
        ]
    }

    def posed(self: Any) -> Any:
        if self.has_pose and self.world_from_camera is None:
            raise ValueError("has_pose is true but world_from_camera is not given")
        return self

    return {
        "__validators__": {"posed": model_validator(mode="after")(posed)},
        "json_schema_extra": schema,
    }


def _message_rule(descriptor: Descriptor) -> dict[str, Any]:
    """A request message's rule across its fields: a validator and its JSON schema."""
    if descriptor.full_name == "superq.v1.ImageChunk":
        return _image_pose_rule()
    if descriptor.full_name == "superq.v1.Quaternion":
        return _quaternion_rule()
    return {}


def _quaternion_rule() -> dict[str, Any]:
    """What a Quaternion's model adds: the largest |component| is at least QUAT_LARGEST_MIN,
    as OpenAPI ``anyOf`` (one branch per component) and as a validator."""
    big = {
        "type": "number",
        "anyOf": [{"minimum": QUAT_LARGEST_MIN}, {"maximum": -QUAT_LARGEST_MIN}],
    }
    schema = {
        "anyOf": [{"required": [a], "properties": {a: big}} for a in "wxyz"],
        "description": "a rotation as a unit quaternion, scalar w first: its norm within 1e-3 "
        f"of 1 (else refused with a hint about the w, x, y, z order). Each component within "
        f"+-{QUAT_COMPONENT_MAX}, the largest |component| at least {QUAT_LARGEST_MIN} (true of "
        "every unit quaternion); an unset or zero orientation is refused",
    }

    def largest(self: Any) -> Any:
        if max(abs(self.w or 0.0), abs(self.x or 0.0), abs(self.y or 0.0), abs(self.z or 0.0)) < (
            QUAT_LARGEST_MIN
        ):
            raise ValueError(
                f"the largest |component| of a quaternion (w, x, y, z) must be at least "
                f"{QUAT_LARGEST_MIN}; a zero or unset orientation is no rotation"
            )
        return self

    return {
        "__validators__": {"largest_component": model_validator(mode="after")(largest)},
        "json_schema_extra": schema,
    }


def _request_type(field: FieldDescriptor, model_name: str) -> Any:
    if field.containing_type.full_name == "superq.v1.CameraIntrinsics" and field.name in (
        "width",
        "height",
    ):
        if model_name == "BuildCameraIntrinsicsIn":
            return _INTRINSIC_SIZE
        return Annotated[
            Literal[0] | Annotated[int, Field(ge=8, le=8192)], BeforeValidator(_integral)
        ]
    return _REQUEST_TYPES.get(field.full_name)


def _value_type(field: FieldDescriptor, request: bool, model_name: str) -> Any:
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        nested = _NESTED_MODEL_NAMES.get(field.full_name) if request else None
        return model_for(field.message_type, request=request, name=nested)
    if request:
        rule = _request_type(field, model_name)
        if rule is not None:
            return rule
    return _scalar(field, request)


def model_for(
    descriptor: Descriptor,
    *,
    request: bool,
    exclude: tuple[str, ...] = (),
    required: tuple[str, ...] = (),
    name: str | None = None,
    doc: str | None = None,
) -> type[BaseModel]:
    """The pydantic model of a proto message's JSON form.

    Parameters
    ----------
    descriptor : the message descriptor (``Msg.DESCRIPTOR``).
    request : strict request model (True) or response model (False).
    exclude : proto field names left out (e.g. ids that come from the URL path).
    required : request fields that must be present (proto3 has no "required"; the API does).
    name : the model (OpenAPI component) name; default ``<Message>`` / ``<Message>In``.
    """
    model_name = name or (descriptor.name + ("In" if request else ""))
    key = (
        descriptor.full_name,
        request,
        tuple(sorted(exclude)) + tuple(sorted(required)),
        model_name,
    )
    if key in _cache:
        return _cache[key]
    fields: dict[str, Any] = {}
    for f in descriptor.fields:
        if f.name in exclude:
            continue
        is_map = f.type == FieldDescriptor.TYPE_MESSAGE and f.message_type.GetOptions().map_entry
        if is_map:
            vt = _value_type(f.message_type.fields_by_name["value"], request, model_name)
            typ: Any = dict[str, vt]  # type: ignore[valid-type]
        elif f.is_repeated:
            typ = list[_value_type(f, request, model_name)]  # type: ignore[misc]
            if request and f.full_name in _REQUEST_ITEMS:
                lo, hi = _REQUEST_ITEMS[f.full_name]
                typ = Annotated[typ, Field(min_length=lo, max_length=hi)]
        else:
            typ = _value_type(f, request, model_name)
        alias: dict[str, Any] = (
            {
                "validation_alias": AliasChoices(f.json_name, f.name),
                "serialization_alias": f.json_name,
            }
            if request
            else {"alias": f.json_name}
        )
        described = comment(f.full_name)
        if described:
            alias["description"] = described
        if request and (f.name in required or f.name in _REQUIRED_FIELDS.get(model_name, ())):
            fields[f.name] = (typ, Field(**alias))
        elif request or f.has_presence:
            # Requests: every field optional (proto3 defaults); responses: fields with
            # presence (messages, oneof members) appear only when set.
            fields[f.name] = (typ | None, Field(default=None, **alias))
        else:
            fields[f.name] = (typ, Field(**alias))
    config = _REQUEST_CONFIG if request else _RESPONSE_CONFIG
    extra = _message_rule(descriptor) if request else {}
    if "json_schema_extra" in extra:
        config = ConfigDict(**config, json_schema_extra=extra["json_schema_extra"])
    model = create_model(
        model_name,
        __config__=config,
        __doc__=doc or comment(descriptor.full_name) or f"JSON of superq {descriptor.full_name}.",
        __validators__=extra.get("__validators__"),
        **fields,
    )
    _cache[key] = model
    return model


def request_dict(body: BaseModel) -> dict[str, Any]:
    """A validated request model back to proto3 JSON (camelCase, unset fields left out)."""
    return body.model_dump(by_alias=True, exclude_unset=True, exclude_none=True)


class ErrorDetail(BaseModel):
    code: str = Field(description="the gRPC status name, e.g. INVALID_ARGUMENT, NOT_FOUND")
    message: str = Field(description="what was wrong, naming the field or id")
    details: list[dict[str, Any]] | None = Field(
        default=None, description="per-field validation errors"
    )


class ErrorBody(BaseModel):
    """Every 4xx/5xx answer of the REST API."""

    error: ErrorDetail


class Status(BaseModel):
    status: str


# A mesh id in a path, as the store spells it (documented in OpenAPI, checked by FastAPI).
MeshId = Annotated[
    str, Path(pattern=r"^mesh:sha256:[0-9a-f]{64}$", description="a mesh id: mesh:sha256:<64 hex>")
]
