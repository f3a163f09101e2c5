"""Schemathesis against the app's own OpenAPI, with every check: every route, positive and
negative generated requests, answered as the schema says -- no 5xx, documented status codes
and headers, bodies that match the response models, every schema-valid request accepted
(``positive_data_acceptance``) and every schema-invalid one refused with a 4xx
(``negative_data_rejection``).

The OpenAPI states the real bounds (``api.schemas``, ``api.upload_form``); file contents and
the rules across fields are met by the generation of ``schema_fuzz`` (real meshes and
images). Bounded here (20 cases per route and mode, 404 in all); the >= 10,000-case run
is ``scripts/schemathesis_run.py`` (docs/reliability.md).

Driven through hypothesis directly (``operation.as_strategy()``): schemathesis' pytest
plugin (``from_fixture``) does not run under pytest 9.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import given, settings
from schema_fuzz import MEDIA_TYPES, Tally, image_files, mesh_files, register_all, run_operation
from schemathesis import GenerationMode

from sqgrasp.api.rest import create_app
from sqgrasp.core.mesh_io import load_mesh_bytes
from sqgrasp.engine import Engine
from sqgrasp.jobs.base import InProcessJobQueue
from sqgrasp.settings import Settings
from sqgrasp.store import open_store

ROUTES = [
    ("/v1/meshes", "POST"),
    ("/v1/meshes/{mesh_id}", "GET"),
    ("/v1/meshes/{mesh_id}/superquadrics", "POST"),
    ("/v1/meshes/{mesh_id}/superquadrics", "GET"),
    ("/v1/objects/{object_id}/grasps", "POST"),
    ("/v1/objects/{object_id}/grasps:nearest", "POST"),
    ("/v1/objects/{object_id}:locate", "POST"),
    ("/v1/models", "POST"),
    ("/v1/jobs/{job_id}", "GET"),
    ("/healthz", "GET"),
    ("/readyz", "GET"),
    ("/metrics", "GET"),
    ("/viewer", "GET"),
    ("/viewer/meshes/{mesh_id}/geometry", "GET"),
]
# Operations without parameters or a body: no request breaks their schema.
NO_NEGATIVE = {("/healthz", "GET"), ("/readyz", "GET"), ("/metrics", "GET"), ("/viewer", "GET")}
EXAMPLES = 20


@pytest.fixture(scope="module")
def fuzz_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The REST app over an engine of its own whose job queue has no worker: a positive
    model-building or job-sized request is answered 202 and its job stays queued (the jobs'
    own work is tested elsewhere; here it would be minutes of CPU per case)."""
    register_all()
    settings_ = Settings(store=str(tmp_path_factory.mktemp("schema-store")))
    store = open_store(settings_.store, settings_.max_artifact_bytes, settings_.artifact_ttl_s)
    engine = Engine(store, InProcessJobQueue(workers=0), settings_)
    try:
        yield schemathesis.openapi.from_asgi("/openapi.json", create_app(engine))
    finally:
        engine.close()


def test_the_route_list_is_the_whole_schema(fuzz_schema: Any) -> None:
    listed = {
        (p, m.upper()) for p, methods in fuzz_schema.raw_schema["paths"].items() for m in methods
    }
    assert listed == set(ROUTES)


def _component(schema: Any, name: str) -> dict[str, Any]:
    return dict(schema.raw_schema["components"]["schemas"][name])


def _branches(prop: dict[str, Any]) -> list[dict[str, Any]]:
    """The non-null alternatives of an optional property's schema."""
    alts = prop.get("anyOf", [prop])
    out: list[dict[str, Any]] = []
    for a in alts:
        if a.get("type") == "null":
            continue
        out.extend(a.get("anyOf", [a]))
    return out


