"""The artifact store interface: a small surface over immutable, content-addressed blobs.

Every artifact is a payload (bytes) plus a metadata record beside it: kind, inputs,
params, versions, seconds taken, created (unix time), size, the payload's sha256 and
``meta_sha256``, the sha256 of the record's own canonical JSON (without that field).
Writes are put-if-absent (an artifact never changes once stored, so writing one twice is
harmless). Every read checks: ``get`` the payload's hash and the record's, ``metadata`` and
``exists`` the record's. An artifact that fails is logged, dropped and reported as missing,
so the caller recomputes it (a derived artifact) or asks for it again (an uploaded mesh).
The check catches corruption and edits of the store; it is not a signature (whoever can
write the store can also rewrite both hashes).

Beside the artifacts a store keeps a small recency index: ``record_use`` notes that an
artifact was used (the engine calls it for a grasp set on each nearest query and plan), and
``recently_used`` lists the most recently used ones, so a new replica warms what the fleet
is querying (``api.serve``). The record is throttled per artifact and process and written
off the caller's thread: a query never waits for it, and a lost record costs a cold start,
never a wrong answer.
"""

from __future__ import annotations

import atexit
import hashlib
import logging
import os
import threading
import time
import weakref
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from queue import Empty, SimpleQueue
from typing import Any, TypeVar

from ..core.errors import InvalidInput, NotFound, ResourceExhausted
from .keys import canonical_json, parse_id, to_jsonable

log = logging.getLogger(__name__)
T = TypeVar("T")

# Redis caps a string value at 512 MiB; the local store uses the same ceiling so the two
# backends accept the same artifacts.
HARD_MAX_ARTIFACT_BYTES = 512 * 1024 * 1024

# A use of an artifact is written at most this often per artifact and process: a replica
# answering 1,000 queries/s on one object writes one record every USE_RECORD_EVERY_S, and
# the recency it records is that coarse (plenty to pick what a new replica warms).
USE_RECORD_EVERY_S = 5.0
# The thread that writes them ends after this long without one (a new use starts it again).
USE_WRITER_IDLE_S = 30.0
# The recency index keeps the newest this many artifacts; older uses are forgotten.
USE_INDEX_SIZE = 1024


class CorruptArtifact(NotFound):
    """A stored payload or metadata record did not match its recorded sha256; the
    artifact has been removed."""


def meta_digest(meta: dict[str, Any]) -> str:
    """sha256 hex of a metadata record's canonical JSON, ``meta_sha256`` left out."""
    body = canonical_json({k: v for k, v in meta.items() if k != "meta_sha256"})
    return hashlib.sha256(body.encode()).hexdigest()


@dataclass(frozen=True)
class ArtifactRef:
    """A handle on a stored artifact. size_bytes: payload size."""

    id: str
    kind: str
    size_bytes: int


