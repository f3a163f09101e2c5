"""The viewer: its routes on the real REST app, the display decimation, and the page's
geometry helpers run by node against the Python geometry."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient
from scipy.spatial.transform import Rotation

from sqgrasp.api.rest import create_app
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.core.transforms import matrix_from_pq
from sqgrasp.settings import Settings
from sqgrasp.viewer import routes
from sqgrasp.viewer.routes import PAGE_SCRIPTS, STATIC, VENDOR_FILES
from sqgrasp.viewer.scene import display_mesh

TOKEN = "viewer-test-token-0123456789"
ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    from sqgrasp.engine import create_engine

    e = create_engine(Settings(store=str(tmp_path_factory.mktemp("viewer-store"))))
    yield e
    e.close()


@pytest.fixture(scope="module")
def chair_id(engine) -> str:
    return engine.upload_mesh(mesh_to_bytes(box_chair(), "ply"), "ply").mesh_id


def test_page_scripts_and_three_js_are_served_from_this_origin(engine) -> None:
    assert not routes.missing_assets(STATIC), f"three.js is not installed: {routes.SETUP_HINT}"
    client = TestClient(create_app(engine))
    page = client.get("/viewer")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert (
        '<canvas id="view">' in page.text
        and '<script type="module" src="/viewer/viewer.js"' in page.text
    )
    imports = json.loads(
        re.search(r'<script type="importmap">(.*?)</script>', page.text, re.S).group(1)
    )
    assert imports["imports"] == {
        "three": "/viewer/vendor/three.module.js",
        "three/addons/": "/viewer/vendor/",
    }  # fmt: skip
    for name, marker in [
        ("viewer.js", "new THREE.WebGLRenderer"),
        ("geometry.mjs", "superquadricTriangles"),
    ]:
        script = client.get(f"/viewer/{name}")
        assert script.status_code == 200 and "javascript" in script.headers["content-type"], name
        assert marker in script.text
    # three.js: the files npm installed from the lock, as the manifest lists them
    manifest = client.get("/viewer/vendor/manifest.json").json()
    lock = json.loads((ROOT / "package-lock.json").read_text())
    assert manifest["version"] == lock["packages"]["node_modules/three"]["version"]
    assert set(manifest["files"]) == set(VENDOR_FILES)
    for name, sha in manifest["files"].items():
        got = client.get(f"/viewer/vendor/{name}")
        assert got.status_code == 200 and hashlib.sha256(got.content).hexdigest() == sha, name
        if name.endswith(".js"):
            assert "javascript" in got.headers["content-type"]
    three = client.get("/viewer/vendor/three.core.js").text
    assert f"const REVISION = '{manifest['version'].split('.')[1]}'" in three
    for path in ["/viewer/other.js", "/viewer/vendor/three.cjs", "/viewer/vendor/..%2Froutes.py"]:
        missing = client.get(path)
        assert missing.status_code == 404 and missing.json()["error"]["code"] == "NOT_FOUND", path


def test_without_three_js_the_page_says_how_to_install_it(engine, tmp_path, monkeypatch) -> None:
    """A checkout where set-up did not run npm: /viewer answers 503 with the command to run,
    the vendor files 404 with it; the API itself works."""
    for name in ("viewer.html", *PAGE_SCRIPTS):
        shutil.copy(STATIC / name, tmp_path / name)
    monkeypatch.setattr(routes, "STATIC", tmp_path)
    assert routes.missing_assets(tmp_path) == [*VENDOR_FILES, "manifest.json"]
    client = TestClient(create_app(engine))
    page = client.get("/viewer")
    assert page.status_code == 503 and page.headers["content-type"].startswith("text/html")
    assert "three.js files are not installed" in page.text
    assert "scripts/bootstrap.sh" in page.text and "npm ci" in page.text
    assert "three.module.js" in page.text and str(tmp_path / "vendor") in page.text
    vendor = client.get("/viewer/vendor/three.module.js")
    assert vendor.status_code == 404 and "scripts/bootstrap.sh" in vendor.json()["error"]["message"]
    assert client.get("/viewer/viewer.js").status_code == 200
    assert client.get("/healthz").status_code == 200
    # installed (here: copied from the real package) -> the page is back, no restart
    shutil.copytree(STATIC / "vendor", tmp_path / "vendor")
    assert routes.missing_assets(tmp_path) == []
    assert client.get("/viewer").status_code == 200


def test_geometry_route_returns_an_indexed_mesh(engine, chair_id) -> None:
    client = TestClient(create_app(engine))
    g = client.get(f"/viewer/meshes/{chair_id}/geometry").json()
    mesh = engine.load_mesh(chair_id)
    v, f = np.asarray(g["vertices"]).reshape(-1, 3), np.asarray(g["faces"]).reshape(-1, 3)
    assert not g["decimated"] and len(f) == len(mesh.faces) == g["faces_in_mesh"]
    assert f.min() >= 0 and f.max() < len(v)
    np.testing.assert_allclose(v, mesh.vertices, atol=1e-6)
    assert (
        client.get(f"/viewer/meshes/{chair_id}/geometry", params={"max_faces": 10}).status_code
        == 400
    )
    missing = client.get("/viewer/meshes/mesh:sha256:" + "1" * 64 + "/geometry")
    assert missing.status_code == 404 and missing.json()["error"]["code"] == "NOT_FOUND"


def test_the_calls_the_page_makes_answer_in_the_shapes_it_reads(engine, chair_id) -> None:
    """viewer.js load(): decompose, then plan with candidates; the fields it reads exist."""
    client = TestClient(create_app(engine))
    dec = client.post(f"/v1/meshes/{chair_id}/superquadrics", json={})
    assert dec.status_code == 200
    sqs = dec.json()["superquadrics"]["superquadrics"]
    assert len(sqs) >= 1 and {"epsilon1", "epsilon2", "scale", "pose"} <= set(sqs[0])
    plan = client.post(f"/v1/objects/{chair_id}/grasps", json={"includeCandidates": True})
    assert plan.status_code == 200
    body = plan.json()
    assert (
        body["summary"]["candidates"] == len(body["candidates"]) and body["summary"]["valid"] >= 1
    )
    assert sum(bool(c.get("valid")) for c in body["candidates"]) == body["summary"]["valid"]
    assert all("orientation" in c["pose"] for c in body["candidates"])


def test_with_a_token_the_page_is_open_and_the_data_is_not(engine, chair_id) -> None:
    client = TestClient(create_app(engine, token=TOKEN))
    assert client.get("/viewer").status_code == 200
    assert client.get(f"/viewer/meshes/{chair_id}/geometry").status_code == 401
    ok = client.get(
        f"/viewer/meshes/{chair_id}/geometry", headers={"authorization": f"Bearer {TOKEN}"}
    )
    assert ok.status_code == 200


def test_display_decimation_keeps_the_shape_under_the_face_budget() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)  # 20,480 faces
    v, f, decimated = display_mesh(sphere, 2000)
    assert decimated and 100 <= len(f) <= 2000
    assert f.min() >= 0 and f.max() < len(v)
    r = np.linalg.norm(v, axis=1)
    assert np.all(np.abs(r - 0.3) <= 0.03)  # cluster means sit just inside a convex surface
    v2, f2, d2 = display_mesh(sphere, 50_000)
    assert not d2 and len(f2) == len(sphere.faces)
    with pytest.raises(InvalidInput, match="max_faces"):
        display_mesh(sphere, 5)


def test_the_pages_geometry_helpers_agree_with_the_python_geometry(tmp_path: Path) -> None:
    node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        pytest.fail(
            "node is not installed (Debian: apt-get install nodejs); `make test` installs it"
        )
    # the page's module parses (node --check reads an ES module from stdin with input-type)
    subprocess.run(
        [node, "--input-type=module", "--check"],
        input=(STATIC / "viewer.js").read_text(),
        text=True,
        check=True,
    )
    script = STATIC / "geometry.mjs"
    quats = Rotation.random(5, random_state=1).as_quat(scalar_first=True)
    sqs = [
        Superquadric((0.3, 1.2), (0.2, 0.1, 0.05), matrix_from_pq([0.1, -0.2, 0.3], quats[0])),
        Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), np.eye(4)),
    ]
    wire = [
        {
            "epsilon1": s.epsilon[0],
            "epsilon2": s.epsilon[1],
            "scale": dict(zip("xyz", s.scale, strict=True)),
            "pose": {
                "position": dict(zip("xyz", s.position, strict=True)),
                "orientation": dict(zip("wxyz", s.to_dict()["orientation"], strict=True)),
            },
        }
        for s in sqs
    ]
    grasp_q = quats[1]
    grasp = {
        "position": {"x": 0.5},
        "orientation": dict(zip("wxyz", grasp_q, strict=True)),
    }  # y, z omitted (proto3)
    payload = {
        "quaternions": [dict(zip("wxyz", q, strict=True)) for q in quats],
        "superquadrics": wire,
        "grasp": grasp,
    }
    run = subprocess.run(
        [node, str(Path(__file__).with_name("viewer_check.js")), str(script)],
        input=json.dumps(payload),
        capture_output=True,
        text=True,
        check=True,
    )
    out = json.loads(run.stdout)
    for q, m in zip(quats, out["rotations"], strict=True):
        np.testing.assert_allclose(
            np.reshape(m, (3, 3)), Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=1e-12
        )
    for sq, tri in zip(sqs, out["sqTriangles"], strict=True):
        pts = np.reshape(tri, (-1, 3))
        assert len(pts) == 8 * 12 * 6
        np.testing.assert_allclose(
            sq.inside_outside(pts), 1.0, atol=1e-4
        )  # on the surface (float32)
    seg = np.reshape(out["gripper"], (-1, 2, 3))
    rot = Rotation.from_quat(grasp_q, scalar_first=True).as_matrix()
    tip = np.array([0.5, 0.0, 0.0]) + rot @ [
        0.09,
        0.0,
        0.045,
    ]  # a fingertip: L along +x at z = +W/2
    assert np.min(np.linalg.norm(seg.reshape(-1, 3) - tip, axis=1)) <= 1e-6
    assert out["gripperVertices"] * 3 == len(out["gripper"])  # picking's vertex -> grasp map
    np.testing.assert_allclose(out["meshTriangles"][9:], [0, 0, 0, 0, 1, 0, 0, 0, 1])
    assert out["bounds"] == {"lo": [-1, 2, 0], "hi": [1, 5, 3]}
    # framing: the centre, the bounding sphere (radius sqrt(3)) in ~90% of the field
    frame = out["frame"]
    np.testing.assert_allclose(frame["target"], [0, 0, 1])
    assert frame["radius"] == pytest.approx(np.sqrt(3))
    assert np.arcsin(frame["radius"] / frame["dist"]) == pytest.approx(np.arcsin(0.9 * np.sin(0.4)))
    np.testing.assert_allclose(out["eye"], [1, 4, 3], atol=1e-12)  # yaw 90 deg: along +y
    np.testing.assert_allclose(out["nice"], [0.1, 0.2, 0.05, 1.0, 5])
    edges = np.reshape(out["box"], (-1, 2, 3))
    assert len(edges) == 12
    np.testing.assert_allclose(np.sort(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1)), [1] * 12)
    # the legend's colours are the layers' (viewer.html swatches, 8-bit)
    html = (STATIC / "viewer.html").read_text()
    for layer, box in [("valid", "show-valid"), ("invalid", "show-invalid"), ("sqs", "show-sqs")]:
        swatch = re.search(rf'id="{box}".*?background:#([0-9a-f]{{6}})', html).group(1)
        assert [int(swatch[i : i + 2], 16) for i in (0, 2, 4)] == out["colors"][layer]["rgb"]
