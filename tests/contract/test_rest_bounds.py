"""The bounds the OpenAPI states, as behaviour: the mesh upload's format from the file part's
media type and its scale bounds, model building's iterations, image names and poses; each
refusal names the field, on REST and on gRPC alike, and stores nothing."""

from __future__ import annotations

import base64
from typing import Any

import grpc
import pytest
from google.protobuf import json_format

from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from superq.v1 import decomposer_pb2, decomposer_pb2_grpc, model_builder_pb2, model_builder_pb2_grpc


def _error(r: Any, says: str) -> None:
    assert r.status_code == 400, r.text
    err = r.json()["error"]
    assert err["code"] == "INVALID_ARGUMENT" and says in err["message"], err


@pytest.fixture(scope="module")
def chair_obj() -> bytes:
    return mesh_to_bytes(box_chair(), "obj")


def test_the_format_may_come_from_the_file_parts_media_type(
    client: Any, chair_obj: bytes, stored: Any
) -> None:
    by_media = client.post("/v1/meshes", files={"file": ("chair", chair_obj, "model/obj")})
    by_name = client.post("/v1/meshes", files={"file": ("chair.obj", chair_obj)})
    assert by_media.status_code == by_name.status_code == 201, by_media.text
    assert by_media.json()["meshId"] == by_name.json()["meshId"]
    before = stored()
    _error(
        client.post("/v1/meshes", files={"file": ("chair", chair_obj, "application/octet-stream")}),
        "format: cannot tell the mesh format",
    )
    # the format field wins over both: the OBJ text read as STL holds no mesh
    _error(
        client.post(
            "/v1/meshes",
            files={"file": ("chair.obj", chair_obj, "model/obj")},
            data={"format": "stl"},
        ),
        "mesh has no vertices",
    )
    assert stored() == before


def test_a_blank_up_axis_is_z(client: Any, chair_obj: bytes) -> None:
    blank = client.post("/v1/meshes", files={"file": ("c.obj", chair_obj)}, data={"up_axis": " "})
    plain = client.post("/v1/meshes", files={"file": ("c.obj", chair_obj)}, data={"up_axis": "Z"})
    assert blank.status_code == plain.status_code == 201, blank.text
    assert blank.json()["meshId"] == plain.json()["meshId"]


@pytest.mark.parametrize("scale", ["1e-7", "2e6", "nan", "inf", "0", "-1", " 1", "1_0"])
def test_the_scale_bounds_on_both_protocols(
    client: Any, channel: grpc.Channel, chair_obj: bytes, stored: Any, scale: str
) -> None:
    before = stored()
    r = client.post("/v1/meshes", files={"file": ("c.obj", chair_obj)}, data={"scale": scale})
    _error(r, "scale")
    value = float(scale.replace("_", ""))
    # the proto's 0 means 1; " 1" and "1_0" are form text only (gRPC carries a double)
    if value != 0 and not 1e-6 <= value <= 1e6:
        stub = decomposer_pb2_grpc.DecomposerStub(channel)
        with pytest.raises(grpc.RpcError) as err:
            stub.UploadMesh(
                decomposer_pb2.UploadMeshRequest(data=chair_obj, format="obj", scale=value),
                timeout=30,
            )
        assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert "scale must be in [1e-06, 1e+06]" in err.value.details()
    assert stored() == before


def test_the_scale_bounds_admit_millimetres_to_kilometres(client: Any, chair_obj: bytes) -> None:
    # the chair is 0.45 m across: 1e-3 m per unit makes it 0.45 mm (refused: under 1 mm),
    # 1e-2 m per unit 4.5 mm (taken)
    assert (
        client.post(
            "/v1/meshes", files={"file": ("c.obj", chair_obj)}, data={"scale": "0.01"}
        ).status_code
        == 201
    )
    _error(
        client.post("/v1/meshes", files={"file": ("c.obj", chair_obj)}, data={"scale": "0.001"}),
        "the minimum is 0.001 m",
    )


def _build_body(views: Any) -> dict[str, Any]:
    return {
        "options": {"name": "box", "iterations": 30, "intrinsics": views.intrinsics},
        "images": [
            {"imageName": f"v{i}.png", "data": base64.b64encode(png).decode()}
            for i, png in enumerate(views.pngs)
        ],
    }


def test_model_building_refuses_what_its_schema_refuses(
    client: Any, channel: grpc.Channel, model_views: Any, stored: Any
) -> None:
    before = stored()
    body = _build_body(model_views)
    too_many = {**body, "options": {**body["options"], "iterations": 100_001}}
    _error(client.post("/v1/models", json=too_many), "iterations")
    twice = {**body, "images": [*body["images"], body["images"][0]]}
    _error(client.post("/v1/models", json=twice), "images[6].image_name: 'v0.png' given twice")
    posed = [{**body["images"][0], "hasPose": True}, *body["images"][1:]]
    _error(client.post("/v1/models", json={**body, "images": posed}), "has_pose is true")
    no_size = {**body, "options": {**body["options"], "intrinsics": {"fx": 40.0, "fy": 40.0}}}
    _error(client.post("/v1/models", json=no_size), "options.intrinsics.width: Field required")
    # gRPC: the same iteration bound, before anything is stored
    builder = model_builder_pb2_grpc.ModelBuilderStub(channel)
    opts = json_format.ParseDict(too_many["options"], model_builder_pb2.BuildOptions())
    chunks = [model_builder_pb2.BuildModelChunk(options=opts)] + [
        model_builder_pb2.BuildModelChunk(
            image=model_builder_pb2.ImageChunk(image_name=f"v{i}.png", data=png)
        )
        for i, png in enumerate(model_views.pngs)
    ]
    with pytest.raises(grpc.RpcError) as err:
        builder.BuildModel(iter(chunks), timeout=30)
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "iterations must be 0 (default) or 1..100000" in err.value.details()
    assert stored() == before
