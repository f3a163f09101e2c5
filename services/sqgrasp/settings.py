"""Service settings: one pydantic-settings class, environment prefix ``SQ_``.

Built in entry points and app factories (``Settings()`` or ``load_settings(...)``), never as
an import-time singleton, so tests inject their own values.
"""

from __future__ import annotations

import logging
from typing import Annotated

from pydantic import Field, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

# Values people paste from examples and forget to replace; rejected so a misconfigured
# deployment fails at start-up instead of at the first request.
_PLACEHOLDERS = frozenset({"changeme", "change-me", "todo", "xxx", "replace-me", "example"})


def _reject_placeholder(value: str | None, name: str) -> str | None:
    if value is None:
        return None
    v = value.strip()
    if not v:
        raise ValueError(f"{name} must not be empty")
    if v.lower() in _PLACEHOLDERS or (v.startswith("<") and v.endswith(">")):
        raise ValueError(f"{name} looks like a placeholder: {value!r}")
    return v


Port = Annotated[int, Field(ge=0, le=65535)]


class Settings(BaseSettings):
    """Configuration of every sqgrasp process (services, workers, CLI).

    Each field reads ``SQ_<FIELD>`` from the environment, e.g. ``SQ_STORE=redis://redis:6379/0``.
    """

    model_config = SettingsConfigDict(env_prefix="SQ_", extra="forbid", frozen=True)

    store: str = Field(".sqgrasp/store", description="artifact store: a directory or redis://host:port/db")
    redis_url: str | None = Field(None, description="Redis for jobs; None = embedded in-process jobs")
    host: str = "127.0.0.1"
    http_port: Port = 8080
    grpc_port: Port = 50051
    log_level: str = "INFO"
    max_artifact_bytes: int = Field(512 * 1024 * 1024, gt=0, le=512 * 1024 * 1024)
    artifact_ttl_s: int | None = Field(None, gt=0, description="Redis store only; None = keep forever")
    # Meshes with more faces are decomposed as jobs by the API layer (a 100k-face mesh at the
    # default resolution takes ~10 s on 2 cores; beyond that a request would time out).
    inline_face_limit: int = Field(200_000, ge=0)
    nearest_cache_size: int = Field(32, ge=1, description="NearestGraspIndex objects kept in memory")
    job_timeout_s: int = Field(3600, gt=0)
    # Upstream addresses when a service runs alone (None when all run in one process).
    decomposer_addr: str | None = None
    grasp_planner_addr: str | None = None
    model_builder_addr: str | None = None

    @field_validator("store", "redis_url", "decomposer_addr", "grasp_planner_addr", "model_builder_addr")
    @classmethod
    def _no_placeholders(cls, v: str | None, info: ValidationInfo) -> str | None:
        return _reject_placeholder(v, str(info.field_name))

    @field_validator("redis_url")
    @classmethod
    def _redis_scheme(cls, v: str | None) -> str | None:
        if v is not None and not v.startswith(("redis://", "rediss://", "unix://")):
            raise ValueError(f"redis_url must start with redis://, rediss:// or unix://, got {v!r}")
        return v

    @field_validator("log_level")
    @classmethod
    def _level(cls, v: str) -> str:
        level = v.upper()
        if not isinstance(logging.getLevelName(level), int):
            raise ValueError(f"log_level must be a logging level name, got {v!r}")
        return level


def load_settings(**overrides: object) -> Settings:
    """Settings from the environment with explicit overrides (None values are ignored).

    Entry points pass their command-line options here so flags win over ``SQ_*`` variables.
    """
    return Settings(**{k: v for k, v in overrides.items() if v is not None})
