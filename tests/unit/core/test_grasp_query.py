"""Nearest valid grasps to a gripper pose (paper Sec. IV-C, last paragraph), known answers.

The grasp sets are built from hand-made superquadrics (sampled by ``sample_candidates``
with the paper's planes only, so the counts stay small) with validity chosen by the test, or
written out by hand, so each answer can be worked out independently.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_query import DEFAULT_ROTATION_WEIGHT_M_PER_RAD, NearestGraspIndex
from sqgrasp.core.grasp_sampling import PAPER_SAMPLING, sample_candidates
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
    # 50 candidates on each of the paper's planes.
    g, idx = sample_candidates(sqs, SPOT, replace(PAPER_SAMPLING, second_plane_per_sq=50))
    valid = np.ones(len(g), dtype=bool) if valid_rule is None else valid_rule(g, idx)
    return GraspSet(g, idx, valid, np.where(valid, "ok", "collision"), "spot")


def every_other(g: np.ndarray, idx: np.ndarray) -> np.ndarray:
    return np.arange(len(g)) % 2 == 0


def wrist_turn(rot_gripper: np.ndarray, rot_grasps: np.ndarray) -> np.ndarray:
    """(n,) approach tilt + roll about the approach [rad], the roll-twin minimum, by scipy:
    the relative rotation split into a swing (moving x) and a twist about x."""
    out = []
    for rg in rot_grasps:
        best = np.inf
        for r in (rg, rg @ ROLL_180_ABOUT_X):
            rel = rot_gripper.T @ r
            tilt = np.arccos(np.clip(rel[0, 0], -1.0, 1.0))
            axis = np.cross([1.0, 0.0, 0.0], rel[:, 0])
            n = np.linalg.norm(axis)
            swing = Rotation.from_rotvec(axis / n * tilt if n > 1e-12 else np.zeros(3))
            roll = abs((swing.inv() * Rotation.from_matrix(rel)).as_rotvec()[0])
            best = min(best, tilt + roll)
        out.append(best)
    return np.array(out)


def brute_force(
    gs: GraspSet, pose: np.ndarray, w: float = W, arm: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Indices and scores of every valid grasp, best first (ties by index)."""
    rows = np.flatnonzero(gs.valid)
    t = np.linalg.norm(gs.object_from_grasp[rows, :3, 3] - pose[:3, 3], axis=1)
    rot = gs.object_from_grasp[rows, :3, :3]
    r = wrist_turn(pose[:3, :3], rot) if arm else grasp_rotation_distance(pose[:3, :3], rot)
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
        assert first.wrist_rotation == pytest.approx(0.0, abs=1e-7)
        assert gs.superquadric_index[i] in ans.superquadrics_tried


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


def test_ranking_equals_brute_force_over_every_valid_grasp(
    gs: GraspSet, index: NearestGraspIndex
) -> None:
    """The answer is exactly the k best of *all* valid grasps, not of the nearest SQs only."""
    rng = np.random.default_rng(0)
    for _ in range(30):
        pose = matrix_from_pq(rng.normal([0, 0, 0.4], 0.6), rng.normal(size=4))
        for k in (1, 5, 40):
            ans = index.query(pose, k=k)
            rows, scores = brute_force(gs, pose)
            assert len(ans.grasps) == k
            np.testing.assert_allclose([g.score for g in ans.grasps], scores[:k], atol=1e-12)
            for g in ans.grasps:
                assert g.score == pytest.approx(g.translation_distance + W * g.rotation_distance)
                assert g.translation_distance == pytest.approx(
                    np.linalg.norm(g.object_from_grasp[:3, 3] - pose[:3, 3])
                )
                assert 0.0 <= g.rotation_distance <= g.wrist_rotation + 1e-9
                assert g.wrist_rotation <= 1.5 * np.pi + 1e-9
                assert g.superquadric_index in ans.superquadrics_tried
                assert f"SQ {g.superquadric_index}" in g.reason
            assert ans.rotation_weight == W and ans.ranking == "pose"


def test_arm_ranking_equals_brute_force(gs: GraspSet, index: NearestGraspIndex) -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        pose = matrix_from_pq(rng.normal([0, 0, 0.4], 0.6), rng.normal(size=4))
        ans = index.query(pose, k=8, rotation_weight=0.3, ranking="arm")
        rows, scores = brute_force(gs, pose, w=0.3, arm=True)
        np.testing.assert_allclose([g.score for g in ans.grasps], scores[:8], atol=1e-9)
        want = wrist_turn(pose[:3, :3], gs.object_from_grasp[rows[:8], :3, :3])
        np.testing.assert_allclose([g.wrist_rotation for g in ans.grasps], want, atol=1e-9)
        assert ans.ranking == "arm" and ans.rotation_weight == 0.3


