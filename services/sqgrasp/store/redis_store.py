"""Artifact store on Redis, shared by every service and worker that points at it.

Each artifact is one Redis hash ``<prefix>:<id>`` with two fields, ``payload`` (bytes) and
``meta`` (JSON). It is created by a small Lua script that writes both fields only if the
key does not exist (the put-if-absent, like ``SET NX`` but for the pair), so a reader sees
all of an artifact or nothing, and the optional TTL covers both at once.

The recency index (``ArtifactStore.record_use``) is one sorted set ``<prefix>:used``: member
the artifact id, score the unix time of its last use (``ZADD GT``: a replica with a late
record never moves it back), trimmed to the newest USE_INDEX_SIZE; it has no TTL (ids of
expired artifacts are dropped when ``recently_used`` meets them).

An unreachable Redis (refused, timed out, still loading its AOF) raises ``Unavailable``:
the services answer 503 / UNAVAILABLE and redis-py reconnects by itself on the next call,
so the service recovers when Redis does. Other Redis errors are bugs and stay internal.
"""

from __future__ import annotations

import json
import logging
from typing import Any, cast

import redis

from ..core.errors import Unavailable
from .base import HARD_MAX_ARTIFACT_BYTES, USE_INDEX_SIZE, ArtifactStore

log = logging.getLogger(__name__)

DEFAULT_PREFIX = "sqgrasp:v1:artifact"
# What an outage looks like from redis-py (a restarted Redis still reading its AOF raises
# BusyLoadingError, a ConnectionError).
OUTAGES = (redis.ConnectionError, redis.TimeoutError)

# KEYS[1] = artifact key; ARGV = payload, meta json, ttl seconds (0 = none).
_PUT_NX = """
if redis.call('EXISTS', KEYS[1]) == 1 then return 0 end
redis.call('HSET', KEYS[1], 'payload', ARGV[1], 'meta', ARGV[2])
if tonumber(ARGV[3]) > 0 then redis.call('EXPIRE', KEYS[1], ARGV[3]) end
return 1
"""


class RedisStore(ArtifactStore):
    """url : redis://host:port/db. ttl_s : expire artifacts after this many seconds (None: never)."""

    def __init__(
        self,
        url: str,
        max_artifact_bytes: int = HARD_MAX_ARTIFACT_BYTES,
        ttl_s: int | None = None,
        prefix: str = DEFAULT_PREFIX,
        client: redis.Redis | None = None,
    ) -> None:
        super().__init__(max_artifact_bytes)
        if ttl_s is not None and ttl_s <= 0:
            raise ValueError(f"ttl_s must be > 0 or None, got {ttl_s}")
        self._url = url
        self.client = (
            client if client is not None else redis.Redis.from_url(url, decode_responses=False)
        )
        if self.client.connection_pool.connection_kwargs.get("decode_responses"):
            # Payloads are binary; a decoding client would corrupt them on read.
            raise ValueError("RedisStore needs a client with decode_responses=False")
        self.ttl_s = ttl_s
        self.prefix = prefix
        self._put = self.client.register_script(_PUT_NX)

    @property
    def url(self) -> str:
        return self._url

    def key(self, artifact_id: str) -> str:
        return f"{self.prefix}:{artifact_id}"

    @property
    def used_key(self) -> str:
        """The recency index's sorted set (never an artifact's key: those hold ``:sha256:``)."""
        return f"{self.prefix}:used"

    def ping(self) -> bool:
        try:
            return bool(self.client.ping())
        except redis.RedisError:
            return False

    def _wrap(self, what: str, artifact_id: str, err: redis.RedisError) -> Exception:
        # The URL may hold a password: messages name the key and the error class only.
        if isinstance(err, OUTAGES):
            return Unavailable(
                f"artifact store unavailable ({what} of {artifact_id}: {type(err).__name__}); "
                f"retry shortly"
            )
        return RuntimeError(f"redis store {what} failed [key={self.key(artifact_id)}]: {err}")

    @staticmethod
    def _parse_meta(artifact_id: str, raw: bytes | None) -> dict[str, Any] | None:
        if raw is None:
            return None
        try:
            meta: dict[str, Any] = json.loads(raw)
            return meta
        except ValueError:
            log.warning("artifact %s has unreadable metadata", artifact_id)
            return {}  # fails the hash check in get(), which deletes it

    def _read_meta(self, artifact_id: str) -> dict[str, Any] | None:
        try:
            raw = cast("bytes | None", self.client.hget(self.key(artifact_id), "meta"))
        except redis.RedisError as err:
            raise self._wrap("metadata read", artifact_id, err) from err
        return self._parse_meta(artifact_id, raw)

    def _read(self, artifact_id: str) -> tuple[bytes, dict[str, Any]] | None:
        try:
            payload, raw = cast(
                "list[bytes | None]", self.client.hmget(self.key(artifact_id), ["payload", "meta"])
            )
        except redis.RedisError as err:
            raise self._wrap("read", artifact_id, err) from err
        meta = self._parse_meta(artifact_id, raw)
        if meta is None and payload is None:
            return None
        return (payload or b""), (meta or {})

    def _write_if_absent(self, artifact_id: str, payload: bytes, meta: dict[str, Any]) -> bool:
        try:
            done = self._put(
                keys=[self.key(artifact_id)],
                args=[payload, json.dumps(meta, sort_keys=True), int(self.ttl_s or 0)],
            )
        except redis.RedisError as err:
            raise self._wrap("write", artifact_id, err) from err
        return bool(done)

    def _delete(self, artifact_id: str) -> None:
        try:
            self.client.delete(self.key(artifact_id))
        except redis.RedisError as err:
            raise self._wrap("delete", artifact_id, err) from err

    def _write_use(self, artifact_id: str, at: float) -> None:
        with self.client.pipeline(transaction=False) as pipe:
            pipe.zadd(self.used_key, {artifact_id: at}, gt=True)
            pipe.zremrangebyrank(self.used_key, 0, -(USE_INDEX_SIZE + 1))
            pipe.execute()

    def _recent_ids(self) -> list[str]:
        try:
            raw = cast("list[bytes]", self.client.zrevrange(self.used_key, 0, USE_INDEX_SIZE - 1))
        except redis.RedisError as err:
            raise self._wrap("recency read", "the recency index", err) from err
        return [r.decode("ascii", "replace") for r in raw]

    def _forget_use(self, artifact_id: str) -> None:
        try:
            self.client.zrem(self.used_key, artifact_id)
        except redis.RedisError as err:
            raise self._wrap("recency update", artifact_id, err) from err
