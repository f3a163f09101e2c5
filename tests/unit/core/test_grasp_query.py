"""Nearest valid grasps to a gripper pose (paper Sec. IV-C, last paragraph), known answers.

The grasp sets are built from hand-made superquadrics (sampled by ``sample_candidates``)
with validity chosen by the test, so each answer can be worked out independently.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_query import DEFAULT_ROTATION_WEIGHT_M_PER_RAD, NearestGraspIndex
from sqgrasp.core.grasp_sampling import SamplingParams, sample_candidates
from sqgrasp.core.grasp_set import GraspSet
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.core.transforms import ROLL_180_ABOUT_X, grasp_rotation_distance, matrix_from_pq

W = DEFAULT_ROTATION_WEIGHT_M_PER_RAD


def translated(xyz) -> np.ndarray:
    return matrix_from_pq(xyz, [1.0, 0.0, 0.0, 0.0])


def chair_like_sqs() -> list[Superquadric]:
    """A seat slab, two legs and a backrest, roughly a chair, in metres."""
    return [
        Superquadric((0.2, 0.2), (0.22, 0.22, 0.02), translated([0, 0, 0.45])),  # seat
        Superquadric((0.2, 1.0), (0.02, 0.02, 0.22), translated([0.2, 0.2, 0.22])),  # leg
        Superquadric((0.2, 1.0), (0.02, 0.02, 0.22), translated([-0.2, 0.2, 0.22])),  # leg
        Superquadric((0.2, 0.2), (0.02, 0.22, 0.2), translated([-0.2, 0, 0.67])),  # back
    ]


def grasp_set(sqs: list[Superquadric], valid_rule=None) -> GraspSet:
    # 50 candidates on each plane: the counts below are written for that.
    g, idx = sample_candidates(sqs, SPOT, SamplingParams(per_sq=50, second_plane_per_sq=50))
    valid = np.ones(len(g), dtype=bool) if valid_rule is None else valid_rule(g, idx)
    return GraspSet(g, idx, valid, np.where(valid, "ok", "collision"), "spot")


def surface_distance(reason: str) -> float:
    """The SQ surface distance [m] a NearestGrasp's reason states."""
    m = re.search(r"([0-9.]+) m from the gripper to its surface", reason)
    assert m, reason
    return float(m.group(1))


def every_other(g: np.ndarray, idx: np.ndarray) -> np.ndarray:
    return np.arange(len(g)) % 2 == 0


def brute_force(gs: GraspSet, sq_ids: list[int], pose: np.ndarray, w: float = W) -> np.ndarray:
    """Scores of the valid grasps on the given SQs, and their indices, best first."""
    rows = np.flatnonzero(gs.valid & np.isin(gs.superquadric_index, sq_ids))
    t = np.linalg.norm(gs.object_from_grasp[rows, :3, 3] - pose[:3, 3], axis=1)
    r = grasp_rotation_distance(pose[:3, :3], gs.object_from_grasp[rows, :3, :3])
    s = t + w * r
    order = np.argsort(s, kind="stable")
    return rows[order], s[order]


@pytest.fixture(scope="module")
def sqs() -> list[Superquadric]:
    return chair_like_sqs()


@pytest.fixture(scope="module")
def gs(sqs: list[Superquadric]) -> GraspSet:
    return grasp_set(sqs, every_other)


@pytest.fixture(scope="module")
def index(gs: GraspSet, sqs: list[Superquadric]) -> NearestGraspIndex:
    return NearestGraspIndex(gs, sqs)


# ---------------------------------------------------------------- known answers


def test_gripper_exactly_at_a_valid_grasp_gets_it_first_at_zero_distance(
    gs: GraspSet, index: NearestGraspIndex
) -> None:
    for i in np.flatnonzero(gs.valid)[::17]:
        ans = index.query(gs.object_from_grasp[i], k=3)
        first = ans.grasps[0]
        np.testing.assert_array_equal(first.object_from_grasp, gs.object_from_grasp[i])
        assert first.superquadric_index == gs.superquadric_index[i]
        assert first.translation_distance == 0.0
        assert first.rotation_distance == pytest.approx(0.0, abs=1e-7)
        assert first.score == pytest.approx(0.0, abs=1e-7)
        assert ans.superquadrics_tried[0] == gs.superquadric_index[i]


def test_rolled_180_degrees_is_the_same_grasp(gs: GraspSet, index: NearestGraspIndex) -> None:
    i = int(np.flatnonzero(gs.valid)[40])
    rolled = gs.object_from_grasp[i].copy()
    rolled[:3, :3] = rolled[:3, :3] @ ROLL_180_ABOUT_X
    first = index.query(rolled, k=1).grasps[0]
    np.testing.assert_array_equal(first.object_from_grasp, gs.object_from_grasp[i])
    assert first.translation_distance == 0.0 and first.rotation_distance == pytest.approx(
        0.0, abs=1e-7
    )
    # ... and a 90 degree roll is 90 degrees away from it.
    quarter = gs.object_from_grasp[i].copy()
    quarter[:3, :3] = (
        quarter[:3, :3]
        @ matrix_from_pq([0, 0, 0], [np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0])[:3, :3]
    )
    got = [
        g
        for g in index.query(quarter, k=200, rotation_weight=0.0).grasps
        if np.array_equal(g.object_from_grasp, gs.object_from_grasp[i])
    ]
    assert got and np.degrees(got[0].rotation_distance) == pytest.approx(90.0, abs=1e-6)