class ArtifactStore(ABC):
    """get / put_if_absent / exists / metadata / ping. Thread-safe in both backends."""

    #: record_use writes on a background thread (a network round trip) rather than inline
    #: (a local file's utime, about as cheap as the look-up that throttles it)
    USE_WRITES_QUEUED = True

    def __init__(self, max_artifact_bytes: int = HARD_MAX_ARTIFACT_BYTES) -> None:
        if not 0 < max_artifact_bytes <= HARD_MAX_ARTIFACT_BYTES:
            raise ValueError(
                f"max_artifact_bytes must be in (0, {HARD_MAX_ARTIFACT_BYTES}], got {max_artifact_bytes}"
            )
        self.max_artifact_bytes = int(max_artifact_bytes)
        self._use_lock = threading.Lock()
        self._used_at: dict[str, float] = {}  # artifact id -> unix time of its last record
        # (id, unix time) records to write, or an Event to set once those before it are.
        self._use_queue: SimpleQueue[tuple[str, float] | threading.Event] = SimpleQueue()
        self._use_writer_pid = 0  # the process whose writer thread is running (0: none)
        self._flush_at_exit = False

    # --- the surface ----------------------------------------------------------------
    def get(self, artifact_id: str) -> bytes:
        """The payload, verified against its sha256.

        Raises NotFound if absent, CorruptArtifact (a NotFound) if the hash fails; the
        corrupt artifact is deleted so the next put_if_absent stores a fresh one.
        """
        parse_id(artifact_id)
        found = self._read(artifact_id)
        if found is None:
            raise NotFound(f"artifact {artifact_id} not found")
        payload, meta = found
        problem = self._meta_problem(meta)
        if problem is None:
            digest = hashlib.sha256(payload).hexdigest()
            if digest != meta.get("sha256") or len(payload) != meta.get("size"):
                problem = (
                    f"payload sha256 {digest[:12]}..., recorded {str(meta.get('sha256'))[:12]}..."
                )
        if problem is not None:
            raise self._drop(artifact_id, problem)
        return payload

    @staticmethod
    def _meta_problem(meta: dict[str, Any]) -> str | None:
        """What is wrong with a metadata record, or None when its own hash holds."""
        try:
            digest = meta_digest(meta)
        except (TypeError, ValueError) as err:  # not canonical JSON: it was edited
            return f"metadata unreadable ({err})"
        if digest != meta.get("meta_sha256"):
            return (
                f"metadata sha256 {digest[:12]}..., recorded {str(meta.get('meta_sha256'))[:12]}..."
            )
        return None

    def _drop(self, artifact_id: str, problem: str) -> CorruptArtifact:
        """Delete a corrupt artifact, log it, and return the error to raise."""
        log.warning("artifact %s is corrupt (%s): removed, to be recomputed", artifact_id, problem)
        self._delete(artifact_id)
        return CorruptArtifact(
            f"artifact {artifact_id} is corrupt ({problem}); removed, recompute it"
        )

    def _verified_meta(self, artifact_id: str) -> dict[str, Any] | None:
        """The metadata record if present (None if absent); CorruptArtifact (the artifact
        dropped) if it fails its hash."""
        meta = self._read_meta(artifact_id)
        if meta is None:
            return None
        problem = self._meta_problem(meta)
        if problem is not None:
            raise self._drop(artifact_id, problem)
        return meta

    def put_if_absent(
        self, artifact_id: str, payload: bytes, metadata: dict[str, Any]
    ) -> ArtifactRef:
        """Store ``payload`` under ``artifact_id`` unless it exists; atomic either way.

        metadata : provenance (inputs, params, versions, seconds, plus free-form extras);
        kind, size, sha256 and created are filled in here. Raises ResourceExhausted above
        the size limit. Returns the ref of what is stored (the earlier one if it existed).
        """
        kind, _ = parse_id(artifact_id)
        data = bytes(payload)
        if len(data) > self.max_artifact_bytes:
            raise ResourceExhausted(
                f"artifact {artifact_id} is {len(data)} bytes; the store limit is {self.max_artifact_bytes}"
            )
        meta = {
            "inputs": [],
            "params": {},
            "versions": {},
            "seconds": 0.0,
            **to_jsonable(metadata),
            "id": artifact_id,
            "kind": kind,
            "size": len(data),
            "sha256": hashlib.sha256(data).hexdigest(),
            "created": time.time(),
        }
        meta["meta_sha256"] = meta_digest(meta)
        self._write_if_absent(artifact_id, data, meta)
        return ArtifactRef(artifact_id, kind, len(data))

    def exists(self, artifact_id: str) -> bool:
        """True if a committed artifact with an intact metadata record is stored (the
        payload's hash is checked on ``get``)."""
        parse_id(artifact_id)
        try:
            return self._verified_meta(artifact_id) is not None
        except CorruptArtifact:
            return False

    def metadata(self, artifact_id: str) -> dict[str, Any]:
        """The metadata record, its hash checked; NotFound if absent, CorruptArtifact (a
        NotFound) if it fails the check."""
        parse_id(artifact_id)
        meta = self._verified_meta(artifact_id)
        if meta is None:
            raise NotFound(f"artifact {artifact_id} not found")
        return meta

    def ref(self, artifact_id: str) -> ArtifactRef:
        meta = self.metadata(artifact_id)
        return ArtifactRef(artifact_id, str(meta["kind"]), int(meta["size"]))

    # --- recency ------------------------------------------------------------------------
    def record_use(self, artifact_id: str, at: float | None = None) -> None:
        """Note that ``artifact_id`` was used at unix time ``at`` (default now).

        Cheap and never blocking: at most one record per artifact every USE_RECORD_EVERY_S
        in this process, written by a background thread; a failed write is logged (debug)
        and dropped. Never raises for a well-formed id.
        """
        parse_id(artifact_id)
        now = time.time() if at is None else float(at)
        with self._use_lock:
            last = self._used_at.get(artifact_id)
            if last is not None and abs(now - last) < USE_RECORD_EVERY_S:
                return
            if len(self._used_at) >= USE_INDEX_SIZE:
                self._used_at.clear()  # bounded; forgetting only means one extra write
            self._used_at[artifact_id] = now
            if not self.USE_WRITES_QUEUED:
                self._write_use_quietly(artifact_id, now)
                return
            self._ensure_use_writer()
            self._use_queue.put((artifact_id, now))

    def _ensure_use_writer(self) -> None:
        """Start the writer thread (caller holds ``_use_lock``) unless it runs: lazily, again
        after it ended idle, and in a forked child, which does not inherit the parent's
        threads. A daemon, so a store that hangs never keeps a process from exiting; its
        queue holds at most one record per artifact per USE_RECORD_EVERY_S."""
        if self._use_writer_pid != os.getpid():
            if not self._flush_at_exit:
                # The writer is a daemon: a process that ends (a CLI command) writes its
                # last records first, for at most a second.
                atexit.register(_flush_at_exit, weakref.ref(self))
                self._flush_at_exit = True
            self._use_queue = SimpleQueue()
            threading.Thread(target=self._write_uses, name="sqgrasp-use", daemon=True).start()
            self._use_writer_pid = os.getpid()

    def _write_uses(self) -> None:
        queue = self._use_queue
        while True:
            try:
                item = queue.get(timeout=USE_WRITER_IDLE_S)
            except Empty:
                with self._use_lock:
                    if queue.empty():  # nothing came meanwhile: end; the next use restarts it
                        self._use_writer_pid = 0
                        return
                continue
            if isinstance(item, threading.Event):
                item.set()
            else:
                self._write_use_quietly(*item)

    def _write_use_quietly(self, artifact_id: str, at: float) -> None:
        try:
            self._write_use(artifact_id, at)
        except Exception:  # noqa: BLE001 - recency is a hint: losing one costs a cold start
            log.debug("could not record the use of %s", artifact_id, exc_info=True)

    def flush_uses(self, timeout: float = 5.0) -> bool:
        """Wait until the uses recorded so far are written; False if that took too long."""
        with self._use_lock:
            if self._use_writer_pid != os.getpid():
                return True  # nothing recorded in this process
            written = threading.Event()
            self._use_queue.put(written)
        return written.wait(timeout)

    def recently_used(self, n: int, kind: str | None = None) -> list[str]:
        """Up to ``n`` artifact ids (of ``kind``, if given), most recently used first, of
        artifacts still stored; an id whose artifact is gone is dropped from the index.
        Raises Unavailable when the backend is unreachable."""
        found: list[str] = []
        if n <= 0:
            return found
        for artifact_id in self._recent_ids():
            try:
                id_kind, _ = parse_id(artifact_id)
            except InvalidInput:  # a record someone else wrote: not ours to read
                continue
            if kind is not None and id_kind != kind:
                continue
            if not self.exists(artifact_id):
                self._forget_use(artifact_id)
                continue
            found.append(artifact_id)
            if len(found) >= n:
                break
        return found

    @abstractmethod
    def ping(self) -> bool:
        """True when the backend is reachable and writable; never raises."""

    @property
    @abstractmethod
    def url(self) -> str:
        """What ``open_store`` takes to open the same store (a directory or redis:// URL)."""

    # --- what a backend implements --------------------------------------------------
    @abstractmethod
    def _read(self, artifact_id: str) -> tuple[bytes, dict[str, Any]] | None: ...

    @abstractmethod
    def _read_meta(self, artifact_id: str) -> dict[str, Any] | None: ...

    @abstractmethod
    def _write_if_absent(self, artifact_id: str, payload: bytes, meta: dict[str, Any]) -> bool:
        """Commit payload and metadata together; False if the artifact already existed."""

    @abstractmethod
    def _delete(self, artifact_id: str) -> None: ...

    @abstractmethod
    def _write_use(self, artifact_id: str, at: float) -> None:
        """Record a use at unix time ``at`` (a later record of the same id replaces it)."""

    @abstractmethod
    def _recent_ids(self) -> list[str]:
        """Recorded ids, most recently used first (at most USE_INDEX_SIZE)."""

    @abstractmethod
    def _forget_use(self, artifact_id: str) -> None: ...


