"""Point-to-superquadric surface distances and the nearest-first order of the query.

The reference distance is trimesh's closest point on a triangulation of each SQ (chord error
< 0.3 mm at 64 x 128 on these sizes), signed by the analytic inside-outside function.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.shapes import superquadric_mesh
from sqgrasp.core.sq_distance import SuperquadricDistance, even_surface_samples
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.core.transforms import matrix_from_pq


def random_sqs(seed: int = 0) -> list[Superquadric]:
    rng = np.random.default_rng(seed)
    shapes = [(0.1, 0.1), (1.0, 1.0), (0.5, 1.5), (1.8, 0.3), (0.02, 1.0)]
    return [
        Superquadric(
            e,
            tuple(rng.uniform(0.04, 0.25, 3)),
            matrix_from_pq(rng.normal(0, 0.3, 3), rng.normal(size=4)),
        )
        for e in shapes
    ]


def reference_distance(sq: Superquadric, points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    _, d, _ = trimesh.proximity.ProximityQuery(mesh).on_surface(points)
    return np.where(sq.inside_outside(points) < 1.0, -d, d)


@pytest.fixture(scope="module")
def sqs() -> list[Superquadric]:
    return random_sqs()


@pytest.fixture(scope="module")
def index(sqs: list[Superquadric]) -> SuperquadricDistance:
    return SuperquadricDistance(sqs)


def test_surface_samples_lie_on_the_surface_and_cover_it(sqs: list[Superquadric]) -> None:
    for sq in sqs:
        local = even_surface_samples(sq, 2000)
        assert 1400 <= len(local) <= 2800
        # F^(eps1/2) = 1 on the curve; chord points of eps < 1 paths lie just inside.
        rn = sq.inside_outside(local @ sq.rotation.T + sq.position) ** (sq.epsilon[0] / 2)
        assert rn.max() < 1.0 + 1e-9 and rn.min() > 0.97
        # Both poles are there.
        assert np.isclose(local[:, 2].max(), sq.scale[2]) and np.isclose(
            local[:, 2].min(), -sq.scale[2]
        )


def test_sample_distance_matches_the_true_distance(
    sqs: list[Superquadric], index: SuperquadricDistance
) -> None:
    rng = np.random.default_rng(1)
    for i, sq in enumerate(sqs):
        # Points up to 15 cm outside and 2 cm inside, the range where a gripper's ordering
        # of nearby parts matters (and where the closest-point query is fast).
        mesh = superquadric_mesh(sq, 64, 128)
        on, face = trimesh.sample.sample_surface(mesh, 120, seed=i)
        pts = on + mesh.face_normals[face] * rng.uniform(-0.02, 0.15, (120, 1))
        ref = reference_distance(sq, pts, mesh)
        got = np.array([index.distance(p)[i] for p in pts])
        np.testing.assert_array_equal(np.sign(got), np.sign(ref))
        err = np.abs(got) - np.abs(ref)
        # The nearest sample is never nearer than the surface (up to the triangulation error),
        # and at most the samples' covering radius farther (~1 cm on these <= 0.5 m SQs).
        assert err.min() > -5e-4, err.min()
        assert np.percentile(err, 95) < 6e-3 and err.max() < 1.2e-2, (
            np.percentile(err, 95),
            err.max(),
        )


def test_sphere_known_answer() -> None:
    c = np.array([0.1, -0.2, 0.3])
    sphere = Superquadric((1.0, 1.0), (0.2, 0.2, 0.2), matrix_from_pq(c, [1, 0, 0, 0]))
    d = SuperquadricDistance([sphere], samples_per_sq=4000)
    for p, want in (([0.1, -0.2, 0.9], 0.4), ([0.1, 0.3, 0.3], 0.3), ([0.15, -0.2, 0.3], -0.15)):
        assert d.distance(p)[0] == pytest.approx(want, abs=5e-3)
    assert d.inside(c).tolist() == [True] and d.inside([0.1, -0.2, 0.51]).tolist() == [False]


def test_nearest_first_is_the_order_of_the_distances(index: SuperquadricDistance) -> None:
    rng = np.random.default_rng(2)
    for p in rng.normal(0.0, 0.8, (40, 3)):
        order = list(index.nearest_first(p))
        d = index.distance(p)
        assert [i for i, _ in order] == np.lexsort((np.arange(index.n), d)).tolist()
        np.testing.assert_allclose([x for _, x in order], np.sort(d), atol=1e-12)


def test_nearest_first_order_with_many_superquadrics() -> None:
    """30 SQs: most are found best-first by their bounding spheres (past the first k-NN
    batch); the order is still exactly that of the brute-force distances."""
    rng = np.random.default_rng(5)
    shapes = [(0.1, 0.1), (1.0, 1.0), (0.5, 1.5), (1.8, 0.3), (0.02, 1.0)]
    many = SuperquadricDistance(
        [
            Superquadric(
                shapes[i % 5],
                tuple(rng.uniform(0.02, 0.2, 3)),
                matrix_from_pq(rng.normal(0, 0.5, 3), rng.normal(size=4)),
            )
            for i in range(30)
        ]
    )
    for p in rng.normal(0.0, 1.0, (40, 3)):
        order = list(many.nearest_first(p))
        d = many.distance(p)
        assert [i for i, _ in order] == np.lexsort((np.arange(many.n), d)).tolist()
        np.testing.assert_allclose([x for _, x in order], np.sort(d), atol=1e-12)


def test_order_stops_once_the_weight_is_reached(index: SuperquadricDistance) -> None:
    """``order(p, weight, need)`` is the prefix of the full order whose weights first reach
    ``need`` (the query's "SQs until k valid grasps")."""
    rng = np.random.default_rng(7)
    weight = rng.integers(0, 4, index.n)
    for p in rng.normal(0.0, 0.8, (40, 3)):
        full, _ = index.order(p)
        for need in (1, 3, 7, int(weight.sum()) + 1):
            ids, dist = index.order(p, weight, need)
            reached = np.flatnonzero(np.cumsum(weight[full]) >= need)
            stop = int(reached[0]) + 1 if len(reached) else len(full)
            assert ids.tolist() == full[:stop].tolist()
            np.testing.assert_allclose(dist, index.distance(p)[ids], atol=1e-12)


def test_nearest_first_starts_at_the_nearest_and_respects_candidates(
    index: SuperquadricDistance,
) -> None:
    p = np.array([2.0, 0.0, 0.0])
    first = next(index.nearest_first(p))
    assert first[0] == int(np.argmin(index.distance(p)))
    mask = np.zeros(index.n, dtype=bool)
    mask[[1, 3]] = True
    got = [i for i, _ in index.nearest_first(p, mask)]
    assert sorted(got) == [1, 3]
    assert list(index.nearest_first(p, np.zeros(index.n, dtype=bool))) == []


def test_surface_not_centre_distance_decides() -> None:
    """A long slab whose centre is 0.8 m away but whose end is 0.1 m from the point comes
    before a small ball whose centre is 0.3 m away (the reference's centre order would not)."""
    slab = Superquadric((0.1, 0.1), (0.7, 0.1, 0.05), matrix_from_pq([0.8, 0, 0], [1, 0, 0, 0]))
    ball = Superquadric((1.0, 1.0), (0.05, 0.05, 0.05), matrix_from_pq([0, 0.3, 0], [1, 0, 0, 0]))
    order = list(SuperquadricDistance([ball, slab]).nearest_first(np.zeros(3)))
    assert [i for i, _ in order] == [1, 0]
    assert order[0][1] == pytest.approx(0.1, abs=5e-3) and order[1][1] == pytest.approx(
        0.25, abs=5e-3
    )


def test_inside_comes_first_deepest_first() -> None:
    big = Superquadric((1.0, 1.0), (0.5, 0.5, 0.5), np.eye(4))
    small = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), matrix_from_pq([0.45, 0, 0], [1, 0, 0, 0]))
    near = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), matrix_from_pq([0.0, 0, 0.62], [1, 0, 0, 0]))
    p = np.array([0.4, 0.0, 0.0])  # inside big (0.1 deep) and small (0.05 deep)
    order = list(SuperquadricDistance([near, small, big]).nearest_first(p))
    assert [i for i, _ in order] == [2, 1, 0]
    assert order[0][1] < order[1][1] < 0.0 < order[2][1]


