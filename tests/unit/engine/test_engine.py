"""Engine semantics: never recompute what is stored, typed errors, jobs, the query cache."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from sqgrasp.core.constants import DEFAULT_RESOLUTION, MAX_K
from sqgrasp.core.errors import InvalidInput, NotFound
from sqgrasp.core.gripper import PANDA, SPOT
from sqgrasp.core.shapes import box_chair
from sqgrasp.engine import (
    INDEX_RECHECK_CLAIM_S,
    INDEX_REVALIDATE_S,
    BuildOptions,
    GraspPlanRecord,
    ImageInput,
    JobRecord,
    SQSetRecord,
)
from sqgrasp.store.keys import parse_id

R = 16  # SDF resolution for these tests: the fake pipeline is linear in R^3


def _pose(x: float) -> np.ndarray:
    t = np.eye(4)
    t[0, 3] = x
    return t


def _stored_ids(engine) -> set[str]:
    root = engine.store.root
    return {
        f"{p.parent.parent.parent.name}:sha256:{p.parent.name}" for p in root.rglob("meta.json")
    }


def test_upload_gives_a_content_id_and_stats(make_engine, chair_obj):
    e, _ = make_engine()
    rec = e.upload_mesh(chair_obj, "obj", 1.0)
    assert parse_id(rec.mesh_id)[0] == "mesh" and rec.artifact.kind == "mesh"
    assert rec.stats["faces"] == 72 and rec.stats["vertices"] > 0
    assert e.get_mesh(rec.mesh_id) == rec
    assert e.upload_mesh(chair_obj, "OBJ", 1.0).mesh_id == rec.mesh_id
    meta = e.store.metadata(rec.mesh_id)
    assert meta["params"]["scale"] == 1.0 and meta["stats"] == rec.stats


def test_a_scaled_upload_is_a_different_mesh(make_engine, chair_obj):
    e, _ = make_engine()
    a = e.upload_mesh(chair_obj, "obj", 1.0)
    b = e.upload_mesh(chair_obj, "obj", 0.5)
    assert a.mesh_id != b.mesh_id
    assert b.stats["extent_max"] == pytest.approx(a.stats["extent_max"] / 2)


@pytest.mark.parametrize(
    "data, ftype, scale, match",
    [
        (b"this is not a mesh", "obj", 1.0, "no"),
        (b"", "obj", 1.0, "empty"),
        (b"v 0 0 0\n", "xyz", 1.0, "format"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "obj", -1.0, "scale"),
    ],
)
def test_bad_uploads_raise_invalid_input_and_store_nothing(make_engine, data, ftype, scale, match):
    e, _ = make_engine()
    with pytest.raises(InvalidInput, match=match):
        e.upload_mesh(data, ftype, scale)
    assert _stored_ids(e) == set()


def test_decompose_computes_once_and_a_second_engine_computes_nothing(make_engine, chair_obj):
    e1, p1 = make_engine()
    mid = e1.upload_mesh(chair_obj, "obj").mesh_id
    rec = e1.decompose(mid, resolution=R)
    assert isinstance(rec, SQSetRecord) and len(rec.superquadrics) == 1 and 0.5 < rec.iou <= 1
    assert p1.calls == {"build_sdf": 1, "decompose_sdf": 1}
    again = e1.decompose(mid, resolution=R)
    assert again.artifact == rec.artifact and p1.calls["decompose_sdf"] == 1
    e2, p2 = make_engine()  # another process on the same store
    rec2 = e2.decompose(mid, resolution=R)
    assert rec2.artifact == rec.artifact and rec2.seconds == rec.seconds
    np.testing.assert_array_equal(
        rec2.superquadrics[0].object_from_sq, rec.superquadrics[0].object_from_sq
    )
    assert sum(p2.calls.values()) == 0


def test_artifacts_carry_provenance(make_engine, chair_obj):
    e, _ = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    rec = e.decompose(mid, resolution=R)
    meta = e.store.metadata(rec.artifact.id)
    assert meta["inputs"] == [e.sdf_id(mid, R)]
    assert meta["params"] == {
        "mp": {"iterations": 3},
        "refine": {"rounds": 1},
        "thin": {"enabled": True},
        "resolution": R,
    }
    assert meta["versions"] == {"sdf": "1", "mp": "1", "grasps": "1"}
    assert meta["iou"] == rec.iou and meta["mesh_id"] == mid and meta["seconds"] >= 0
    # Coverage is reported with the set and read back with it.
    assert meta["coverage"] == rec.coverage and 0.0 <= rec.coverage["surface"] <= 1.0
    assert e.get_superquadrics(mid, resolution=R).coverage == rec.coverage
    assert e.store.metadata(e.sdf_id(mid, R))["inputs"] == [mid]


def test_resolution_and_algorithm_version_are_part_of_the_key(make_engine, chair_obj):
    e, p = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    a = e.superquadrics_id(mid, R)
    assert e.superquadrics_id(mid, R + 1) != a
    p.ALGORITHM_VERSIONS = {**p.ALGORITHM_VERSIONS, "sdf": "2"}
    assert e.superquadrics_id(mid, R) != a  # a new SDF version renames everything downstream


def test_corrupt_superquadrics_are_recomputed_from_the_stored_sdf(make_engine, chair_obj):
    e, p = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    rec = e.decompose(mid, resolution=R)
    (e.store.path_of(rec.artifact.id) / "payload.bin").write_bytes(b"bit rot")
    rec2 = e.decompose(mid, resolution=R)
    assert rec2.artifact.id == rec.artifact.id
    assert p.calls == {"build_sdf": 1, "decompose_sdf": 2}


def test_get_superquadrics_before_and_after(make_engine, chair_obj):
    e, _ = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    with pytest.raises(NotFound, match="not computed"):
        e.get_superquadrics(mid, R)
    e.decompose(mid, resolution=R)
    assert len(e.get_superquadrics(mid, R).superquadrics) == 1


def test_unknown_and_malformed_ids(make_engine):
    e, _ = make_engine()
    missing = "mesh:sha256:" + "0" * 64
    with pytest.raises(NotFound, match="upload it first"):
        e.get_mesh(missing)
    with pytest.raises(NotFound):
        e.decompose(missing, resolution=R)
    with pytest.raises(NotFound):
        e.plan_grasps(missing, SPOT, resolution=R)
    with pytest.raises(InvalidInput, match="not an artifact id"):
        e.get_mesh("chair.obj")
    with pytest.raises(InvalidInput, match="not a mesh id"):
        e.get_mesh("sdf:sha256:" + "0" * 64)
    with pytest.raises(NotFound):
        e.get_job("decompose-" + "0" * 32)


def test_bad_resolution(make_engine, chair_obj):
    e, _ = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    with pytest.raises(InvalidInput, match="resolution"):
        e.decompose(mid, resolution=4)
    with pytest.raises(InvalidInput, match="resolution"):
        e.decompose(mid, resolution=32.5)


def test_plan_grasps_record_and_reuse(make_engine, chair_obj):
    e, p = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    rec = e.plan_grasps(mid, SPOT, resolution=R)
    assert isinstance(rec, GraspPlanRecord)
    assert (rec.candidates, rec.valid, rec.rejected, rec.superquadrics) == (
        4,
        2,
        {"collision": 2},
        1,
    )
    assert rec.grasp_set_id == rec.artifact.id and rec.object_id == mid
    assert e.plan_grasps(mid, SPOT, resolution=R).grasp_set_id == rec.grasp_set_id
    assert p.calls["plan_grasps"] == 1 and p.calls["decompose_sdf"] == 1
    other = e.plan_grasps(mid, PANDA, resolution=R)
    assert other.grasp_set_id != rec.grasp_set_id
    assert p.calls["plan_grasps"] == 2 and p.calls["decompose_sdf"] == 1  # SQs shared by grippers
    assert e.store.metadata(rec.grasp_set_id)["inputs"][2] == e.superquadrics_id(mid, R)


def test_nearest_grasps_plans_once_and_caches_the_index(make_engine, chair_obj):
    e, p = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    e.decompose(mid)  # default resolution (100) is what nearest_grasps uses
    res = e.nearest_grasps(mid, _pose(0.0), k=5)
    assert 1 <= len(res.grasps) <= 2 and res.superquadrics_tried == [0]
    d = [g.translation_distance for g in res.grasps]
    assert d == sorted(d)
    for x in (0.1, 0.2, 0.3):
        e.nearest_grasps(mid, _pose(x), k=1)
    assert p.calls["plan_grasps"] == 1 and p.calls["make_query_index"] == 1
    e2, p2 = make_engine()
    e2.nearest_grasps(mid, _pose(0.0), k=1)
    assert p2.calls == {"make_query_index": 1}  # only the in-memory index is rebuilt


def test_a_due_index_recheck_is_claimed_by_one_caller(make_engine, chair_obj, monkeypatch):
    """loaded_index (what the event loop asks): when the re-check against the store is due,
    the first caller gets None (its query goes to a thread, which checks), the others the
    index until that check is done; a claim with no check after it expires; a check that
    finds the grasp set gone drops the index for every caller."""
    e, _ = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    e.decompose(mid)
    e.nearest_grasps(mid, _pose(0.0), k=1)
    cached = e._indexes.get(e.grasp_set_id(mid, SPOT, DEFAULT_RESOLUTION))
    assert e.loaded_index(mid) is cached.index

    def wait(seconds: float) -> None:  # as if ``seconds`` passed
        cached.checked_at -= seconds
        cached.claimed_at -= seconds

    wait(INDEX_REVALIDATE_S)  # the re-check is due
    assert e.loaded_index(mid) is None  # claimed
    assert all(e.loaded_index(mid) is cached.index for _ in range(5))
    e.nearest_grasps(mid, _pose(0.1), k=1)  # the claimant's query, on its thread: checks
    assert time.monotonic() - cached.checked_at < INDEX_REVALIDATE_S
    assert e.loaded_index(mid) is cached.index
    wait(INDEX_REVALIDATE_S)
    assert e.loaded_index(mid) is None
    assert e.loaded_index(mid) is cached.index
    wait(INDEX_RECHECK_CLAIM_S)  # the claimant never checked
    assert e.loaded_index(mid) is None  # claimed again
    assert e.loaded_index(mid) is cached.index
    gs_id = e.grasp_set_id(mid, SPOT, DEFAULT_RESOLUTION)
    monkeypatch.setattr(e.store, "exists", lambda artifact_id: artifact_id != gs_id)  # lost
    wait(INDEX_REVALIDATE_S)
    assert e.loaded_index(mid) is None  # claimed
    assert e._still_stored(mid, gs_id) is None  # the claimant's check drops the index
    assert e.loaded_index(mid) is None and e.loaded_index(mid) is None


def test_index_cache_is_bounded(make_engine, chair_obj):
    e, p = make_engine()  # nearest_cache_size=2 in the fixture settings
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    e.decompose(mid)
    for g in (SPOT, PANDA, SPOT):
        e.nearest_grasps(mid, _pose(0.0), gripper=g)
    assert p.calls["make_query_index"] == 2  # LRU now: PANDA, SPOT
    e.nearest_grasps(
        mid, _pose(0.0), gripper=replace(SPOT, name="wide", opening=0.12)
    )  # evicts PANDA
    e.nearest_grasps(mid, _pose(0.0), gripper=SPOT)
    assert p.calls["make_query_index"] == 3
    e.nearest_grasps(mid, _pose(0.0), gripper=PANDA)
    assert p.calls["make_query_index"] == 4 and len(e._indexes) == 2


@pytest.mark.parametrize(
    "pose, k, match",
    [
        (np.eye(3), 5, "shape"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), 5, "rigid"),
        (np.full((4, 4), np.nan), 5, "finite"),
        (np.eye(4), 0, "k must be"),
        (np.eye(4), 2.5, "k must be"),
        (np.eye(4), MAX_K + 1, r"k must be an integer in \[1, 100\]"),  # the wire's limit too
    ],
)
def test_nearest_grasps_rejects_bad_requests(make_engine, chair_obj, pose, k, match):
    e, _ = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    with pytest.raises(InvalidInput, match=match):
        e.nearest_grasps(mid, pose, k=k)


def test_decompose_as_job_then_cached_record(make_engine, chair_obj):
    e, p = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    job = e.decompose(mid, resolution=R, as_job=True)
    assert isinstance(job, JobRecord) and job.kind == "decompose"
    assert e.decompose(mid, resolution=R, as_job=True).id == job.id  # shared while pending
    final = list(e.watch_job(job.id, timeout=10))[-1]
    assert final.state == "succeeded" and final.progress == 1.0
    assert final.result.id == e.superquadrics_id(mid, R)
    assert isinstance(e.decompose(mid, resolution=R, as_job=True), SQSetRecord)
    assert p.calls["decompose_sdf"] == 1
    assert e.get_job(job.id) == final


def test_plan_as_job_reports_progress_across_both_steps(make_engine, chair_obj):
    e, _ = make_engine()
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    job = e.plan_grasps(mid, SPOT, as_job=True, resolution=R)
    seen = list(e.watch_job(job.id, timeout=10))
    assert seen[-1].state == "succeeded" and seen[-1].result.kind == "grasps"
    assert [r.progress for r in seen] == sorted(r.progress for r in seen)


def _png(seed: int, size: tuple[int, int] = (16, 12)) -> bytes:
    import io

    from PIL import Image

    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 255, size=(size[1], size[0], 3), dtype=np.uint8)).save(
        buf, format="PNG"
    )
    return buf.getvalue()


INTRINSICS = {"width": 16, "height": 12, "fx": 20.0, "fy": 20.0, "cx": 8.0, "cy": 6.0}


def test_build_model_runs_the_builder_once_and_stores_its_mesh(make_engine):
    calls = []

    def builder(images, options, progress):
        calls.append((len(images), options.iterations))
        progress(0.5, "half way")
        return box_chair(), {"views": np.int64(len(images))}

    e, _ = make_engine(model_builder=builder)
    images = [ImageInput(f"v{i}.png", _png(i)) for i in range(3)]
    job = e.build_model(images, BuildOptions(intrinsics=INTRINSICS, iterations=7))
    assert job.kind == "build_model"
    final = list(e.watch_job(job.id, timeout=10))[-1]
    assert final.state == "succeeded" and final.result.kind == "mesh", final
    assert e.get_mesh(final.result.id).stats["faces"] == 72
    assert calls == [(3, 7)]
    ids = _stored_ids(e)
    assert any(i.startswith("images:") for i in ids) and any(i.startswith("model:") for i in ids)
    # The same images and options again: a new job (the first one is done) that computes nothing.
    again = list(
        e.watch_job(
            e.build_model(images, BuildOptions(intrinsics=INTRINSICS, iterations=7)).id,
            timeout=10,
        )
    )[-1]
    assert again.result == final.result and calls == [(3, 7)]


@pytest.mark.parametrize(
    ("images", "options", "match"),
    [
        ([], {"intrinsics": INTRINSICS}, "3..400 images"),
        ([("a.png", b"x")] * 3, {"intrinsics": INTRINSICS}, "duplicate name"),
        ([("a.png", b""), ("b.png", b"x"), ("c.png", b"x")], {"intrinsics": INTRINSICS}, "empty"),
        (
            [("a.png", b"\x89PNG..."), ("b.png", b"x"), ("c.png", b"x")],
            {"intrinsics": INTRINSICS},
            "not a PNG",
        ),
        ("pngs", {}, "intrinsics: required"),
        ("pngs", {"intrinsics": {**INTRINSICS, "width": 20}}, "16x12 px, the intrinsics say 20x12"),
        ("pngs", {"intrinsics": {**INTRINSICS, "fx": 0.0}}, "focal"),
        ("pngs", {"intrinsics": INTRINSICS, "metres_per_unit": -1.0}, "metres_per_unit"),
    ],
)
def test_build_model_rejects_bad_requests_storing_nothing(make_engine, images, options, match):
    e, _ = make_engine()
    if images == "pngs":
        images = [(f"v{i}.png", _png(i)) for i in range(3)]
    with pytest.raises(InvalidInput, match=match):
        e.build_model([ImageInput(n, d) for n, d in images], BuildOptions(**options))
    assert _stored_ids(e) == set()


def test_build_model_failure_in_the_job_is_reported(make_engine):
    def builder(images, options, progress):
        raise InvalidInput("the radiance field has no opaque region")

    e, _ = make_engine(model_builder=builder)
    job = e.build_model(
        [ImageInput(f"v{i}.png", _png(i)) for i in range(3)],
        BuildOptions(intrinsics=INTRINSICS),
    )
    final = list(e.watch_job(job.id, timeout=10))[-1]
    assert final.state == "failed" and "no opaque region" in final.message
    assert not any(i.startswith("model:") for i in _stored_ids(e))


def test_big_meshes_become_jobs_and_queries_wait_for_them(settings, make_engine, chair_obj):
    from sqgrasp.core.errors import FailedPrecondition

    small_limit = settings.model_copy(update={"inline_face_limit": 50})  # the chair has 72 faces
    e, _ = make_engine(with_settings=small_limit)
    mid = e.upload_mesh(chair_obj, "obj").mesh_id
    with pytest.raises(FailedPrecondition, match="being planned as job plan-"):
        e.nearest_grasps(mid, _pose(0.5), k=1, resolution=R)
    job = e.decompose(mid, resolution=R)  # inline asked, a job given
    assert isinstance(job, JobRecord) and job.kind == "decompose"
    plan_job = e.plan_grasps(mid, SPOT, resolution=R)
    assert isinstance(plan_job, JobRecord)
    assert list(e.watch_job(plan_job.id, timeout=10))[-1].state == "succeeded"
    assert isinstance(e.plan_grasps(mid, SPOT, resolution=R), GraspPlanRecord)  # stored: inline now
    assert e.nearest_grasps(mid, _pose(0.5), k=1, resolution=R).grasps


def test_execute_rejects_unknown_kinds(make_engine):
    e, _ = make_engine()
    with pytest.raises(InvalidInput, match="unknown job kind"):
        e.execute("train", {}, lambda f, m: None)
    assert e.ready()