def test_invalid_grasps_are_never_returned(gs: GraspSet, index: NearestGraspIndex) -> None:
    invalid = np.flatnonzero(~gs.valid)
    for i in invalid[::23]:
        ans = index.query(gs.object_from_grasp[i], k=5)
        assert len(ans.grasps) == 5
        for g in ans.grasps:
            j = np.flatnonzero((gs.object_from_grasp == g.object_from_grasp).all(axis=(1, 2)))
            assert len(j) == 1 and gs.valid[j[0]]
            assert g.translation_distance > 0.0


def test_ranking_equals_brute_force_on_the_tried_sqs(
    gs: GraspSet, index: NearestGraspIndex
) -> None:
    rng = np.random.default_rng(0)
    for _ in range(30):
        pose = matrix_from_pq(rng.normal([0, 0, 0.4], 0.6), rng.normal(size=4))
        for k in (1, 5, 40):
            ans = index.query(pose, k=k)
            rows, scores = brute_force(gs, ans.superquadrics_tried, pose)
            assert len(ans.grasps) == min(k, len(rows))
            np.testing.assert_allclose([g.score for g in ans.grasps], scores[:k], atol=1e-12)
            for g in ans.grasps:
                assert g.score == pytest.approx(g.translation_distance + W * g.rotation_distance)
                assert g.translation_distance == pytest.approx(
                    np.linalg.norm(g.object_from_grasp[:3, 3] - pose[:3, 3])
                )
                assert 0.0 <= g.rotation_distance <= np.pi
                assert g.superquadric_index in ans.superquadrics_tried
                assert f"SQ {g.superquadric_index}" in g.reason


def test_sqs_are_taken_by_surface_distance_until_k_valid(
    gs: GraspSet, index: NearestGraspIndex
) -> None:
    """Beside the front-right leg, below the seat: that leg first (its surface is 5 cm away),
    then the seat (21.6 cm), then the other leg (45 cm). The leg has 50 valid grasps (two
    planes, every other one valid), so k = 50 stays on it and k = 51 takes the seat too."""
    assert np.bincount(gs.superquadric_index[gs.valid]).tolist() == [25, 50, 50, 25]
    pose = translated([0.27, 0.2, 0.22])
    ans = index.query(pose, k=50)
    assert ans.superquadrics_tried == [1] and len(ans.grasps) == 50
    assert all(g.superquadric_index == 1 for g in ans.grasps)
    ans = index.query(pose, k=51)
    assert ans.superquadrics_tried == [1, 0] and len(ans.grasps) == 51
    ans = index.query(pose, k=76)
    assert ans.superquadrics_tried == [1, 0, 2] and len(ans.grasps) == 76
    seat = next(g.reason for g in ans.grasps if g.superquadric_index == 0)
    # A box-like SQ's edge is rounded, so a little farther than the box edge's 21.6 cm.
    assert surface_distance(seat) == pytest.approx(np.hypot(0.05, 0.21), abs=1e-2)


def test_surface_order_differs_from_centre_order() -> None:
    """A long slab whose end is 8 cm from the gripper but whose centre is 0.8 m away is tried
    before a small box whose centre is 0.25 m away (the reference's centre order would not)."""
    slab = Superquadric((0.1, 0.1), (0.7, 0.1, 0.02), translated([0.8, 0, 0]))
    small = Superquadric((0.1, 0.1), (0.06, 0.06, 0.02), translated([0, 0.25, 0]))
    sqs = [small, slab]
    index = NearestGraspIndex(grasp_set(sqs), sqs)
    ans = index.query(translated([0.02, 0.0, 0.0]), k=1)
    assert ans.superquadrics_tried == [1]
    assert surface_distance(ans.grasps[0].reason) == pytest.approx(0.08, abs=5e-3)


def test_sqs_without_valid_grasps_are_skipped(sqs: list[Superquadric]) -> None:
    gs = grasp_set(sqs, lambda g, idx: idx != 1)  # the near leg has none
    index = NearestGraspIndex(gs, sqs)
    ans = index.query(translated([0.27, 0.2, 0.22]), k=5)
    assert 1 not in ans.superquadrics_tried and ans.superquadrics_tried[0] == 0
    assert index.has_valid.tolist() == [True, False, True, True]