def test_the_openapi_states_the_bounds_the_api_checks(fuzz_schema: Any) -> None:
    resolution = _component(fuzz_schema, "DecomposeParametersIn")["properties"]["resolution"]
    assert {"type": "integer", "const": 0} in _branches(resolution)
    assert any(b.get("minimum") == 8 and b.get("maximum") == 512 for b in _branches(resolution))
    width = _component(fuzz_schema, "GripperSpecIn")["properties"]["fingerWidth"]
    assert [(b["minimum"], b["maximum"]) for b in _branches(width)] == [(0, 0), (0.001, 2.0)]
    quat = _component(fuzz_schema, "QuaternionIn")
    assert len(quat["anyOf"]) == 4  # one component of |c| >= 0.499, whichever it is
    assert quat["properties"]["w"]["anyOf"][0]["maximum"] == 1.001
    assert _component(fuzz_schema, "PoseIn")["required"] == ["orientation"]
    position = _component(fuzz_schema, "Vector3In")["properties"]["x"]["anyOf"][0]
    assert (position["minimum"], position["maximum"]) == (-1e4, 1e4)
    images = _component(fuzz_schema, "BuildModelRequestIn")["properties"]["images"]
    assert (images["minItems"], images["maxItems"]) == (3, 400)
    upload = fuzz_schema.raw_schema["paths"]["/v1/meshes"]["post"]["requestBody"]["content"]
    form = upload["multipart/form-data"]
    assert form["encoding"]["file"]["contentType"] == ", ".join(MEDIA_TYPES)
    assert form["schema"]["properties"]["scale"]["maximum"] == 1e6


def test_every_route_documents_its_error_statuses(fuzz_schema: Any) -> None:
    for path, methods in fuzz_schema.raw_schema["paths"].items():
        for method, op in methods.items():
            codes = set(op["responses"])
            if path.startswith("/v1/"):
                assert {"400", "401", "403", "404", "413", "503"} <= codes, (path, method)
            if path in ("/v1/meshes/{mesh_id}/superquadrics", "/v1/objects/{object_id}/grasps"):
                if method == "post":
                    assert {"202", "429"} <= codes, path


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1e6])  # the schema's bounds, and millimetres
@pytest.mark.parametrize("fmt", sorted(set(MEDIA_TYPES.values())))
def test_the_mesh_strategies_make_meshes_the_intake_takes(fmt: str, scale: float) -> None:
    @given(data=mesh_files(fmt, scale=scale))
    @settings(max_examples=6, deadline=None, database=None, derandomize=True)
    def check(data: bytes) -> None:
        mesh = load_mesh_bytes(data, fmt, scale)
        assert len(mesh.faces) >= 4
        # within the intake's [1 mm, 50 m] with the strategy's margin (2 mm, 40 m)
        assert 2e-3 * 0.999 <= max(mesh.extents) <= 40.0 * 1.001

    check()


def test_the_image_strategy_makes_pngs_and_jpegs_of_the_size_asked() -> None:
    import io

    from PIL import Image

    @given(data=image_files((12, 9)))
    @settings(max_examples=8, deadline=None, database=None, derandomize=True)
    def check(data: bytes) -> None:
        with Image.open(io.BytesIO(data)) as im:
            assert im.format in ("PNG", "JPEG") and im.size == (12, 9)

    check()


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
@pytest.mark.parametrize(("path", "method"), ROUTES)
def test_every_route_passes_every_check(
    fuzz_schema: Any, path: str, method: str, mode: GenerationMode
) -> None:
    if mode is GenerationMode.NEGATIVE and (path, method) in NO_NEGATIVE:
        pytest.skip("no parameters and no body: no request breaks this operation's schema")
    tally = Tally()
    run_operation(fuzz_schema, path, method, mode, EXAMPLES, tally)
    assert not tally.unsatisfiable
    # hypothesis stops early only when it has run out (an operation without inputs: one case)
    assert tally.total >= (1 if (path, method) in NO_NEGATIVE else EXAMPLES // 2)
    assert tally.server_errors == 0, tally.statuses
    assert not tally.failures, "\n\n".join(tally.examples.values())
    if mode is GenerationMode.POSITIVE and path == "/v1/meshes":
        assert tally.statuses[201] >= EXAMPLES // 2, tally.statuses  # real meshes, stored
    if mode is GenerationMode.POSITIVE and path == "/v1/models":
        assert tally.statuses[202] >= EXAMPLES // 2, tally.statuses  # jobs queued
