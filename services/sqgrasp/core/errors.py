"""Typed errors of the core. The service boundary maps each to one status code.

- ``InvalidInput``      -> gRPC INVALID_ARGUMENT, HTTP 400
- ``NotFound``          -> gRPC NOT_FOUND, HTTP 404
- ``FailedPrecondition``-> gRPC FAILED_PRECONDITION, HTTP 409
- ``ResourceExhausted`` -> gRPC RESOURCE_EXHAUSTED, HTTP 413 (over a size limit)
- ``Overloaded``        -> gRPC RESOURCE_EXHAUSTED, HTTP 429 (over an admission limit: retry later)
- ``Unavailable``       -> gRPC UNAVAILABLE, HTTP 503 with Retry-After
"""

from __future__ import annotations


class SQGraspError(Exception):
    """Base of every error the project raises on purpose."""


class InvalidInput(SQGraspError, ValueError):
    """The caller gave a value that cannot be used; the message names it."""


class NotFound(SQGraspError, LookupError):
    """An artifact, job or object id that does not exist."""


class FailedPrecondition(SQGraspError):
    """The request is well formed but the system is not in a state to serve it."""


class ResourceExhausted(SQGraspError):
    """A size or rate limit was exceeded."""


class Unavailable(SQGraspError):
    """A backend the request needs (the artifact store, the job broker) does not answer
    right now. Nothing was changed; the same request can be retried after ``retry_after_s``."""

    def __init__(self, message: str, retry_after_s: int = 1) -> None:
        super().__init__(message)
        self.retry_after_s = int(retry_after_s)


class Overloaded(ResourceExhausted):
    """The server is at one of its admission limits (open streams, heavy requests): the
    request was refused at once rather than queued; the message names the limit."""
