"""``coverage.within`` / ``GrownUnion``: the grown-SQ union test on known shapes and against
a brute-force reference (every SQ on every point, no bounding-sphere pairing)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sqgrasp.core.coverage import GrownUnion, within
from sqgrasp.core.superquadric import Superquadric, inside_outside_local


def _box(half: tuple[float, float, float], centre: tuple[float, float, float]) -> Superquadric:
    pose = np.eye(4)
    pose[:3, 3] = centre
    return Superquadric((0.1, 0.1), half, pose)


def _brute(sqs: list[Superquadric], pts: np.ndarray, tol: float) -> np.ndarray:
    hit = np.zeros(len(pts), dtype=bool)
    for sq in sqs:
        local = (pts - sq.object_from_sq[:3, 3]) @ sq.object_from_sq[:3, :3]
        grown = tuple(float(s) + tol for s in sq.scale)
        hit |= inside_outside_local(local, sq.epsilon, grown) <= 1.0
    return hit


def test_a_box_face_grown_by_the_tolerance() -> None:
    box = _box((0.1, 0.2, 0.05), (1.0, 0.0, 0.0))
    pts = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0545], [1.0, 0.0, 0.0555], [1.104, 0.0, 0.0]])
    assert within([box], pts, 0.005).tolist() == [True, True, False, True]
    assert within([box], pts, 0.0).tolist() == [True, False, False, False]
    assert within([], pts, 0.005).tolist() == [False] * 4
    assert within([box], np.zeros((0, 3)), 0.005).shape == (0,)


def test_union_matches_the_brute_force_reference() -> None:
    rng = np.random.default_rng(3)
    sqs = []
    for i in range(120):
        pose = np.eye(4)
        pose[:3, :3] = Rotation.random(random_state=i).as_matrix()
        pose[:3, 3] = rng.uniform(-0.4, 0.4, 3)
        eps = (float(rng.uniform(0.1, 1.8)), float(rng.uniform(0.1, 1.8)))
        sqs.append(Superquadric(eps, tuple(rng.uniform(0.004, 0.08, 3)), pose))
    pts = rng.uniform(-0.5, 0.5, (10_000, 3))  # several chunks of the pairing
    union = GrownUnion(sqs, 0.004)
    want = _brute(sqs, pts, 0.004)
    assert 100 < np.count_nonzero(want) < len(pts) - 100  # both answers well represented
    np.testing.assert_array_equal(union.contains(pts), want)
    np.testing.assert_array_equal(union.contains(pts[:7]), want[:7])  # reused, a small query
    np.testing.assert_array_equal(within(sqs, pts, 0.0), _brute(sqs, pts, 0.0))
