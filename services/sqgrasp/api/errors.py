"""The one table from the project's typed errors to gRPC and HTTP status codes.

Both the gRPC servicers and the REST app map errors through :func:`status_of`, so the two
wire protocols can never disagree about what an error means.
"""

from __future__ import annotations

from dataclasses import dataclass

import grpc

from ..core.errors import (
    FailedPrecondition,
    InvalidInput,
    NotFound,
    Overloaded,
    ResourceExhausted,
    Unavailable,
)


@dataclass(frozen=True)
class WireStatus:
    grpc_code: grpc.StatusCode
    http_status: int

    @property
    def name(self) -> str:
        """The gRPC code's name (``INVALID_ARGUMENT``): the ``code`` of a REST error body."""
        return str(self.grpc_code.name)


# Order matters: the first matching class wins (InvalidInput is also a ValueError).
_TABLE: tuple[tuple[type[BaseException], WireStatus], ...] = (
    (InvalidInput, WireStatus(grpc.StatusCode.INVALID_ARGUMENT, 400)),
    (NotFound, WireStatus(grpc.StatusCode.NOT_FOUND, 404)),
    (FailedPrecondition, WireStatus(grpc.StatusCode.FAILED_PRECONDITION, 409)),
    # Before ResourceExhausted, its base: an admission refusal is "retry later", not "too big".
    (Overloaded, WireStatus(grpc.StatusCode.RESOURCE_EXHAUSTED, 429)),
    (ResourceExhausted, WireStatus(grpc.StatusCode.RESOURCE_EXHAUSTED, 413)),
    # A backend outage: the client retries (REST answers carry Retry-After), nothing changed.
    (Unavailable, WireStatus(grpc.StatusCode.UNAVAILABLE, 503)),
)

INTERNAL = WireStatus(grpc.StatusCode.INTERNAL, 500)
EXPECTED_ERRORS: tuple[type[BaseException], ...] = tuple(cls for cls, _ in _TABLE)


def status_of(err: BaseException) -> WireStatus:
    """The wire status of an error; anything not ours is INTERNAL (500)."""
    for cls, status in _TABLE:
        if isinstance(err, cls):
            return status
    return INTERNAL


# An admission refusal (open streams, heavy jobs) clears as soon as one finishes.
OVERLOADED_RETRY_AFTER_S = 1


def retry_after_s(err: BaseException) -> int | None:
    """Seconds a client should wait before retrying ``err`` (None: not a retryable outage)."""
    if isinstance(err, Unavailable):
        return err.retry_after_s
    return OVERLOADED_RETRY_AFTER_S if isinstance(err, Overloaded) else None
