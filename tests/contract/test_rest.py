"""Every REST route, explicit cases: status codes, proto3 JSON bodies, strictness, errors,
and proto <-> JSON parity with the gRPC answers."""

from __future__ import annotations

import base64
import io
import math
from typing import Any

import grpc
import pytest
from google.protobuf import json_format

from sqgrasp.api import convert
from sqgrasp.api.rest import create_app
from sqgrasp.settings import Settings
from superq.v1 import common_pb2, grasp_planner_pb2, grasp_planner_pb2_grpc

POSE = {"position": {"x": 0.8, "y": 0, "z": 0.4}, "orientation": {"w": 0, "x": 0, "y": 0, "z": 1}}


def _error(r: Any, status: int, code: str) -> str:
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error"} and body["error"]["code"] == code, body
    return str(body["error"]["message"])


# --- operations -------------------------------------------------------------------------------
def test_healthz_readyz_openapi_docs(client: Any) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json() == {"status": "ready"}
    spec = client.get("/openapi.json").json()
    for path in (
        "/v1/meshes",
        "/v1/meshes/{mesh_id}",
        "/v1/meshes/{mesh_id}/superquadrics",
        "/v1/objects/{object_id}/grasps",
        "/v1/objects/{object_id}/grasps:nearest",
        "/v1/models",
        "/v1/jobs/{job_id}",
        "/healthz",
        "/readyz",
        "/metrics",
    ):
        assert path in spec["paths"], path
    schemas = spec["components"]["schemas"]
    # response models mirror the proto JSON: camelCase names, 32-bit counts as numbers
    assert {"seq", "grasps", "serverSeconds", "objectId", "superquadricsTried"} <= set(
        schemas["NearestGraspsResponse"]["properties"]
    )
    assert schemas["NearestGraspsResponse"]["properties"]["seq"]["type"] == "integer"
    docs = client.get("/docs")
    assert docs.status_code == 200 and "swagger" in docs.text.lower()


def test_readyz_is_503_when_the_store_is_unreachable(tmp_path: Any) -> None:
    from fastapi.testclient import TestClient

    from sqgrasp.api.rest import create_app as make
    from sqgrasp.engine import create_engine

    # A Redis store on a port nothing listens on (port 1 is never a redis-server here).
    engine = create_engine(Settings(store="redis://127.0.0.1:1/0"))
    try:
        with TestClient(make(engine)) as c:
            assert c.get("/healthz").status_code == 200  # the process is up ...
            _error(c.get("/readyz"), 503, "UNAVAILABLE")  # ... but not ready
    finally:
        engine.close()


def test_metrics_count_requests_by_route(client: Any, object_id: str) -> None:
    client.get(f"/v1/meshes/{object_id}")
    client.get("/v1/meshes/mesh:sha256:" + "0" * 64)
    text = client.get("/metrics").text
    assert (
        'sqgrasp_http_requests_total{method="GET",route="/v1/meshes/{mesh_id}",status="200"}'
        in text
    )
    assert (
        'sqgrasp_http_requests_total{method="GET",route="/v1/meshes/{mesh_id}",status="404"}'
        in text
    )
    assert "sqgrasp_http_request_seconds_bucket" in text


def test_metrics_include_the_grpc_side(client: Any, channel: grpc.Channel, object_id: str) -> None:
    stub = grasp_planner_pb2_grpc.GraspPlannerStub(channel)
    req = json_format.ParseDict(
        {"objectId": object_id, "gripperPose": POSE, "k": 2},
        grasp_planner_pb2.NearestGraspsRequest(),
    )
    stub.NearestGrasps(req)
    answers = list(stub.StreamNearestGrasps(iter([req] * 3)))
    with pytest.raises(grpc.RpcError):
        stub.NearestGrasps(grasp_planner_pb2.NearestGraspsRequest())
    text = client.get("/metrics").text
    assert len(answers) == 3
    assert (
        'sqgrasp_grpc_requests_total{code="OK",method="/superq.v1.GraspPlanner/NearestGrasps"}'
        in text
    )
    assert (
        'sqgrasp_grpc_requests_total{code="INVALID_ARGUMENT",method="/superq.v1.GraspPlanner/NearestGrasps"}'
        in text
    )
    streamed = [
        ln
        for ln in text.splitlines()
        if ln.startswith(
            'sqgrasp_grpc_stream_messages_total{method="/superq.v1.GraspPlanner/StreamNearestGrasps"}'
        )
    ]
    assert streamed and float(streamed[0].split()[-1]) >= 3


