"""Artifact store: content-addressed, versioned, hash-verified blobs with provenance.

``open_store(url_or_dir)`` gives a ``LocalStore`` (a directory, the default) or a
``RedisStore`` (``redis://host:port/db``); both implement ``ArtifactStore``.
"""

from .base import ArtifactRef, ArtifactStore, CorruptArtifact
from .factory import open_store
from .keys import artifact_id, mesh_id, parse_id

__all__ = [
    "ArtifactRef",
    "ArtifactStore",
    "CorruptArtifact",
    "artifact_id",
    "mesh_id",
    "open_store",
    "parse_id",
]
