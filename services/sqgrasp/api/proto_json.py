"""The proto3 JSON of the hot answers, as ``json_format.MessageToDict`` prints it, faster.

``MessageToDict`` walks the descriptors of every field of every message it prints, in pure
Python: for a NearestGraspsResponse of 5 grasps it took 160 us, three times the query it
answers. A :class:`_Plan` does that walk once per message type and keeps, per field, its
JSON name, how its value prints and its default; printing is then one loop over those.

The output is the same dict, key order included, as ``MessageToDict(msg,
always_print_fields_with_no_presence=True)`` (``convert.to_json``): the fields that are set
first, in field-number order, then the unset ones without presence, in declaration order,
with their defaults; messages only when set; doubles as numbers, "NaN", "Infinity" or
"-Infinity"; enums by name (an unknown number as the number). A type with anything else
(maps, oneofs, 64-bit integers, bytes, 32-bit floats, optional scalars, extensions,
well-known types, enum values with JSON options) has no plan: :func:`plan_for` returns None
and ``convert.to_json`` prints it with ``MessageToDict``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message

_FD = FieldDescriptor
# Printed as the value itself: upb hands back a Python int, str or bool.
_PLAIN = (_FD.CPPTYPE_INT32, _FD.CPPTYPE_UINT32, _FD.CPPTYPE_BOOL, _FD.CPPTYPE_STRING)


def _double(value: float) -> float | str:
    if math.isfinite(value):
        return value
    if math.isnan(value):
        return "NaN"
    return "Infinity" if value > 0.0 else "-Infinity"


class _Unsupported(Exception):
    """The type has a field this printer does not print as MessageToDict would."""


class _Field:
    __slots__ = ("name", "json_name", "repeated", "message", "convert", "is_set", "default")

    def __init__(self, field: FieldDescriptor, plans: dict[str, _Plan | None]) -> None:
        self.name = field.name
        self.json_name = field.json_name
        self.repeated = field.is_repeated
        self.message: _Plan | None = None
        self.convert: Callable[[Any], Any] | None = None  # None: printed as it is
        zero = field.default_value
        # A scalar without presence is set (listed first) when it is not its zero; a double
        # by its bits, as upb lists it: -0.0 is set.
        self.is_set: Callable[[Any], bool] = lambda v: v != zero
        if field.is_extension:
            raise _Unsupported(field.full_name)
        cpp = field.cpp_type
        if cpp == _FD.CPPTYPE_MESSAGE:
            sub = _plan(field.message_type, plans)
            if sub is None:
                raise _Unsupported(field.full_name)
            self.message = sub
        elif field.has_presence and not self.repeated:
            raise _Unsupported(field.full_name)  # optional / oneof scalars
        elif cpp == _FD.CPPTYPE_DOUBLE:
            self.convert = _double
            self.is_set = lambda v: v != 0.0 or math.copysign(1.0, v) < 0.0
        elif cpp == _FD.CPPTYPE_ENUM:
            values = field.enum_type.values
            if field.enum_type.full_name == "google.protobuf.NullValue" or any(
                v.has_options for v in values
            ):
                raise _Unsupported(field.full_name)
            names = {v.number: v.name for v in values}
            self.convert = lambda n: names.get(n, n)
        elif cpp not in _PLAIN or field.type == _FD.TYPE_BYTES:
            raise _Unsupported(field.full_name)
        if self.repeated or self.message is not None:
            self.default: Any = None  # repeated: a new [] each time; a message: left out
        else:
            self.default = zero if self.convert is None else self.convert(zero)


class _Plan:
    """How to print one message type (see the module docstring)."""

    def __init__(self, desc: Descriptor, plans: dict[str, _Plan | None]) -> None:
        plans[desc.full_name] = None  # a recursive type has no plan (none of ours is one)
        if desc.full_name.startswith("google.protobuf.") or desc.GetOptions().map_entry:
            raise _Unsupported(desc.full_name)
        if desc.oneofs or desc.extension_ranges:
            raise _Unsupported(desc.full_name)
        fields = [_Field(f, plans) for f in desc.fields]  # declaration order
        self.by_number = sorted(fields, key=lambda f: desc.fields_by_name[f.name].number)
        self.declared = fields

    def print(self, msg: Message) -> dict[str, Any]:
        out: dict[str, Any] = {}
        unset: list[_Field] = []
        for f in self.by_number:
            value = getattr(msg, f.name)
            if f.repeated:
                if not value:
                    unset.append(f)
                elif f.message is not None:
                    sub = f.message
                    out[f.json_name] = [sub.print(v) for v in value]
                elif f.convert is not None:
                    conv = f.convert
                    out[f.json_name] = [conv(v) for v in value]
                else:
                    out[f.json_name] = list(value)
            elif f.message is not None:
                if msg.HasField(f.name):
                    out[f.json_name] = f.message.print(value)
            elif f.is_set(value):
                out[f.json_name] = value if f.convert is None else f.convert(value)
            else:
                unset.append(f)
        if unset:
            if len(unset) > 1:
                unset.sort(key=self.declared.index)
            for f in unset:
                out[f.json_name] = [] if f.repeated else f.default
        return out


def _plan(desc: Descriptor, plans: dict[str, _Plan | None]) -> _Plan | None:
    if desc.full_name in plans:
        return plans[desc.full_name]
    try:
        plan = _Plan(desc, plans)
    except _Unsupported:
        return None  # _Plan left None in plans
    plans[desc.full_name] = plan
    return plan


_PLANS: dict[str, _Plan | None] = {}


def plan_for(desc: Descriptor) -> _Plan | None:
    """The printing plan of a message type, or None when MessageToDict must print it."""
    return _plan(desc, _PLANS)