def test_unknown_route_and_method_use_the_error_body(client: Any) -> None:
    _error(client.get("/v1/nothing"), 404, "NOT_FOUND")
    _error(client.delete("/v1/meshes/x"), 405, "UNIMPLEMENTED")


# --- meshes -----------------------------------------------------------------------------------
def test_upload_mesh_multipart(client: Any, chair_ply: bytes) -> None:
    r = client.post("/v1/meshes", files={"file": ("chair.ply", chair_ply)}, data={"scale": "1"})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["meshId"].startswith("mesh:sha256:")
    # counts are 32-bit, so JSON numbers (not the strings proto3 JSON makes of 64-bit ints)
    assert body["stats"]["faces"] == 72 and body["stats"]["components"] == 6
    assert body["artifact"]["kind"] == "mesh" and isinstance(body["artifact"]["sizeBytes"], int)
    # no scale: 1; explicit format overrides the file name
    r2 = client.post("/v1/meshes", files={"file": ("blob.bin", chair_ply)}, data={"format": "ply"})
    assert r2.status_code == 201 and r2.json()["meshId"] == body["meshId"]
    got = client.get(f"/v1/meshes/{body['meshId']}")
    assert got.status_code == 200 and got.json() == body


@pytest.mark.parametrize(
    ("files", "data", "fragment"),
    [
        ({"file": ("notes.txt", b"hello")}, {"scale": "1"}, "txt"),
        ({"file": ("chair.obj", b"this is not an obj")}, {"scale": "1"}, ""),
        ({"file": ("chair.ply", b"ply")}, {"scale": "abc"}, "scale"),
        ({"file": ("chair.ply", b"ply")}, {"scale": "-1"}, "scale"),
        ({"file": ("chair.ply", b"ply")}, {"scale": "nan"}, "scale"),
        ({"file": ("chair.ply", b"ply")}, {"scale": "1", "colour": "red"}, "colour"),
        ({"file": ("noext", b"ply")}, {}, "format"),
        ({}, {"scale": "1"}, "file"),
    ],
)
def test_upload_mesh_rejects(
    client: Any, stored: Any, files: dict[str, Any], data: dict[str, str], fragment: str
) -> None:
    before = stored()
    msg = _error(client.post("/v1/meshes", files=files or None, data=data), 400, "INVALID_ARGUMENT")
    assert fragment in msg
    assert stored() == before


def test_get_mesh_errors(client: Any) -> None:
    _error(client.get("/v1/meshes/mesh:sha256:" + "0" * 64), 404, "NOT_FOUND")
    assert "mesh_id: String should match pattern" in _error(
        client.get("/v1/meshes/grasps:sha256:" + "0" * 64), 400, "INVALID_ARGUMENT"
    )
    _error(client.get("/v1/meshes/0/superquadrics"), 400, "INVALID_ARGUMENT")
    _error(client.get("/v1/jobs/deploy-" + "0" * 32), 400, "INVALID_ARGUMENT")


def test_decompose_and_get_superquadrics(resolution: int, client: Any, object_id: str) -> None:
    r = client.post(f"/v1/meshes/{object_id}/superquadrics", json={"resolution": resolution})
    assert r.status_code == 200, r.text
    sqs = r.json()["superquadrics"]
    assert sqs["meshId"] == object_id and len(sqs["superquadrics"]) >= 1
    cov = sqs["coverage"]  # new with issue 13: how much of the mesh the SQs cover
    assert 0.9 < cov["surface"] <= 1.0 and 0.9 < cov["volume"] <= 1.0 and cov["toleranceM"] > 0
    sq = sqs["superquadrics"][0]
    assert set(sq) == {"epsilon1", "epsilon2", "scale", "pose"}
    q = sq["pose"]["orientation"]
    assert math.isclose(sum(v * v for v in q.values()), 1.0, abs_tol=1e-9)
    got = client.get(f"/v1/meshes/{object_id}/superquadrics", params={"resolution": resolution})
    assert got.status_code == 200 and got.json() == sqs
    _error(
        client.get(f"/v1/meshes/{object_id}/superquadrics", params={"resolution": 77}),
        404,
        "NOT_FOUND",
    )


@pytest.mark.parametrize("value", ["abc", "64.5", "-1", "513", "true"])
def test_get_superquadrics_rejects_bad_resolution(client: Any, object_id: str, value: str) -> None:
    msg = _error(
        client.get(f"/v1/meshes/{object_id}/superquadrics", params={"resolution": value}),
        400,
        "INVALID_ARGUMENT",
    )
    assert "resolution" in msg


