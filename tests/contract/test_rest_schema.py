"""Schemathesis against the app's own OpenAPI: every route, generated inputs (valid and
invalid), answers as the schema says -- no 5xx, documented status codes, bodies that match
the response models, and invalid input rejected with a 4xx.

Not checked: that every schema-valid request is accepted. A JSON schema cannot say "a unit
quaternion", "a parseable OBJ" or "PNG bytes of the size the intrinsics give"; those
semantic rejections (422 naming the field) have explicit cases in test_rest.py.

Driven through hypothesis directly (``operation.as_strategy()``): schemathesis' pytest
plugin (``from_fixture``) does not run under pytest 9.
"""

from __future__ import annotations

from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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


@pytest.fixture(scope="session")
def rest_schema(app: Any) -> Any:
    return schemathesis.openapi.from_asgi("/openapi.json", app)


def test_the_route_list_is_the_whole_schema(rest_schema: Any) -> None:
    listed = {
        (p, m.upper()) for p, methods in rest_schema.raw_schema["paths"].items() for m in methods
    }
    assert listed == set(ROUTES)


@pytest.mark.parametrize(("path", "method"), ROUTES)
def test_every_route_conforms_to_its_openapi(rest_schema: Any, path: str, method: str) -> None:
    strategy = rest_schema[path][method].as_strategy()

    @given(data=st.data())
    @settings(
        max_examples=15,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def check(data: st.DataObject) -> None:
        case = data.draw(strategy)
        case.call_and_validate(excluded_checks=[schemathesis.checks.positive_data_acceptance])

    check()
