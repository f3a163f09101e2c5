"""The ``store`` fixture: every store test runs on a local directory and on real Redis."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import pytest

from sqgrasp.store.base import ArtifactStore
from sqgrasp.store.local import LocalStore
from sqgrasp.store.redis_store import RedisStore


@pytest.fixture(params=["local", "redis"])
def store(request: pytest.FixtureRequest, tmp_path) -> Iterator[ArtifactStore]:
    if request.param == "local":
        yield LocalStore(tmp_path / "store", max_artifact_bytes=1 << 20)
        return
    url = request.getfixturevalue("redis_url")
    # A fresh key prefix per test: tests share the session's redis-server.
    s = RedisStore(url, max_artifact_bytes=1 << 20, prefix=f"test:{uuid.uuid4().hex}")
    yield s
    for k in s.client.scan_iter(match=f"{s.prefix}:*"):
        s.client.delete(k)
    s.client.close()


def _corrupt(store: ArtifactStore, artifact_id: str, payload: bytes) -> None:
    if isinstance(store, LocalStore):
        (store.path_of(artifact_id) / "payload.bin").write_bytes(payload)
    elif isinstance(store, RedisStore):
        store.client.hset(store.key(artifact_id), "payload", payload)
    else:
        raise TypeError(type(store))


@pytest.fixture
def corrupt():
    """corrupt(store, id, payload): overwrite a stored payload behind the store's back."""
    return _corrupt
