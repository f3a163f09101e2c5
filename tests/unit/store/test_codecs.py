"""Payload codecs: exact round trips, no pickle, clear errors on garbage."""

from __future__ import annotations

import io

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_set import GraspSet
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.shapes import box_chair
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.core.transforms import matrix_from_pq
from sqgrasp.store import codecs


def test_mesh_round_trip_is_exact():
    m = box_chair()
    back = codecs.decode_mesh(codecs.encode_mesh(m))
    np.testing.assert_array_equal(back.vertices, m.vertices)
    np.testing.assert_array_equal(back.faces, m.faces)


def test_sdf_round_trip_is_exact():
    rng = np.random.default_rng(0)
    sdf = SDFGrid(
        values=rng.normal(size=(5, 6, 7)),
        origin=np.array([0.1, -0.2, 0.3]),
        spacing=0.01,
        truncation=0.05,
        info={"method": "test"},
    )
    back = codecs.decode_sdf(codecs.encode_sdf(sdf))
    np.testing.assert_array_equal(back.values, sdf.values)
    np.testing.assert_array_equal(back.origin, sdf.origin)
    assert (back.spacing, back.truncation, back.info) == (0.01, 0.05, {"method": "test"})


def test_truncated_sdf_compresses():
    values = np.full((64, 64, 64), 0.05)
    values[20:40, 20:40, 20:40] = -0.05
    payload = codecs.encode_sdf(
        SDFGrid(values=values, origin=np.zeros(3), spacing=0.01, truncation=0.05)
    )
    assert len(payload) < values.nbytes / 20


def test_superquadrics_round_trip_is_exact():
    sqs = [
        Superquadric(
            (0.3, 1.2), (0.1, 0.2, 0.3), matrix_from_pq([0.1, 0.2, 0.3], [0.5, 0.5, 0.5, 0.5])
        ),
        Superquadric((1.0, 1.0), (0.05, 0.05, 0.4), np.eye(4)),
    ]
    back = codecs.decode_superquadrics(codecs.encode_superquadrics(sqs))
    assert len(back) == 2
    for a, b in zip(sqs, back, strict=True):
        assert a.epsilon == b.epsilon and a.scale == b.scale
        np.testing.assert_array_equal(a.object_from_sq, b.object_from_sq)
    assert codecs.decode_superquadrics(codecs.encode_superquadrics([])) == []


def test_grasp_set_round_trip():
    gs = GraspSet(
        np.tile(np.eye(4), (3, 1, 1)),
        np.array([0, 1, 1]),
        np.array([True, False, True]),
        ["ok", "collision", "ok"],
        "spot",
    )
    back = codecs.decode_grasp_set(codecs.encode_grasp_set(gs))
    assert back.reason_counts() == {"ok": 2, "collision": 1} and back.gripper == "spot"


def test_images_round_trip():
    pose = matrix_from_pq([1, 2, 3], [1, 0, 0, 0])
    names, blobs, poses = codecs.decode_images(
        codecs.encode_images(["a.png", "b.png"], [b"\x89PNG1", b"xyz"], [pose, None])
    )
    assert names == ["a.png", "b.png"] and blobs == [b"\x89PNG1", b"xyz"]
    np.testing.assert_array_equal(poses[0], pose)
    assert poses[1] is None


def test_garbage_wrong_kind_and_pickles_are_rejected():
    with pytest.raises(InvalidInput, match="cannot be decoded"):
        codecs.decode_sdf(b"not an npz")
    with pytest.raises(InvalidInput, match="not a sdf artifact"):
        codecs.decode_sdf(codecs.encode_mesh(box_chair()))
    buf = io.BytesIO()
    np.savez(
        buf,
        __codec__=np.array("superquadrics/1"),
        epsilon=np.array([object()], dtype=object),
        scale=np.zeros((1, 3)),
        object_from_sq=np.zeros((1, 4, 4)),
    )
    with pytest.raises(InvalidInput):
        codecs.decode_superquadrics(buf.getvalue())
