"""The validated grasp set: checks on construction and its plain-array serialisation."""

from __future__ import annotations

import io

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_sampling import sample_candidates
from sqgrasp.core.grasp_set import GraspSet
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.superquadric import Superquadric


def make_set(n_valid: int = 3) -> GraspSet:
    sqs = [
        Superquadric((1.0, 1.0), (0.2, 0.1, 0.03), np.eye(4)),
        Superquadric((0.2, 0.2), (0.1, 0.3, 0.02), np.eye(4)),
    ]
    g, idx = sample_candidates(sqs, SPOT)
    valid = np.zeros(len(g), dtype=bool)
    valid[:n_valid] = True
    reason = np.where(valid, "ok", "collision")
    reason[-2:] = ["antipodal", "width"]
    return GraspSet(g, idx, valid, reason.tolist(), "spot")


def test_round_trip_is_exact() -> None:
    gs = make_set()
    back = GraspSet.from_bytes(gs.to_bytes())
    np.testing.assert_array_equal(back.object_from_grasp, gs.object_from_grasp)
    np.testing.assert_array_equal(back.superquadric_index, gs.superquadric_index)
    np.testing.assert_array_equal(back.valid, gs.valid)
    np.testing.assert_array_equal(back.reason, gs.reason)
    assert back.gripper == "spot" and len(back) == 100 and back.n_valid == 3
    assert back.reason_counts() == {"ok": 3, "collision": 95, "antipodal": 1, "width": 1}
    assert gs.to_bytes() == GraspSet.from_bytes(gs.to_bytes()).to_bytes()  # deterministic bytes


def test_empty_set_round_trips() -> None:
    gs = GraspSet(np.zeros((0, 4, 4)), np.zeros(0, np.int64), np.zeros(0, bool), [], "panda")
    back = GraspSet.from_bytes(gs.to_bytes())
    assert len(back) == 0 and back.n_valid == 0 and back.reason_counts() == {}


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("object_from_grasp", np.zeros((100, 3, 4)), "object_from_grasp"),
        ("object_from_grasp", np.full((100, 4, 4), np.nan), "non-finite"),
        ("superquadric_index", np.zeros(99, np.int64), "superquadric_index"),
        ("superquadric_index", np.zeros(100), "superquadric_index"),
        ("superquadric_index", -np.ones(100, np.int64), ">= 0"),
        ("valid", np.zeros(100, np.int64), "valid"),
        ("reason", ["ok"] * 99, "reason"),
        ("reason", ["collision"] * 100, "exactly for valid"),
    ],
)
def test_inconsistent_sets_are_rejected(field: str, value, match: str) -> None:
    gs = make_set()
    kw = {
        "object_from_grasp": gs.object_from_grasp,
        "superquadric_index": gs.superquadric_index,
        "valid": gs.valid,
        "reason": gs.reason,
        "gripper": gs.gripper,
        field: value,
    }
    with pytest.raises(InvalidInput, match=match):
        GraspSet(**kw)


def test_foreign_bytes_are_rejected() -> None:
    with pytest.raises(InvalidInput, match="not a serialised grasp set"):
        GraspSet.from_bytes(b"not an npz")
    buf = io.BytesIO()
    np.savez(buf, object_from_grasp=np.zeros((0, 4, 4)))
    with pytest.raises(InvalidInput, match="lack arrays"):
        GraspSet.from_bytes(buf.getvalue())
    gs = make_set()

    def npz(**changes: np.ndarray) -> bytes:
        """The set's own serialisation with these arrays replaced."""
        with np.load(io.BytesIO(gs.to_bytes())) as stored:
            arrays = {**stored, **changes}
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return buf.getvalue()

    with pytest.raises(InvalidInput, match="version 99"):
        GraspSet.from_bytes(npz(format_version=np.int64(99)))
    # A pickled object array is refused, not executed.
    with pytest.raises(InvalidInput):
        GraspSet.from_bytes(npz(reason=np.array(gs.reason, dtype=object)))
