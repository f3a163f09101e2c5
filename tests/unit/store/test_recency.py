"""The store's recency index (``record_use`` / ``recently_used``), on both backends: what a
starting replica warms (issue 14)."""

from __future__ import annotations

from sqgrasp.store import artifact_id
from sqgrasp.store.base import USE_RECORD_EVERY_S, ArtifactStore
from sqgrasp.store.factory import open_store

MESH = "mesh:sha256:" + "cd" * 32


def _grasps(i: int) -> str:
    return artifact_id("grasps", [MESH], {"i": i}, "grasps-1")


def _stored(store: ArtifactStore, n: int) -> list[str]:
    ids = [_grasps(i) for i in range(n)]
    for gid in ids:
        store.put_if_absent(gid, f"payload {gid}".encode(), {})
    store.put_if_absent(MESH, b"mesh", {})
    return ids


def test_most_recently_used_come_first_and_n_bounds_the_list(store: ArtifactStore) -> None:
    ids = _stored(store, 4)
    t = 1_900_000_000.0
    for offset, gid in zip((3, 1, 4, 2), ids, strict=True):
        store.record_use(gid, at=t + 100 * offset)
    store.record_use(MESH, at=t + 500)
    assert store.flush_uses()
    assert store.recently_used(10, kind="grasps") == [ids[2], ids[0], ids[3], ids[1]]
    assert store.recently_used(2, kind="grasps") == [ids[2], ids[0]]
    assert store.recently_used(1) == [MESH]  # any kind without the filter
    assert store.recently_used(0) == []


def test_a_later_use_moves_an_artifact_up_and_records_are_throttled(store: ArtifactStore) -> None:
    a, b = _stored(store, 2)
    t = 1_900_000_000.0
    store.record_use(a, at=t)
    store.record_use(b, at=t + 100)
    store.record_use(a, at=t + 200)
    assert store.flush_uses()
    assert store.recently_used(2, kind="grasps") == [a, b]
    # Within USE_RECORD_EVERY_S of an artifact's last record this process writes nothing
    # for it: b's use 1 s after its last record is not written, though it is the newest.
    store.record_use(b, at=t + 300)
    store.record_use(a, at=t + 301)
    store.record_use(b, at=t + 300 + USE_RECORD_EVERY_S / 2)  # after a's, within b's interval
    assert store.flush_uses()
    assert store.recently_used(2, kind="grasps") == [a, b]


def test_another_process_sees_the_uses_and_an_older_record_does_not_win(
    store: ArtifactStore,
) -> None:
    a, b = _stored(store, 2)
    t = 1_900_000_000.0
    store.record_use(a, at=t + 100)
    store.record_use(b, at=t + 50)
    assert store.flush_uses()
    other = _reopen(store)
    other.record_use(a, at=t)  # a replica with an old record of a
    assert other.flush_uses()
    assert other.recently_used(2, kind="grasps") == [a, b]


def test_gone_artifacts_are_left_out_and_dropped_and_an_empty_store_lists_none(
    store: ArtifactStore,
) -> None:
    assert store.recently_used(5) == []
    a, b = _stored(store, 2)
    store.record_use(a, at=1_900_000_100.0)
    store.record_use(b, at=1_900_000_000.0)
    assert store.flush_uses()
    store._delete(a)  # evicted, expired or corrupt: the artifact is gone
    assert store.recently_used(5, kind="grasps") == [b]
    assert a not in store._recent_ids()  # and the index forgot it


def _reopen(store: ArtifactStore) -> ArtifactStore:
    """A second handle on the same store, as another process would open it."""
    from sqgrasp.store.redis_store import RedisStore

    if isinstance(store, RedisStore):
        return RedisStore(store.url, prefix=store.prefix)
    return open_store(store.url)