def _flush_at_exit(store: weakref.ref[ArtifactStore]) -> None:
    s = store()
    if s is not None:
        s.flush_uses(timeout=1.0)


def provenance(
    inputs: list[str],
    params: Mapping[str, Any],
    versions: Mapping[str, Any],
    seconds: float = 0.0,
    **extra: Any,
) -> dict[str, Any]:
    """The metadata :meth:`ArtifactStore.put_if_absent` records beside a payload.

    inputs : the ids (artifacts or ``blob:`` digests) the payload was computed from
    params : the parameters it was computed with; versions : the algorithm versions
    seconds : how long computing it took; extra : free-form facts (counts, stats, ...)
    """
    return {
        "inputs": list(inputs),
        "params": params,
        "versions": versions,
        "seconds": seconds,
        **extra,
    }


def cached(
    store: ArtifactStore, artifact_id: str, decode: Callable[[bytes], T]
) -> tuple[T, dict[str, Any]] | None:
    """(decoded payload, metadata) of a stored artifact, or None if absent or corrupt (a
    corrupt one is logged and has been removed, so the caller recomputes it)."""
    try:
        payload = store.get(artifact_id)
        return decode(payload), store.metadata(artifact_id)
    except NotFound:  # CorruptArtifact included: ArtifactStore._drop has logged it
        return None
