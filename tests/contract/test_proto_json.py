"""proto_json prints every message type it has a plan for exactly as json_format's
MessageToDict does (the REST answers' shape), key order and special floats included."""

from __future__ import annotations

import json
import math
import random
from typing import Any

import pytest
from google.protobuf import json_format
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message

from sqgrasp.api import convert, proto_json
from superq.v1 import common_pb2, decomposer_pb2, grasp_planner_pb2, model_builder_pb2

_FD = FieldDescriptor
_DOUBLES = (0.0, -0.0, 1.5, -2.25e-7, 1e300, math.nan, math.inf, -math.inf, 0.1 + 0.2)
_TYPES = [
    d
    for mod in (common_pb2, decomposer_pb2, grasp_planner_pb2, model_builder_pb2)
    for d in mod.DESCRIPTOR.message_types_by_name.values()
]


def _scalar(field: FieldDescriptor, rng: random.Random) -> Any:
    if rng.random() < 0.3 and not field.is_repeated:
        return field.default_value  # zeros: printed after the set fields
    cpp = field.cpp_type
    if cpp == _FD.CPPTYPE_DOUBLE:
        return rng.choice(_DOUBLES) if rng.random() < 0.5 else rng.uniform(-10, 10)
    if cpp == _FD.CPPTYPE_BOOL:
        return True
    if cpp == _FD.CPPTYPE_STRING:
        return rng.choice(["ok", 'rank 1: é ∆ "quoted"', "x" * 50])
    if cpp == _FD.CPPTYPE_ENUM:
        numbers = [v.number for v in field.enum_type.values]
        return rng.choice([*numbers, max(numbers) + 7])  # an unknown number too
    if cpp == _FD.CPPTYPE_UINT32:
        return rng.choice([1, 7, 2**32 - 1])
    return rng.choice([1, -5, 2**31 - 1])


def _fill(msg: Message, rng: random.Random, depth: int = 0) -> Message:
    for field in msg.DESCRIPTOR.fields:
        if field.cpp_type == _FD.CPPTYPE_MESSAGE:
            if depth > 3 or rng.random() < 0.25:
                continue  # unset: left out
            if field.is_repeated:
                for _ in range(rng.randrange(4)):
                    _fill(getattr(msg, field.name).add(), rng, depth + 1)
            else:
                _fill(getattr(msg, field.name), rng, depth + 1)
                getattr(msg, field.name).SetInParent()
        elif field.is_repeated:
            getattr(msg, field.name).extend(_scalar(field, rng) for _ in range(rng.randrange(4)))
        else:
            setattr(msg, field.name, _scalar(field, rng))
    return msg


def _expected(msg: Message) -> dict[str, Any]:
    out: dict[str, Any] = json_format.MessageToDict(msg, always_print_fields_with_no_presence=True)
    return out


@pytest.mark.parametrize(
    "desc", [d for d in _TYPES if proto_json.plan_for(d)], ids=lambda d: d.name
)
def test_a_planned_type_prints_as_message_to_dict(desc: Descriptor) -> None:
    rng = random.Random(desc.full_name)
    cls = json_format.symbol_database.Default().GetSymbol(desc.full_name)
    plan = proto_json.plan_for(desc)
    assert plan is not None
    for _ in range(150):
        msg = _fill(cls(), rng)
        # json.dumps: the same keys in the same order, the same values (NaN as "NaN").
        assert json.dumps(plan.print(msg)) == json.dumps(_expected(msg))
    assert json.dumps(plan.print(cls())) == json.dumps(_expected(cls()))  # all defaults


def test_the_nearest_answer_has_a_plan_and_to_json_uses_it() -> None:
    assert proto_json.plan_for(grasp_planner_pb2.NearestGraspsResponse.DESCRIPTOR) is not None
    msg = grasp_planner_pb2.NearestGraspsResponse(seq=3, object_id="m", rotation_weight=0.1)
    g = msg.grasps.add(superquadric_index=2, translation_distance=0.5, valid=True, reason="r")
    g.pose.orientation.w = 1.0
    assert convert.to_json(msg) == _expected(msg)
    grasp = convert.to_json(msg)["grasps"][0]
    assert grasp["rotationDistance"] == 0.0  # no presence: printed at zero
    assert grasp["pose"] == {"orientation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0}}  # unset: out


def test_types_with_maps_oneofs_or_64_bit_integers_are_left_to_json_format() -> None:
    # GraspSetSummary has a map; BuildModelChunk a oneof; UploadMeshRequest bytes.
    for cls in (
        grasp_planner_pb2.GraspSetSummary,
        model_builder_pb2.BuildModelChunk,
        decomposer_pb2.UploadMeshRequest,
    ):
        assert proto_json.plan_for(cls.DESCRIPTOR) is None
    summary = grasp_planner_pb2.GraspSetSummary(valid=3)
    summary.rejected["collision"] = 2
    assert convert.to_json(summary) == _expected(summary)