def test_far_points_and_box_like_sqs_do_not_overflow() -> None:
    box = Superquadric((0.01, 0.01), (0.1, 0.2, 0.3), np.eye(4))
    d = SuperquadricDistance([box])
    with np.errstate(all="raise"):
        assert d.inside([30.0, 0.0, 0.0]).tolist() == [False]
        assert list(d.nearest_first([30.0, 0.0, 0.0]))[0][1] == pytest.approx(29.9, abs=1e-3)


def test_empty() -> None:
    d = SuperquadricDistance([])
    assert list(d.nearest_first(np.zeros(3))) == [] and d.distance(np.zeros(3)).shape == (0,)


def test_inside_agrees_with_the_inside_outside_function(
    sqs: list[Superquadric], index: SuperquadricDistance
) -> None:
    rng = np.random.default_rng(4)
    n_inside = 0
    for p in rng.normal(0.0, 0.3, (300, 3)):
        want = [sq.inside_outside(p[None])[0] < 1.0 for sq in sqs]
        assert index.inside(p).tolist() == want
        n_inside += sum(want)
        np.testing.assert_allclose(
            index.radial_norm(index.to_local(p)),
            [sq.inside_outside(p[None])[0] ** (sq.epsilon[0] / 2) for sq in sqs],
            rtol=1e-9,
        )
    assert n_inside >= 10