def test_decompose_as_job_is_202_and_pollable(resolution: int, client: Any, object_id: str) -> None:
    import time

    r = client.post(
        f"/v1/meshes/{object_id}/superquadrics", json={"resolution": resolution + 2, "asJob": True}
    )
    assert r.status_code == 202, r.text
    job = r.json()["job"]
    assert job["kind"] == "decompose" and job["state"] in ("QUEUED", "RUNNING", "SUCCEEDED")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job['id']}").json()
        if job["state"] in ("SUCCEEDED", "FAILED"):
            break
        time.sleep(0.2)
    assert (
        job["state"] == "SUCCEEDED"
        and job["progress"] == 1.0
        and job["result"]["kind"] == "superquadrics"
    )
    _error(client.get("/v1/jobs/plan-" + "0" * 32), 404, "NOT_FOUND")


@pytest.mark.parametrize(
    "body",
    [
        {"resolution": "32"},
        {"resolution": 32.5},
        {"resolution": -1},
        {"asJob": "yes"},
        {"resolutions": 32},
        {"resolution": True},
    ],
)
def test_decompose_strict_body(client: Any, object_id: str, body: dict[str, Any]) -> None:
    _error(client.post(f"/v1/meshes/{object_id}/superquadrics", json=body), 400, "INVALID_ARGUMENT")


def test_decompose_rejects_non_json(client: Any, object_id: str) -> None:
    r = client.post(
        f"/v1/meshes/{object_id}/superquadrics",
        content=b"{oops",
        headers={"content-type": "application/json"},
    )
    _error(r, 400, "INVALID_ARGUMENT")


# --- grasps -----------------------------------------------------------------------------------
def test_plan_grasps(client: Any, object_id: str) -> None:
    r = client.post(f"/v1/objects/{object_id}/grasps", json={})
    assert r.status_code == 200, r.text
    s = r.json()["summary"]
    assert s["objectId"] == object_id and 0 < s["valid"] <= s["candidates"]
    assert s["valid"] + sum(s["rejected"].values()) == s["candidates"]
    assert r.json()["candidates"] == []
    both = client.post(
        f"/v1/objects/{object_id}/grasps",
        json={"gripper": {"preset": "spot"}, "include_candidates": True},
    ).json()
    assert both["summary"] == s and len(both["candidates"]) == s["candidates"]
    # no body at all: the defaults
    assert client.post(f"/v1/objects/{object_id}/grasps").json()["summary"] == s


@pytest.mark.parametrize(
    ("body", "status", "code"),
    [
        ({"gripper": {"preset": "octopus"}}, 400, "INVALID_ARGUMENT"),
        ({"gripper": {"opening": "wide"}}, 400, "INVALID_ARGUMENT"),
        ({"gripper": "spot"}, 400, "INVALID_ARGUMENT"),
        ({"objectId": "mesh:x"}, 400, "INVALID_ARGUMENT"),
    ],  # the id comes from the path only
)
def test_plan_grasps_rejects(
    client: Any, object_id: str, body: dict[str, Any], status: int, code: str
) -> None:
    _error(client.post(f"/v1/objects/{object_id}/grasps", json=body), status, code)
    _error(
        client.post("/v1/objects/mesh:sha256:" + "5" * 64 + "/grasps", json={}), 404, "NOT_FOUND"
    )


def test_nearest_grasps_camel_and_snake(client: Any, object_id: str) -> None:
    camel = client.post(
        f"/v1/objects/{object_id}/grasps:nearest", json={"gripperPose": POSE, "k": 5, "seq": 7}
    )
    snake = client.post(
        f"/v1/objects/{object_id}/grasps:nearest", json={"gripper_pose": POSE, "k": 5, "seq": 7}
    )
    assert camel.status_code == snake.status_code == 200, camel.text
    a, b = camel.json(), snake.json()
    assert a["seq"] == 7 and 1 <= len(a["grasps"]) <= 5 and "pose" in a["grasps"][0]
    a.pop("serverSeconds"), b.pop("serverSeconds")
    assert a == b


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ({"k": 5}, "gripper_pose: Field required"),
        ({"gripperPose": {**POSE, "orientation": {"w": 0}}}, "gripper_pose.orientation"),
        (
            {"gripperPose": {"position": {"x": "0.8"}, "orientation": {"w": 1}}},
            "gripper_pose.position.x",
        ),
        ({"gripperPose": POSE, "k": 5.5}, "k"),
        ({"gripperPose": POSE, "k": 101}, "k: Input should be less than or equal to 100"),
        ({"gripperPose": POSE, "kk": 5}, "kk"),
        ({"gripperPose": POSE, "seq": -3}, "seq"),
        ({"gripperPose": POSE, "rotationWeight": -1}, "rotation_weight"),
        ({"gripperPose": POSE, "ranking": "RANKING_WRIST"}, "ranking"),
    ],
)
def test_nearest_grasps_rejects(
    client: Any, object_id: str, body: dict[str, Any], fragment: str
) -> None:
    msg = _error(
        client.post(f"/v1/objects/{object_id}/grasps:nearest", json=body), 400, "INVALID_ARGUMENT"
    )
    assert fragment in msg