def hand_set(poses: list[np.ndarray]) -> tuple[GraspSet, list[Superquadric]]:
    """Valid grasps written by hand, all on one SQ."""
    g = np.stack(poses)
    sq = [Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), np.eye(4))]
    n = len(g)
    return GraspSet(g, np.zeros(n, np.int64), np.ones(n, bool), ["ok"] * n, "spot"), sq


def test_arm_ranking_prefers_the_smaller_wrist_turn_at_equal_translation() -> None:
    """Two grasps 0.2 m from the gripper: A is a pure 80 degree roll (geodesic and wrist turn
    80 degrees); B tilts the approach 50 degrees and rolls 50 degrees about it (geodesic
    69.55 degrees, but the wrist turns 100). The pose distance picks B, the arm's motion A."""
    a = np.eye(4)
    a[:3, :3] = Rotation.from_euler("x", 80, degrees=True).as_matrix()
    a[:3, 3] = [0.2, 0.0, 0.0]
    b = np.eye(4)
    b[:3, :3] = Rotation.from_euler("YX", [50, 50], degrees=True).as_matrix()  # tilt, then roll
    b[:3, 3] = [0.0, 0.2, 0.0]
    gs, sqs = hand_set([a, b])
    index = NearestGraspIndex(gs, sqs)
    pose_ans = index.query(np.eye(4), k=2)
    arm_ans = index.query(np.eye(4), k=2, ranking="arm")
    np.testing.assert_array_equal(pose_ans.grasps[0].object_from_grasp, b)
    np.testing.assert_array_equal(arm_ans.grasps[0].object_from_grasp, a)
    by_pose = {round(g.object_from_grasp[0, 3], 1): g for g in pose_ans.grasps}
    assert np.degrees(by_pose[0.2].rotation_distance) == pytest.approx(80.0)
    assert np.degrees(by_pose[0.2].wrist_rotation) == pytest.approx(80.0)
    assert np.degrees(by_pose[0.0].rotation_distance) == pytest.approx(69.55, abs=0.01)
    assert np.degrees(by_pose[0.0].wrist_rotation) == pytest.approx(100.0)
    for g in arm_ans.grasps:
        assert g.translation_distance == pytest.approx(0.2)
        assert g.score == pytest.approx(0.2 + W * g.wrist_rotation)


def test_a_level_grasp_a_little_farther_beats_a_turned_one_on_the_nearest_sq() -> None:
    """The paper took the nearest SQ's grasps: here one 10 cm away needing a 90 degree turn.
    A level grasp 14 cm away on the next SQ scores 0.14 m against 0.1 + 0.1 * pi / 2 m."""
    near = np.eye(4)
    near[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    near[:3, 3] = [0.1, 0.0, 0.0]
    level = np.eye(4)
    level[:3, 3] = [0.14, 0.0, 0.0]
    g = np.stack([near, level])
    sqs = [
        Superquadric((1.0, 1.0), (0.02, 0.02, 0.02), translated([0.1, 0, 0])),
        Superquadric((1.0, 1.0), (0.02, 0.02, 0.02), translated([0.14, 0, 0])),
    ]
    gs = GraspSet(g, np.array([0, 1]), np.ones(2, bool), ["ok", "ok"], "spot")
    ans = NearestGraspIndex(gs, sqs).query(np.eye(4), k=1)
    np.testing.assert_array_equal(ans.grasps[0].object_from_grasp, level)
    assert ans.superquadrics_tried == [0, 1]
    # With translation alone the nearer one wins, and the far SQ is not even scored once
    # the near grasp (0.1 m) beats the far sphere's bound (0.14 m).
    ans = NearestGraspIndex(gs, sqs).query(np.eye(4), k=1, rotation_weight=0.0)
    np.testing.assert_array_equal(ans.grasps[0].object_from_grasp, near)
    assert ans.superquadrics_tried == [0]


def test_sqs_without_valid_grasps_are_skipped(sqs: list[Superquadric]) -> None:
    gs = grasp_set(sqs, lambda g, idx: idx != 1)  # the near leg has none
    index = NearestGraspIndex(gs, sqs)
    ans = index.query(translated([0.27, 0.2, 0.22]), k=5)
    assert 1 not in ans.superquadrics_tried and all(g.superquadric_index != 1 for g in ans.grasps)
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
        ({"ranking": "wrist"}, "ranking must be one of"),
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


def test_a_pose_checked_by_the_caller_gets_the_same_answer_unchecked_ones_are_refused(
    index: NearestGraspIndex,
) -> None:
    """``pose_checked`` (the engine's queries) skips only the check: the same answer."""
    pose = matrix_from_pq([0.3, -0.2, 0.5], [0.9, 0.1, 0.3, 0.2])
    for ranking in ("pose", "arm"):
        a = index.query(pose, k=7, ranking=ranking)
        b = index.query(pose, k=7, ranking=ranking, pose_checked=True)
        assert [g.reason for g in a.grasps] == [g.reason for g in b.grasps]
        assert a.superquadrics_tried == b.superquadrics_tried
    mirrored = pose @ np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InvalidInput):
        index.query(mirrored, k=1)
