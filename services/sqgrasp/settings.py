"""Service settings: one pydantic-settings class, environment prefix ``SQ_``.

Built in entry points and app factories (``Settings()`` or ``load_settings(...)``), never as
an import-time singleton, so tests inject their own values.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

from pydantic import Field, ValidationError, ValidationInfo, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from .core.constants import MAX_MESH_BYTES
from .core.errors import InvalidInput
from .store.base import HARD_MAX_ARTIFACT_BYTES

#: The largest request that may carry a mesh upload [bytes]: the largest mesh file the core
#: accepts (MAX_MESH_BYTES, 512 MiB) plus 1 MiB for the request's other fields or multipart
#: framing. gRPC's message limit and REST's upload body limit are both this, so the two refuse
#: the same files, with the core's message rather than the transport's.
UPLOAD_LIMIT_BYTES = MAX_MESH_BYTES + 1024 * 1024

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
        # Not echoed: the value may be (a placeholder for) a secret.
        raise ValueError(f"{name} looks like a placeholder (an example value left in place)")
    return v


def redact_url(url: str | None) -> str | None:
    """A URL with its password (``redis://user:secret@host``) replaced by ``***``: what logs
    and messages may show."""
    if not url or "@" not in url or "://" not in url:
        return url
    scheme, rest = url.split("://", 1)
    creds, host = rest.rsplit("@", 1)
    user = creds.split(":", 1)[0]
    return f"{scheme}://{user}:***@{host}" if ":" in creds else f"{scheme}://***@{host}"


Port = Annotated[int, Field(ge=0, le=65535)]


class Settings(BaseSettings):
    """Configuration of every sqgrasp process (services, workers, CLI).

    Each field reads ``SQ_<FIELD>`` from the environment, e.g. ``SQ_STORE=redis://redis:6379/0``.
    """

    # hide_input_in_errors: a validation error must not echo the token back into logs.
    model_config = SettingsConfigDict(
        env_prefix="SQ_", extra="forbid", frozen=True, hide_input_in_errors=True
    )

    store: str = Field(
        ".sqgrasp/store", description="artifact store: a directory or redis://host:port/db"
    )
    redis_url: str | None = Field(
        None, description="Redis for jobs; None = embedded in-process jobs"
    )
    host: str = "127.0.0.1"
    http_port: Port = 8080
    grpc_port: Port = 50051
    log_level: str = "INFO"
    max_artifact_bytes: int = Field(HARD_MAX_ARTIFACT_BYTES, gt=0, le=HARD_MAX_ARTIFACT_BYTES)
    artifact_ttl_s: int | None = Field(
        None, gt=0, description="Redis store only; None = keep forever"
    )
    # Meshes with more faces are decomposed as jobs by the API layer (a 100k-face mesh at the
    # default resolution takes ~10 s on 2 cores; beyond that a request would time out).
    inline_face_limit: int = Field(200_000, ge=0)
    # Above this SDF resolution a decomposition or plan is a job too (256 on chair6 took
    # 16 s and 0.7 GB inline); a client may have heavy_jobs_per_client such forced jobs
    # queued or running at once in this process (RESOURCE_EXHAUSTED / 429 beyond).
    inline_resolution_limit: int = Field(128, ge=8, le=512)
    heavy_jobs_per_client: int = Field(2, ge=1, le=100)
    nearest_cache_size: int = Field(
        32, ge=1, description="NearestGraspIndex objects kept in memory"
    )
    # A starting `sqgrasp serve` loads, in the background, the query indexes of the grasp sets
    # most recently used (queried or planned) by any process on its store (README "Serving
    # limits"); at most nearest_cache_size of them. 0: none (only --preload).
    warm_recent: int = Field(
        8, ge=0, le=1024, description="recently used objects a starting replica warms"
    )
    # After the start-up warm, the replica looks at the store's recently used list again this
    # often and loads what it does not hold yet (objects other replicas started using since).
    warm_poll_s: float = Field(
        10.0,
        ge=0,
        le=3600,
        description="seconds between looks for newly used objects to warm (0: at start only)",
    )
    job_timeout_s: int = Field(3600, gt=0)
    # Liveness of RQ jobs: a running job's worker renews its lease every job_heartbeat_s; a
    # job whose lease is job_dead_after_s old (its worker was killed) is retried, at most
    # job_max_attempts runs in all, then FAILED with the reason.
    job_heartbeat_s: float = Field(2.0, gt=0, le=60)
    job_dead_after_s: int = Field(15, ge=3, le=3600)
    job_max_attempts: int = Field(3, ge=1, le=10)
    # Admission control and flow control of the serving side (README "Serving limits").
    # Beyond a limit a request is refused at once (RESOURCE_EXHAUSTED / HTTP 429), never queued.
    max_open_streams: int = Field(
        4096, ge=1, description="long-lived gRPC streams open at once (nearest and job watches)"
    )
    max_inflight_per_stream: int = Field(
        32, ge=1, description="requests a stream may have read but not yet answered"
    )
    stream_write_timeout_s: float = Field(
        30.0, gt=0, description="a stream whose client reads no answer for this long is ended"
    )
    max_heavy_jobs: int = Field(
        2, ge=1, description="uploads, decompositions and plans computed inline at once"
    )
    blocking_threads: int = Field(
        8, ge=2, description="threads running store I/O and inline work off the event loop"
    )
    # Locate: views rendered as the references of an uploaded mesh (perception.references);
    # more is more robust to unusual viewpoints, each costs ~0.5 s once and ~2 ms per locate.
    reference_views: int = Field(80, ge=4, le=200)
    # Security (sqgrasp.api.auth): a bearer token every call must carry, and TLS for gRPC
    # and HTTP. A token needs TLS: over plaintext it leaks.
    api_token: str | None = Field(
        None,
        min_length=16,
        repr=False,
        description="bearer token required by every call (None = open)",
    )
    api_query_token: str | None = Field(
        None,
        min_length=16,
        repr=False,
        description="bearer token of the query scope only: reads, nearest, stream (needs api_token)",
    )
    tls_cert_file: str | None = Field(
        None, description="PEM certificate chain: serve gRPC and HTTPS"
    )
    tls_key_file: str | None = Field(None, description="PEM private key of tls_cert_file")

    @field_validator(
        "store",
        "redis_url",
        "api_token",
        "api_query_token",
        "tls_cert_file",
        "tls_key_file",
    )
    @classmethod
    def _no_placeholders(cls, v: str | None, info: ValidationInfo) -> str | None:
        return _reject_placeholder(v, str(info.field_name))

    @field_validator("redis_url")
    @classmethod
    def _redis_scheme(cls, v: str | None) -> str | None:
        if v is not None and not v.startswith(("redis://", "rediss://", "unix://")):
            raise ValueError(f"redis_url must start with redis://, rediss:// or unix://, got {v!r}")
        return v

    @model_validator(mode="after")
    def _liveness(self) -> Settings:
        if self.job_dead_after_s < 2 * self.job_heartbeat_s:
            raise ValueError(
                "job_dead_after_s must be at least twice job_heartbeat_s, or live jobs look dead"
            )
        return self

    @model_validator(mode="after")
    def _security(self) -> Settings:
        if (self.tls_cert_file is None) != (self.tls_key_file is None):
            raise ValueError(
                "tls_cert_file and tls_key_file go together (SQ_TLS_CERT_FILE, SQ_TLS_KEY_FILE)"
            )
        if self.api_token is not None and self.tls_cert_file is None:
            raise ValueError(
                "api_token needs TLS (SQ_TLS_CERT_FILE and SQ_TLS_KEY_FILE): a token over "
                "plaintext leaks"
            )
        if self.api_query_token is not None and self.api_token is None:
            raise ValueError("SQ_API_QUERY_TOKEN needs SQ_API_TOKEN (the build scope's) too")
        if self.api_query_token is not None and self.api_query_token == self.api_token:
            raise ValueError("SQ_API_QUERY_TOKEN must differ from SQ_API_TOKEN")
        for name in ("tls_cert_file", "tls_key_file"):
            path = getattr(self, name)
            if path is not None and not Path(path).is_file():
                raise ValueError(f"SQ_{name.upper()}: no such file: {path}")
        return self

    def tls_pair(self) -> tuple[bytes, bytes] | None:
        """(certificate chain, private key) PEM bytes, or None without TLS."""
        if self.tls_cert_file is None or self.tls_key_file is None:
            return None
        try:
            return Path(self.tls_cert_file).read_bytes(), Path(self.tls_key_file).read_bytes()
        except OSError as err:
            raise InvalidInput(f"cannot read the TLS files: {err.strerror}") from None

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
    A bad value raises InvalidInput naming the setting (and never its value).
    """
    try:
        return Settings(**{k: v for k, v in overrides.items() if v is not None})
    except ValidationError as err:
        problems = "; ".join(
            f"{'SQ_' + str(e['loc'][0]).upper() + ': ' if e['loc'] else ''}{e['msg']}"
            for e in err.errors()
        )
        raise InvalidInput(f"bad settings: {problems}") from None
