"""Job records and job ids shared by both queue backends."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

from ..core.errors import InvalidInput
from ..store.base import ArtifactRef

JobState = Literal["queued", "running", "succeeded", "failed"]
STATES: tuple[JobState, ...] = ("queued", "running", "succeeded", "failed")
TERMINAL: frozenset[str] = frozenset({"succeeded", "failed"})
KINDS = ("decompose", "plan", "build_model")

#: progress(fraction in [0, 1], message) -- the core's progress-callback signature.
Progress = Callable[[float, str], None]
#: executor(kind, args, progress) -> the result artifact; the Engine provides it.
Executor = Callable[[str, dict[str, Any], Progress], ArtifactRef]


def scaled_progress(progress: Progress | None, lo: float, hi: float) -> Progress | None:
    """A progress callback that maps a step's 0..1 onto [lo, hi] of the whole job."""
    if progress is None:
        return None
    return lambda f, m: progress(lo + (hi - lo) * float(f), m)


@dataclass(frozen=True)
class JobRecord:
    """A job as clients see it. progress: 0..1; result: set once state is "succeeded"."""

    id: str
    kind: str
    state: JobState
    progress: float = 0.0
    message: str = ""
    result: ArtifactRef | None = None

    @property
    def done(self) -> bool:
        return self.state in TERMINAL

    def with_(self, **changes: Any) -> JobRecord:
        return replace(self, **changes)


def job_id_for(kind: str, work_key: str) -> str:
    """Job id derived from the work's key (the result artifact id): duplicates share one job.

    Only ``[A-Za-z0-9_-]`` (RQ's job-id alphabet); 128 bits of the key's sha256.
    """
    if kind not in KINDS:
        raise InvalidInput(f"unknown job kind {kind!r}; known: {KINDS}")
    return f"{kind}-{hashlib.sha256(work_key.encode()).hexdigest()[:32]}"


def ref_to_dict(ref: ArtifactRef) -> dict[str, Any]:
    return {"id": ref.id, "kind": ref.kind, "size_bytes": ref.size_bytes}


def ref_from_dict(d: dict[str, Any] | None) -> ArtifactRef | None:
    if not d:
        return None
    return ArtifactRef(str(d["id"]), str(d["kind"]), int(d["size_bytes"]))


def error_message(err: BaseException) -> str:
    """What a failed job shows: the error type and its message (which names the bad value)."""
    return f"{type(err).__name__}: {err}"
