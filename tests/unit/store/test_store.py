"""ArtifactStore behaviour, identical on both backends (see conftest: local dir and Redis)."""

from __future__ import annotations

import hashlib
import json
import threading
import time

import pytest
import redis

from sqgrasp.core.errors import InvalidInput, NotFound, ResourceExhausted, Unavailable
from sqgrasp.store import CorruptArtifact, artifact_id, open_store
from sqgrasp.store.local import LocalStore
from sqgrasp.store.redis_store import RedisStore

MESH = "mesh:sha256:" + "ab" * 32
SDF = artifact_id("sdf", [MESH], {"resolution": 32}, "sdf-1")


def test_put_then_get_returns_payload_and_full_metadata(store):
    t0 = time.time()
    ref = store.put_if_absent(
        SDF,
        b"\x00\x01payload",
        {
            "inputs": [MESH],
            "params": {"resolution": 32},
            "versions": {"sdf": "1"},
            "seconds": 1.5,
            "note": "x",
        },
    )
    assert (ref.id, ref.kind, ref.size_bytes) == (SDF, "sdf", 9)
    assert store.get(SDF) == b"\x00\x01payload"
    assert store.exists(SDF)
    meta = store.metadata(SDF)
    assert meta["kind"] == "sdf" and meta["id"] == SDF
    assert meta["inputs"] == [MESH] and meta["params"] == {"resolution": 32}
    assert meta["versions"] == {"sdf": "1"} and meta["seconds"] == 1.5 and meta["note"] == "x"
    assert meta["size"] == 9
    assert meta["sha256"] == hashlib.sha256(b"\x00\x01payload").hexdigest()
    assert t0 - 1 <= meta["created"] <= time.time() + 1
    assert store.ref(SDF) == ref


def test_put_if_absent_keeps_the_first_version(store):
    store.put_if_absent(SDF, b"first", {"seconds": 1.0})
    ref = store.put_if_absent(SDF, b"second!", {"seconds": 2.0})
    assert store.get(SDF) == b"first"
    assert store.metadata(SDF)["seconds"] == 1.0
    assert ref.id == SDF


def test_missing_and_malformed_ids(store):
    assert not store.exists(SDF)
    with pytest.raises(NotFound, match="not found"):
        store.get(SDF)
    with pytest.raises(NotFound):
        store.metadata(SDF)
    with pytest.raises(InvalidInput, match="not an artifact id"):
        store.get("../../etc/passwd")
    with pytest.raises(InvalidInput):
        store.put_if_absent("sdf:sha256:xyz", b"x", {})


def test_corrupt_payload_is_reported_missing_removed_and_can_be_rewritten(store, corrupt):
    store.put_if_absent(SDF, b"good bytes", {})
    corrupt(store, SDF, b"bad bytes!")
    with pytest.raises(CorruptArtifact, match="corrupt"):
        store.get(SDF)
    assert not store.exists(SDF)  # removed so the caller recomputes
    with pytest.raises(NotFound):
        store.get(SDF)
    store.put_if_absent(SDF, b"good bytes", {})
    assert store.get(SDF) == b"good bytes"


def test_corruption_is_a_not_found(store, corrupt):
    store.put_if_absent(SDF, b"abc", {})
    corrupt(store, SDF, b"abd")
    with pytest.raises(NotFound):  # callers that catch NotFound recompute
        store.get(SDF)


def test_size_limit_raises_and_stores_nothing(store):
    too_big = b"x" * (store.max_artifact_bytes + 1)
    with pytest.raises(ResourceExhausted, match=str(store.max_artifact_bytes)):
        store.put_if_absent(SDF, too_big, {})
    assert not store.exists(SDF)


def test_concurrent_writers_leave_one_consistent_artifact(store):
    """Eight writers race with different payloads: exactly one payload+metadata pair wins."""
    barrier = threading.Barrier(8)
    errors: list[BaseException] = []

    def write(i: int) -> None:
        try:
            barrier.wait()
            store.put_if_absent(SDF, f"payload-{i}".encode() * 1000, {"writer": i})
        except BaseException as err:  # surfaced below
            errors.append(err)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    winner = store.metadata(SDF)["writer"]
    assert store.get(SDF) == f"payload-{winner}".encode() * 1000  # hash matches: not mixed


def test_ping(store):
    assert store.ping()


def test_local_store_leaves_no_temporary_directories(tmp_path, corrupt):
    s = LocalStore(tmp_path)
    s.put_if_absent(SDF, b"a", {})
    s.put_if_absent(SDF, b"b", {})
    corrupt(s, SDF, b"c")
    with pytest.raises(CorruptArtifact):
        s.get(SDF)
    leftovers = [p for p in tmp_path.rglob("*") if "-tmp-" in p.name or "-del-" in p.name]
    assert leftovers == []


def test_redis_store_rejects_a_decoding_client(redis_url):
    with pytest.raises(ValueError, match="decode_responses=False"):
        RedisStore(redis_url, client=redis.Redis.from_url(redis_url, decode_responses=True))


def test_redis_store_unreachable_ping_is_false_and_reads_are_unavailable():
    s = RedisStore("redis://:hunter2-secret@127.0.0.1:1/0")
    assert s.ping() is False
    for call in (s.get, s.exists, s.metadata, lambda i: s.put_if_absent(i, b"x", {})):
        with pytest.raises(Unavailable, match=r"artifact store unavailable .*ConnectionError") as e:
            call(SDF)
        assert "hunter2" not in str(e.value)  # the URL's password never reaches a message


def test_tampered_metadata_is_detected_dropped_and_reported_missing(tmp_path, redis_url, caplog):
    """Edited metadata that is still valid JSON fails its own hash on every read path."""
    for s in (LocalStore(tmp_path / "s"), RedisStore(redis_url, prefix="test:tamper")):
        for read in (s.get, s.metadata, s.exists):
            s.put_if_absent(SDF, b"payload", {"iou": 0.9})
            meta = s.metadata(SDF)
            meta["iou"] = 0.99
            if isinstance(s, LocalStore):
                (s.path_of(SDF) / "meta.json").write_text(json.dumps(meta))
            else:
                s.client.hset(s.key(SDF), "meta", json.dumps(meta))
            caplog.clear()
            if read == s.exists:
                assert s.exists(SDF) is False
            else:
                with pytest.raises(CorruptArtifact, match="metadata sha256"):
                    read(SDF)
            assert "corrupt" in caplog.text
            assert not s.exists(SDF)  # dropped: the next put stores a fresh copy
            s.put_if_absent(SDF, b"payload", {"iou": 0.9})
            assert s.metadata(SDF)["iou"] == 0.9
            s._delete(SDF)


def test_redis_ttl_applies_to_the_artifact(redis_url):
    s = RedisStore(redis_url, ttl_s=100, prefix="test:ttl")
    s.put_if_absent(SDF, b"x", {})
    assert 0 < s.client.ttl(s.key(SDF)) <= 100
    s.client.delete(s.key(SDF))


def test_open_store_dispatches_on_the_url(tmp_path, redis_url):
    assert isinstance(open_store(str(tmp_path / "d")), LocalStore)
    assert isinstance(open_store(redis_url), RedisStore)
    with pytest.raises(ValueError, match="max_artifact_bytes"):
        open_store(str(tmp_path), max_artifact_bytes=0)
