"""How the robot reaches the grasp service: address, TLS, credentials, deadlines, backoff.

Nothing secret lives in the repository: a token and certificates come from the environment
(``SQ_ROBOT_*``) or from the caller.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import numpy as np

from ..core.errors import (
    FailedPrecondition,
    InvalidInput,
    NotFound,
    ResourceExhausted,
    SQGraspError,
)

DEFAULT_ADDRESS = "127.0.0.1:50051"

# Codes after which a stream is opened again: the server went away or restarted. Anything else
# (INVALID_ARGUMENT, NOT_FOUND, FAILED_PRECONDITION, ...) is the caller's problem and is raised.
RETRYABLE_CODES = frozenset(
    {
        grpc.StatusCode.UNAVAILABLE,
        grpc.StatusCode.CANCELLED,
        grpc.StatusCode.ABORTED,
        grpc.StatusCode.DEADLINE_EXCEEDED,
        grpc.StatusCode.INTERNAL,
        grpc.StatusCode.UNKNOWN,
    }
)


@dataclass(frozen=True)
class BackoffPolicy:
    """Exponential backoff with seeded jitter between reconnection attempts.

    Attributes
    ----------
    initial_s, multiplier, max_s : float
        Delay of the first retry [s], growth per retry, largest delay [s].
    jitter : float
        Each delay is scaled by a factor drawn uniformly in [1 - jitter, 1 + jitter], so that
        many robots do not reconnect in lockstep; the draw is seeded for reproducibility.
    max_attempts : int or None
        Give up after this many consecutive failed attempts (None: never).
    """

    initial_s: float = 0.05
    multiplier: float = 2.0
    max_s: float = 2.0
    jitter: float = 0.2
    max_attempts: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if not (
            self.initial_s > 0
            and self.multiplier >= 1
            and self.max_s >= self.initial_s
            and 0 <= self.jitter < 1
        ):
            raise InvalidInput(f"invalid backoff policy {self!r}")

    def delays(self) -> Iterator[float]:
        """Successive delays [s]; ends after ``max_attempts`` when that is set."""
        rng = np.random.default_rng(self.seed)
        delay = self.initial_s
        n = 0
        while self.max_attempts is None or n < self.max_attempts:
            yield float(delay * rng.uniform(1 - self.jitter, 1 + self.jitter))
            delay = min(delay * self.multiplier, self.max_s)
            n += 1


@dataclass(frozen=True)
class ConnectionConfig:
    """Where and how to connect.

    Attributes
    ----------
    address : str
        ``host:port`` of the GraspPlanner (and Decomposer) gRPC service.
    tls : bool
        Use a TLS channel; ``root_certificates`` (PEM bytes) overrides the system roots.
    token : str or None
        Bearer token sent as ``authorization`` metadata on every call (TLS only).
    timeout_s : float
        Deadline of unary calls and of waiting for one streamed answer [s].
    """

    address: str = DEFAULT_ADDRESS
    tls: bool = False
    root_certificates: bytes | None = None
    token: str | None = None
    timeout_s: float = 5.0
    backoff: BackoffPolicy = field(default_factory=BackoffPolicy)

    @classmethod
    def from_env(
        cls,
        address: str | None = None,
        environ: dict[str, str] | None = None,
    ) -> ConnectionConfig:
        """Build from ``SQ_ROBOT_ADDRESS``, ``SQ_ROBOT_TLS`` (1/true), ``SQ_ROBOT_CA_FILE``,
        ``SQ_ROBOT_TOKEN``, ``SQ_ROBOT_TIMEOUT_S``; an explicit ``address`` wins."""
        env = os.environ if environ is None else environ
        ca_file = env.get("SQ_ROBOT_CA_FILE")
        roots = Path(ca_file).read_bytes() if ca_file else None
        tls = env.get("SQ_ROBOT_TLS", "").lower() in ("1", "true", "yes") or roots is not None
        return cls(
            address=address or env.get("SQ_ROBOT_ADDRESS", DEFAULT_ADDRESS),
            tls=tls,
            root_certificates=roots,
            token=env.get("SQ_ROBOT_TOKEN") or None,
            timeout_s=float(env.get("SQ_ROBOT_TIMEOUT_S", "5.0")),
        )

    @classmethod
    def resolve(cls, address: str | None, config: ConnectionConfig | None) -> ConnectionConfig:
        """``config`` (default: from the environment) with ``address`` overriding its own."""
        base = config or cls.from_env(address)
        return base if address is None else dataclasses.replace(base, address=address)

    def check(self) -> None:
        host, sep, port = self.address.rpartition(":")
        if not sep or not host or not port.isdigit():
            raise InvalidInput(f"address must be host:port, got {self.address!r}")
        if self.token and not self.tls:
            # Tokens over plaintext leak; grpc itself refuses call credentials without TLS.
            raise InvalidInput("a token needs TLS (SQ_ROBOT_TLS=1)")
        if not self.timeout_s > 0:
            raise InvalidInput(f"timeout_s must be > 0, got {self.timeout_s}")

    def credentials(self) -> grpc.ChannelCredentials | None:
        """Channel credentials for TLS (with the token as call credentials), else None."""
        if not self.tls:
            return None
        creds = grpc.ssl_channel_credentials(root_certificates=self.root_certificates)
        if self.token:
            creds = grpc.composite_channel_credentials(
                creds, grpc.access_token_call_credentials(self.token)
            )
        return creds


# Keepalive pings notice a dead server within seconds even when no answer is awaited.
CHANNEL_OPTIONS = (
    ("grpc.keepalive_time_ms", 10_000),
    ("grpc.keepalive_timeout_ms", 5_000),
    ("grpc.http2.max_pings_without_data", 0),
    ("grpc.initial_reconnect_backoff_ms", 50),
    ("grpc.max_reconnect_backoff_ms", 2_000),
)


def open_channel(config: ConnectionConfig) -> grpc.Channel:
    config.check()
    creds = config.credentials()
    if creds is None:
        return grpc.insecure_channel(config.address, options=CHANNEL_OPTIONS)
    return grpc.secure_channel(config.address, creds, options=CHANNEL_OPTIONS)


def open_aio_channel(config: ConnectionConfig) -> grpc.aio.Channel:
    config.check()
    creds = config.credentials()
    if creds is None:
        return grpc.aio.insecure_channel(config.address, options=CHANNEL_OPTIONS)
    return grpc.aio.secure_channel(config.address, creds, options=CHANNEL_OPTIONS)


class ServiceUnavailable(SQGraspError):
    """The grasp service could not be reached (after the configured retries)."""


class Unauthenticated(SQGraspError):
    """The service refused the call's credentials (no token, or the wrong one): not retried."""


_TYPED = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidInput,
    grpc.StatusCode.NOT_FOUND: NotFound,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPrecondition,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhausted,
    grpc.StatusCode.UNAUTHENTICATED: Unauthenticated,
    grpc.StatusCode.PERMISSION_DENIED: Unauthenticated,
}


def typed_error(err: grpc.RpcError, what: str) -> SQGraspError:
    """The project's typed error for a failed call (the inverse of the servers' mapping)."""
    code = err.code() if hasattr(err, "code") else grpc.StatusCode.UNKNOWN
    details = err.details() if hasattr(err, "details") else str(err)
    cls = _TYPED.get(code, ServiceUnavailable)
    return cls(f"{what}: {code.name}: {details}")
