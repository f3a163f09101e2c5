"""``open_store``: a directory path or a redis:// URL -> the matching ArtifactStore."""

from __future__ import annotations

from .base import HARD_MAX_ARTIFACT_BYTES, ArtifactStore

REDIS_SCHEMES = ("redis://", "rediss://", "unix://")


def open_store(
    url_or_dir: str, max_artifact_bytes: int = HARD_MAX_ARTIFACT_BYTES, ttl_s: int | None = None
) -> ArtifactStore:
    """Open the store named by ``url_or_dir`` (``ttl_s`` applies to Redis only)."""
    if url_or_dir.startswith(REDIS_SCHEMES):
        from .redis_store import RedisStore

        return RedisStore(url_or_dir, max_artifact_bytes=max_artifact_bytes, ttl_s=ttl_s)
    from .local import LocalStore

    return LocalStore(url_or_dir, max_artifact_bytes=max_artifact_bytes)