def test_rotation_weight(gs: GraspSet, index: NearestGraspIndex) -> None:
    pose = matrix_from_pq([0.3, 0.3, 0.5], [0.9, 0.1, 0.3, 0.2])
    pure_t = index.query(pose, k=10, rotation_weight=0.0)
    t = [g.translation_distance for g in pure_t.grasps]
    assert t == sorted(t) and all(g.score == g.translation_distance for g in pure_t.grasps)
    heavy = index.query(pose, k=10, rotation_weight=100.0)
    r = [g.rotation_distance for g in heavy.grasps]
    assert r == sorted(r)
    assert index.query(pose, k=10).grasps[0].score == pytest.approx(
        index.query(pose, k=10, rotation_weight=W).grasps[0].score
    )


def test_k_larger_than_the_set_returns_every_valid_grasp(
    gs: GraspSet, index: NearestGraspIndex
) -> None:
    ans = index.query(translated([1.0, 1.0, 1.0]), k=10_000)
    assert len(ans.grasps) == gs.n_valid == index.n_valid
    assert sorted(ans.superquadrics_tried) == [0, 1, 2, 3]
    s = [g.score for g in ans.grasps]
    assert s == sorted(s)


def test_world_pose_with_object_pose(gs: GraspSet, index: NearestGraspIndex) -> None:
    world_from_object = matrix_from_pq([2.0, -1.0, 0.1], [0.8, 0.0, 0.0, 0.6])
    object_from_gripper = matrix_from_pq([0.25, 0.1, 0.3], [0.7, 0.7, 0.1, 0.0])
    a = index.query(object_from_gripper, k=5)
    b = index.query_in_world(world_from_object @ object_from_gripper, world_from_object, k=5)
    assert a.superquadrics_tried == b.superquadrics_tried
    for ga, gb in zip(a.grasps, b.grasps, strict=True):
        np.testing.assert_array_equal(ga.object_from_grasp, gb.object_from_grasp)
        assert ga.score == pytest.approx(gb.score, abs=1e-9)


def test_deterministic(gs: GraspSet, sqs: list[Superquadric], index: NearestGraspIndex) -> None:
    fresh = NearestGraspIndex(GraspSet.from_bytes(gs.to_bytes()), sqs)
    rng = np.random.default_rng(5)
    for _ in range(10):
        pose = matrix_from_pq(rng.normal([0, 0, 0.4], 0.5), rng.normal(size=4))
        a, b = index.query(pose, k=7), fresh.query(pose, k=7)
        assert a.superquadrics_tried == b.superquadrics_tried
        assert [g.reason for g in a.grasps] == [g.reason for g in b.grasps]
        for ga, gb in zip(a.grasps, b.grasps, strict=True):
            np.testing.assert_array_equal(ga.object_from_grasp, gb.object_from_grasp)
            assert (ga.translation_distance, ga.rotation_distance) == (
                gb.translation_distance,
                gb.rotation_distance,
            )


def test_answers_do_not_alias_the_index(index: NearestGraspIndex) -> None:
    pose = translated([0.3, 0.0, 0.45])
    first = index.query(pose, k=1).grasps[0]
    first.object_from_grasp[:] = 0.0
    assert index.query(pose, k=1).grasps[0].object_from_grasp[3, 3] == 1.0


# ---------------------------------------------------------------- empty sets, bad input


def test_empty_sets_answer_nothing(sqs: list[Superquadric]) -> None:
    none_valid = NearestGraspIndex(grasp_set(sqs, lambda g, idx: np.zeros(len(g), bool)), sqs)
    ans = none_valid.query(np.eye(4), k=5)
    assert ans.grasps == [] and ans.superquadrics_tried == [] and none_valid.n_valid == 0
    empty = GraspSet(np.zeros((0, 4, 4)), np.zeros(0, np.int64), np.zeros(0, bool), [], "spot")
    for s in (sqs, []):
        ans = NearestGraspIndex(empty, s).query(np.eye(4))
        assert ans.grasps == [] and ans.superquadrics_tried == []


def test_set_referring_to_missing_sqs_is_rejected(gs: GraspSet, sqs: list[Superquadric]) -> None:
    with pytest.raises(InvalidInput, match="refers to SQ 3"):
        NearestGraspIndex(gs, sqs[:3])


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"k": 0}, "k must"),
        ({"k": 1.5}, "k must"),
        ({"k": True}, "k must"),
        ({"k": "3"}, "k must"),
        ({"rotation_weight": -1.0}, "rotation_weight"),
        ({"rotation_weight": float("nan")}, "rotation_weight"),
    ],
)
def test_bad_arguments_raise(index: NearestGraspIndex, kw: dict, match: str) -> None:
    with pytest.raises(InvalidInput, match=match):
        index.query(np.eye(4), **kw)


@pytest.mark.parametrize(
    "pose",
    [np.zeros((3, 4)), np.full((4, 4), np.nan), 2.0 * np.eye(4), np.tile(np.eye(4), (2, 1, 1))],
)
def test_bad_poses_raise(index: NearestGraspIndex, pose: np.ndarray) -> None:
    with pytest.raises(InvalidInput, match="object_from_gripper"):
        index.query(pose)
