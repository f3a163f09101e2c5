"""docker-compose.yml against the Compose Specification (the JSON schema that the
check-jsonschema package ships as ``vendor.compose-spec``), plus the project's own rules."""

from __future__ import annotations

import copy
import json
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
SQ_SERVICES = ("decomposition", "grasp", "model", "worker")


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


@pytest.fixture(scope="module")
def validator() -> jsonschema.protocols.Validator:
    text = (
        resources.files("check_jsonschema.builtin_schemas.vendor")
        .joinpath("compose-spec.json")
        .read_text()
    )
    schema = json.loads(text)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def test_compose_file_follows_the_spec(
    compose: dict[str, Any], validator: jsonschema.protocols.Validator
) -> None:
    errors = sorted(validator.iter_errors(compose), key=lambda e: list(e.path))
    assert not errors, "\n".join(f"{list(e.path)}: {e.message}" for e in errors)


def test_the_validator_rejects_a_broken_file(
    compose: dict[str, Any], validator: jsonschema.protocols.Validator
) -> None:
    # Guard against a schema that accepts anything: typical mistakes must be caught.
    bad = copy.deepcopy(compose)
    bad["services"]["grasp"]["depends_on"] = {"redis": {"condition": "when_ready"}}
    assert not validator.is_valid(bad)
    bad = copy.deepcopy(compose)
    bad["services"]["grasp"]["healthcheck"]["intervall"] = "5s"
    assert not validator.is_valid(bad)


def test_every_service_is_healthchecked_and_waits_for_redis(compose: dict[str, Any]) -> None:
    services = compose["services"]
    assert set(services) == {"redis", *SQ_SERVICES}
    for name, svc in services.items():
        assert svc.get("healthcheck", {}).get("test"), f"{name} has no healthcheck"
    for name in SQ_SERVICES:
        svc = services[name]
        assert svc["depends_on"]["redis"]["condition"] == "service_healthy", name
        env = svc["environment"]
        assert (
            env["SQ_STORE"] == "redis://redis:6379/0"
            and env["SQ_REDIS_URL"] == "redis://redis:6379/0"
        ), name
        assert svc["build"]["dockerfile"] == "deploy/Dockerfile"
        assert (ROOT / svc["build"]["context"] / svc["build"]["dockerfile"]).is_file()


def test_redis_keeps_its_data_across_a_restart(compose: dict[str, Any]) -> None:
    """The AOF on (a restart without it loses every artifact and job: docs/reliability.md),
    on a volume, and no eviction of artifacts under memory pressure."""
    redis = compose["services"]["redis"]
    command = redis["command"]
    assert command[command.index("--appendonly") + 1] == "yes"
    assert command[command.index("--maxmemory-policy") + 1] == "noeviction"
    assert any(v.endswith(":/data") for v in redis["volumes"])


def test_service_commands_and_ports_agree(compose: dict[str, Any]) -> None:
    services = compose["services"]
    for name in ("decomposition", "grasp", "model"):
        svc = services[name]
        assert svc["command"][:4] == ["sqgrasp", "serve", "--service", name]
        env = svc["environment"]
        published = {p.split(":")[1] for p in svc["ports"]}
        assert published == {env["SQ_HTTP_PORT"], env["SQ_GRPC_PORT"]}, name
        assert env["SQ_HTTP_PORT"] in " ".join(svc["healthcheck"]["test"]), name
    assert services["worker"]["command"] == ["sqgrasp", "worker"]


def test_dockerfile_is_multi_stage_pinned_and_non_root() -> None:
    text = (ROOT / "deploy" / "Dockerfile").read_text()
    lines = [
        ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")
    ]
    froms = [ln for ln in lines if ln.upper().startswith("FROM ")]
    assert len(froms) >= 2 and any(" AS builder" in f for f in froms)
    base = next(ln for ln in lines if ln.startswith("ARG PYTHON_IMAGE="))
    assert base.startswith("ARG PYTHON_IMAGE=python:3.11.") and base.endswith("-slim-bookworm"), (
        base
    )
    assert any("python -m sqgrasp.protogen" in ln for ln in lines)
    # the viewer's three.js is built in the image from the lock (never copied from a checkout)
    assert any(ln.startswith("RUN npm ci ") for ln in lines)
    assert any(ln.startswith("COPY --from=viewer-assets ") for ln in lines)
    users = [ln for ln in lines if ln.startswith("USER ")]
    assert users and users[-1] != "USER root"
