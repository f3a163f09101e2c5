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
from pydantic import AliasChoices, BaseModel, ConfigDict, Field, create_model

from .proto_docs import comment

_U32 = 2**32 - 1
_U64 = 2**64 - 1
_I32 = 2**31 - 1
_I64 = 2**63 - 1
_BASE64 = r"^[A-Za-z0-9+/_-]*={0,2}$"

_REQUEST_CONFIG = ConfigDict(extra="forbid", strict=True)
_RESPONSE_CONFIG = ConfigDict(extra="forbid")

_cache: dict[tuple[str, bool, tuple[str, ...], str], type[BaseModel]] = {}


def _scalar(field: FieldDescriptor, request: bool) -> Any:
    t = field.type
    if t in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        return Annotated[float, Field(allow_inf_nan=False)] if request else float
    if t in (FieldDescriptor.TYPE_UINT32, FieldDescriptor.TYPE_FIXED32):
        return Annotated[int, Field(ge=0, le=_U32)]
    if t in (
        FieldDescriptor.TYPE_INT32,
        FieldDescriptor.TYPE_SINT32,
        FieldDescriptor.TYPE_SFIXED32,
    ):
        return Annotated[int, Field(ge=-_I32 - 1, le=_I32)]
    if t in (FieldDescriptor.TYPE_UINT64, FieldDescriptor.TYPE_FIXED64):
        if request:
            return (
                Annotated[int, Field(ge=0, le=_U64)]
                | Annotated[str, Field(pattern=r"^[0-9]{1,20}$")]
            )
        return Annotated[str, Field(pattern=r"^[0-9]+$")]
    if t in (
        FieldDescriptor.TYPE_INT64,
        FieldDescriptor.TYPE_SINT64,
        FieldDescriptor.TYPE_SFIXED64,
    ):
        if request:
            return (
                Annotated[int, Field(ge=-_I64 - 1, le=_I64)]
                | Annotated[str, Field(pattern=r"^-?[0-9]{1,19}$")]
            )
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


def _value_type(field: FieldDescriptor, request: bool) -> Any:
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        return model_for(field.message_type, request=request)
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
            vt = _value_type(f.message_type.fields_by_name["value"], request)
            typ: Any = dict[str, vt]  # type: ignore[valid-type]
        elif f.is_repeated:
            typ = list[_value_type(f, request)]  # type: ignore[misc]
        else:
            typ = _value_type(f, request)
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
        if request and f.name in required:
            fields[f.name] = (typ, Field(**alias))
        elif request or f.has_presence:
            # Requests: every field optional (proto3 defaults); responses: fields with
            # presence (messages, oneof members) appear only when set.
            fields[f.name] = (typ | None, Field(default=None, **alias))
        else:
            fields[f.name] = (typ, Field(**alias))
    config = _REQUEST_CONFIG if request else _RESPONSE_CONFIG
    model = create_model(
        model_name,
        __config__=config,
        __doc__=doc or comment(descriptor.full_name) or f"JSON of superq {descriptor.full_name}.",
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