def test_nearest_grasps_arm_ranking(client: Any, object_id: str) -> None:
    body = {"gripperPose": POSE, "k": 3, "ranking": "RANKING_ARM_MOTION", "rotationWeight": 0.4}
    r = client.post(f"/v1/objects/{object_id}/grasps:nearest", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["ranking"] == "RANKING_ARM_MOTION" and out["rotationWeight"] == 0.4
    for g in out["grasps"]:
        assert g["score"] == pytest.approx(g["translationDistance"] + 0.4 * g["wristRotation"])
        assert g["rotationDistance"] <= g["wristRotation"] + 1e-9


def test_nearest_grasps_unknown_object(client: Any) -> None:
    _error(
        client.post(
            "/v1/objects/mesh:sha256:" + "6" * 64 + "/grasps:nearest", json={"gripperPose": POSE}
        ),
        404,
        "NOT_FOUND",
    )


def test_rest_and_grpc_answer_the_same_json(
    client: Any, channel: grpc.Channel, object_id: str
) -> None:
    """Parity: REST JSON of a nearest-grasps answer == MessageToDict of the gRPC answer."""
    body = {
        "gripperPose": POSE,
        "worldFromObject": {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": {"w": 1.0}},
        "k": 4,
        "seq": 11,
    }
    rest = client.post(f"/v1/objects/{object_id}/grasps:nearest", json=body).json()
    req = json_format.ParseDict(
        {**body, "objectId": object_id}, grasp_planner_pb2.NearestGraspsRequest()
    )
    answer = grasp_planner_pb2_grpc.GraspPlannerStub(channel).NearestGrasps(req)
    expected = json_format.MessageToDict(answer, always_print_fields_with_no_presence=True)
    rest.pop("serverSeconds"), expected.pop("serverSeconds")
    assert rest == expected
    # ... and the JSON parses back into the same message
    back = json_format.ParseDict(rest, grasp_planner_pb2.NearestGraspsResponse())
    answer.server_seconds = 0.0
    assert back == answer


# --- models and jobs ----------------------------------------------------------------------------
def _model_body(views: Any) -> dict[str, Any]:
    images = []
    for i, (data, pose) in enumerate(zip(views.pngs, views.world_from_camera, strict=True)):
        wire = json_format.MessageToDict(convert.fill_pose(common_pb2.Pose(), pose))
        images.append(
            {
                "imageName": f"view{i}.png",
                "data": base64.b64encode(data).decode(),
                "worldFromCamera": wire,
                "hasPose": True,
            }
        )
    return {
        "options": {
            "name": "box",
            "metresPerUnit": 1.0,
            "seed": "1",
            "iterations": views.iterations,
            "fieldResolution": views.field_resolution,
            "intrinsics": views.intrinsics,
        },
        "images": images,
    }


def test_build_model_is_a_pollable_job_that_makes_a_mesh(client: Any, model_views: Any) -> None:
    import time

    r = client.post("/v1/models", json=_model_body(model_views))
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["kind"] == "build_model" and job["id"]
    deadline = time.monotonic() + 120
    while job["state"] not in ("SUCCEEDED", "FAILED") and time.monotonic() < deadline:
        time.sleep(0.1)
        job = client.get(f"/v1/jobs/{job['id']}").json()
    assert job["state"] == "SUCCEEDED" and job["progress"] == 1.0, job
    assert job["result"]["kind"] == "mesh"
    mesh = client.get(f"/v1/meshes/{job['result']['id']}")
    assert mesh.status_code == 200 and mesh.json()["stats"]["faces"] > 0


def test_build_model_rejects(client: Any, model_views: Any, stored: Any) -> None:
    body = _model_body(model_views)
    before = stored()
    _error(client.post("/v1/models", json={"images": body["images"]}), 400, "INVALID_ARGUMENT")
    _error(
        client.post("/v1/models", json={**body, "images": [{"imageName": "a", "data": "***"}]}),
        400,
        "INVALID_ARGUMENT",
    )
    not_png = [
        {**im, "data": base64.b64encode(b"\x89PNG not really").decode()} for im in body["images"]
    ]
    assert "not a PNG" in _error(
        client.post("/v1/models", json={**body, "images": not_png}), 400, "INVALID_ARGUMENT"
    )
    assert "images: List should have at least 3 items" in _error(
        client.post("/v1/models", json={**body, "images": body["images"][:2]}),
        400,
        "INVALID_ARGUMENT",
    )
    assert stored() == before  # nothing half-stored


def test_one_service_app_serves_only_its_routes(engine: Any) -> None:
    from fastapi.testclient import TestClient

    with TestClient(create_app(engine, services=("grasp",))) as c:
        paths = set(c.get("/openapi.json").json()["paths"])
    assert "/v1/objects/{object_id}/grasps:nearest" in paths and "/v1/jobs/{job_id}" in paths
    assert "/v1/meshes" not in paths and "/v1/models" not in paths


def test_upload_takes_the_objects_frame_and_refuses_a_bad_one(
    client: Any, chair_ply: bytes
) -> None:
    """up_axis and object_from_mesh (a JSON Pose) turn the mesh into the object frame; a bad
    axis, bad JSON or a quaternion with a component beyond 1 is a 400 naming the field, and
    stores nothing."""
    import trimesh

    plain = client.post("/v1/meshes", files={"file": ("c.ply", chair_ply)}).json()
    turned = client.post(
        "/v1/meshes",
        files={"file": ("c.ply", chair_ply)},
        data={
            "up_axis": "y",
            "object_from_mesh": '{"position": {"z": 0.5}, "orientation": {"w": 1}}',
        },
    )
    assert turned.status_code == 201, turned.text
    t, p = turned.json()["stats"], plain["stats"]
    mesh = trimesh.load(io.BytesIO(chair_ply), file_type="ply")
    lo, hi = mesh.bounds
    # y up: the file's y span is the object's z span (shifted by 0.5 m), file z becomes -y
    assert t["boundsMax"]["z"] - 0.5 == pytest.approx(hi[1], abs=1e-6)
    assert t["boundsMin"]["y"] == pytest.approx(-hi[2], abs=1e-6)
    assert turned.json()["meshId"] != plain["meshId"] and t["faces"] == p["faces"]
    for data, field in (
        ({"up_axis": "w"}, "up_axis"),
        ({"object_from_mesh": "{"}, "object_from_mesh"),
        (
            {"object_from_mesh": '{"orientation": {"x": 0, "y": 0, "z": 0.5, "w": 2}}'},
            "object_from_mesh",
        ),
    ):
        bad = client.post("/v1/meshes", files={"file": ("c.ply", chair_ply)}, data=data)
        assert bad.status_code == 400 and field in bad.json()["error"]["message"], bad.text


def test_docs_and_redoc_are_served_from_packaged_assets(client: Any) -> None:
    for page, asset in (("/docs", "swagger-ui-bundle.js"), ("/redoc", "redoc.standalone.js")):
        html = client.get(page)
        assert html.status_code == 200 and f"/docs-assets/{asset}" in html.text
        assert "cdn" not in html.text.lower() and "fonts.googleapis" not in html.text
        js = client.get(f"/docs-assets/{asset}")
        assert js.status_code == 200 and len(js.content) > 500_000


def test_every_pose_field_says_its_frame_units_and_quaternion_order(client: Any) -> None:
    """Each property holding a Pose has a description (from the proto comments) naming its
    frames (a_from_b) or convention and its units; Pose itself says metres and (w, x, y, z)."""
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    pose_fields = []
    for name, schema in schemas.items():
        for prop, spec in schema.get("properties", {}).items():
            refs = [spec.get("$ref", "")] + [a.get("$ref", "") for a in spec.get("anyOf", [])]
            if any(r.rsplit("/", 1)[-1] in ("Pose", "PoseIn") for r in refs):
                pose_fields.append((name, prop, spec.get("description", "")))
    names = {p for _, p, _ in pose_fields}
    assert {"pose", "gripperPose", "worldFromObject", "worldFromCamera"} <= names, pose_fields
    for name, prop, text in pose_fields:
        assert ("metres" in text or "units" in text) and "w" in text, (name, prop, text)
        assert "_from_" in text or "camera convention" in text, (name, prop, text)
    for pose in ("Pose", "PoseIn"):
        props = schemas[pose]["properties"]
        assert "metres" in props["position"]["description"]
        assert "(w, x, y, z)" in props["orientation"]["description"]
    assert "radians" in client.get("/openapi.json").json()["info"]["description"]
