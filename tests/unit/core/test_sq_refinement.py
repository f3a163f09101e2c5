"""Union refinement after Marching Primitives: the distance kernel, known answers (single SQs
started off their truth), the shared chairs' true volume IoU, determinism and checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core import _refine_kernel as rk
from sqgrasp.core import mesh_io, pipeline
from sqgrasp.core._mp_kernel import SampleSet, apply_step
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.marching_primitives import marching_primitives
from sqgrasp.core.metrics import sampled_volume_iou
from sqgrasp.core.sdf import compute_sdf
from sqgrasp.core.shapes import superquadric_mesh
from sqgrasp.core.sq_refinement import RefineParams, refine_superquadrics
from sqgrasp.core.superquadric import Superquadric


def _pose(euler_zyx_deg, position) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("ZYX", euler_zyx_deg, degrees=True).as_matrix()
    t[:3, 3] = position
    return t


def test_distance_is_exact_on_a_sphere_and_on_box_faces() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(3, 500)) * 3.0
    d = rk.distances(pts, np.eye(3), np.zeros(3), 1.0, 1.0, np.array([2.0, 2.0, 2.0]))
    np.testing.assert_allclose(d, np.linalg.norm(pts, axis=0) - 2.0, atol=1e-12)
    # Box 8 x 10 x 6 (e = 0.01): points off the middle of a face, one inside.
    pts = np.array([[5.0, 0.3, -0.2], [1.0, 6.0, 0.1], [0.2, 0.1, -3.5], [3.5, 0.0, 0.5]]).T
    d = rk.distances(pts, np.eye(3), np.zeros(3), 0.01, 0.01, np.array([4.0, 5.0, 3.0]))
    np.testing.assert_allclose(d, [1.0, 1.0, 0.5, -0.5], atol=1e-6)


def _box_sdf(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Exact signed distance of (3, n) points to the box |q| <= half, negative inside."""
    o = np.abs(q) - half[:, None]
    return np.linalg.norm(np.maximum(o, 0.0), axis=0) + np.minimum(o.max(axis=0), 0.0)


def test_distance_is_exact_near_a_thin_planks_edges() -> None:
    """Taubin's first-order distance alone picks the face of the larger ratio |q|/a: past both
    the bottom and a side face of a 3 x 42 x 30 plank it read 0.17 for a point 1.56 away
    (the shared chair2's seat), and inside it reads the depth to the far, long-axis face."""
    half = np.array([1.5, 21.0, 15.0])
    pts = np.array([[-1.6, -22.56, 10.0], [1.0, 20.0, 0.0], [0.0, 0.0, 14.5], [1.7, 21.3, 15.2]]).T
    d = rk.distances(np.ascontiguousarray(pts), np.eye(3), np.zeros(3), 0.01, 0.01, half)
    np.testing.assert_allclose(d, _box_sdf(pts, half), atol=1e-3)
    # A sharp box: within 1% of a voxel of the exact box distance within 2 voxels of it (the
    # refinement's band is 0.8; farther out Taubin's term can read a few % long).
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1.3, 1.3, size=(3, 5000)) * (half + 2.0)[:, None]
    exact = _box_sdf(pts, half)
    near = np.abs(exact) < 2.0
    d = rk.distances(np.ascontiguousarray(pts[:, near]), np.eye(3), np.zeros(3), 0.01, 0.01, half)
    assert near.sum() > 1000
    np.testing.assert_allclose(d, exact[near], atol=0.01)


def test_distance_is_never_below_the_box_bound() -> None:
    """The SQ lies in its box, so the box's signed distance bounds the true one from below."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        e1, e2 = rng.uniform(0.05, 1.9, 2)
        half = rng.uniform(0.5, 5.0, 3)
        pts = np.ascontiguousarray(rng.normal(size=(3, 400)) * half[:, None] * 1.5)
        d = rk.distances(pts, np.eye(3), np.zeros(3), e1, e2, half)
        assert np.all(d >= _box_sdf(pts, half) - 1e-12)


def test_truncation_shortcuts_give_the_plain_clipped_values() -> None:
    """clipped_distances, union_cost and lower_cap skip points at least T from the SQ's box;
    they must give what the plain distance gives after clipping."""
    rng = np.random.default_rng(5)
    rot = Rotation.from_euler("ZYX", [0.3, 0.8, -0.2]).as_matrix()
    t = np.array([1.0, -2.0, 0.5])
    a = np.array([6.0, 1.5, 3.0])
    pts = np.ascontiguousarray(t[:, None] + rng.uniform(-9.0, 9.0, size=(3, 4000)))
    trunc = 0.8
    y = rng.uniform(-trunc, trunc, 4000)
    for e1, e2 in [(0.05, 0.1), (1.0, 1.0), (1.6, 0.4)]:
        x8 = np.concatenate([[e1, e2], a, t])
        raw = rk.distances(pts, rot, t, e1, e2, a)
        d = np.clip(raw, -trunc, trunc)
        np.testing.assert_array_equal(rk.clipped_distances(pts, x8, rot, trunc), d)
        cap = np.minimum(rng.uniform(-trunc, 2 * trunc, 4000), trunc)
        r = np.minimum(d, cap) - y
        s = SampleSet(pts, y, cap, trunc)
        assert rk.union_cost(s, x8, rot) == pytest.approx(float(r @ r), rel=1e-12)
        c, _hess, _grad = rk.union_normal_equations(s, x8, rot)
        assert c == pytest.approx(float(r @ r), rel=1e-12)
        lowered = cap.copy()
        rk.lower_cap(pts, np.full(3, -1e9), np.full(3, 1e9), x8, rot, trunc, lowered)
        np.testing.assert_array_equal(lowered, np.minimum(cap, raw))  # not clipped below


@pytest.mark.parametrize(("e1", "e2"), [(0.1, 0.2), (1.0, 1.0), (1.6, 0.4)])
def test_union_normal_equations_match_central_differences(e1: float, e2: float) -> None:
    """J^T J and J^T r of the union residual min(clip(d, +-T), cap) - y, with caps below T
    (samples covered by the others: the kernel skips those whose box distance is already
    at least min(T, cap)), against central differences over the 11 LM parameters."""
    rng = np.random.default_rng(7)
    rot = Rotation.from_euler("ZYX", [0.4, -0.6, 0.3]).as_matrix()
    t = np.array([0.5, -1.0, 0.2])
    a = np.array([5.0, 1.5, 3.0])
    trunc = 0.8
    pts = np.ascontiguousarray(t[:, None] + rng.uniform(-7.0, 7.0, size=(3, 6000)))
    cap = np.minimum(rng.uniform(-trunc, 2 * trunc, 6000), trunc)
    y = rng.uniform(-trunc, trunc, 6000)
    x8 = np.concatenate([[e1, e2], a, t])
    free = np.full(8, np.inf)

    def values(step: np.ndarray) -> np.ndarray:
        x, r = apply_step(x8, rot, step, -free, free)
        d = np.clip(rk.distances(pts, r, x[5:8], x[0], x[1], x[2:5]), -trunc, trunc)
        return np.minimum(d, cap)

    # Keep samples away from the kinks (|d| = T, d = cap), where differences straddle them.
    base = rk.distances(pts, rot, t, e1, e2, a)
    smooth = (np.abs(np.abs(base) - trunc) > 1e-3) & (np.abs(base - cap) > 1e-3)
    box = _box_sdf(rot.T @ (pts - t[:, None]), a)
    skipped = smooth & (box >= np.minimum(trunc, cap)) & (box < trunc)
    assert np.count_nonzero(skipped) > 100  # the new shortcut is exercised
    pts, cap, y, base = (np.ascontiguousarray(v[..., smooth]) for v in (pts, cap, y, base))
    jac = np.zeros((11, pts.shape[1]))
    h = 1e-6
    for k in range(11):
        step = np.zeros(11)
        step[k] = h
        up = values(step)
        step[k] = -h
        jac[k] = (up - values(step)) / (2 * h)
    r = np.minimum(np.clip(base, -trunc, trunc), cap) - y
    cost, hess, grad = rk.union_normal_equations(SampleSet(pts, y, cap, trunc), x8, rot)
    assert cost == pytest.approx(float(r @ r), rel=1e-12)
    assert np.count_nonzero(np.abs(jac).sum(axis=0)) > 200  # rows that move
    np.testing.assert_allclose(grad, jac @ r, rtol=1e-4, atol=1e-6 * np.abs(jac @ r).max())
    np.testing.assert_allclose(hess, jac @ jac.T, rtol=1e-4, atol=1e-6 * np.abs(jac @ jac.T).max())


@pytest.mark.parametrize("seed", range(4))
def test_gradient_matches_central_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(50):
        e1, e2 = rng.uniform(0.05, 1.9, 2)
        a = rng.uniform(0.5, 5.0, 3)
        q = rng.normal(size=3) * a * rng.uniform(0.3, 1.6)
        x = np.concatenate([[e1, e2], a, q])

        def f(v: np.ndarray) -> float:
            return float(
                rk.distances(
                    np.ascontiguousarray(v[5:8].reshape(3, 1)),
                    np.eye(3),
                    np.zeros(3),
                    v[0],
                    v[1],
                    np.ascontiguousarray(v[2:5]),
                )[0]
            )

        num = np.zeros(8)
        for k in range(8):
            h = 1e-6 * max(1.0, abs(x[k]))
            up, dn = x.copy(), x.copy()
            up[k] += h
            dn[k] -= h
            num[k] = (f(up) - f(dn)) / (2 * h)
        np.testing.assert_allclose(
            rk.gradient(q, e1, e2, a), num, rtol=1e-5, atol=1e-6 * np.abs(num).max()
        )


# (epsilon, scale [m], ZYX Euler [deg]); the start is 0.2-0.4 voxel off, 8% too large and
# turned by ~4 degrees.
SINGLE = [
    ((0.1, 0.1), (0.30, 0.20, 0.10), (0.0, 0.0, 0.0)),
    ((1.0, 1.0), (0.20, 0.15, 0.10), (30.0, 20.0, 10.0)),
    ((0.1, 1.0), (0.10, 0.10, 0.30), (10.0, 40.0, 0.0)),
    ((0.5, 0.3), (0.25, 0.12, 0.08), (-40.0, 10.0, 25.0)),
]


@pytest.mark.parametrize(("eps", "scale", "euler"), SINGLE)
def test_a_superquadric_started_off_its_truth_is_recovered(eps, scale, euler) -> None:
    truth = Superquadric(eps, scale, _pose(euler, (0.05, -0.02, 0.01)))
    sdf = compute_sdf(superquadric_mesh(truth, 96, 192), resolution=40, padding=0.5)
    sp = sdf.spacing
    start = Superquadric(
        eps,
        tuple(1.08 * np.asarray(scale)),
        _pose(
            np.asarray(euler) + [3.0, -2.0, 2.0], truth.position + sp * np.array([0.4, -0.3, 0.2])
        ),
    )
    (got,) = refine_superquadrics([start], sdf)
    assert np.linalg.norm(got.position - truth.position) <= 0.05 * sp
    np.testing.assert_allclose(got.scale, scale, rtol=0.01)
    # Axes (up to sign): the cylinder's own axis is a symmetry, so only matched lengths count.
    for k in range(3):
        if np.sum(np.isclose(scale, scale[k])) == 1:
            assert abs(got.rotation[:, k] @ truth.rotation[:, k]) >= np.cos(np.radians(0.5))
    # The mesh's tessellation rounds a sharp SQ's edges a little: its exponent reads higher.
    np.testing.assert_allclose(got.epsilon, eps, atol=0.06)


@pytest.fixture(scope="module")
def shared_chairs(chair6_path, chair2_path):
    out = {}
    for name, path in (("chair6", chair6_path), ("chair2", chair2_path)):
        mesh = mesh_io.load_mesh(path)
        sdf = compute_sdf(mesh, 100)
        out[name] = (
            sdf,
            compute_sdf(mesh, 200),
            marching_primitives(sdf),
            pipeline.decompose_sdf(sdf),
        )
    return out


@pytest.mark.parametrize(("name", "floor"), [("chair6", 0.985), ("chair2", 0.94)])
def test_shared_chairs_true_volume_iou_rises(shared_chairs, name: str, floor: float) -> None:
    """Measured (Monte Carlo against a 2x finer SDF): chair6 0.832 -> 0.995, chair2 0.764 -> 0.946."""
    sdf, fine, mp, refined = shared_chairs[name]
    assert len(refined) == len(mp)
    before, after = sampled_volume_iou(mp, fine), sampled_volume_iou(refined, fine)
    assert after >= floor
    assert after >= before + 0.1


@pytest.mark.slow
def test_shared_chair2_meets_the_issue_iou_against_a_3x_sdf(shared_chairs, chair2_path) -> None:
    """Issue 2's chair2 target, 0.947, for what ``decompose`` returns: the true volume IoU
    against a 3x finer SDF of the mesh, mean of three estimates (measured 0.949; a 2x SDF
    reads ~0.003 lower, a 4x one ~0.001 higher)."""
    fine = compute_sdf(mesh_io.load_mesh(chair2_path), 300)
    refined = shared_chairs["chair2"][3]
    assert np.mean([sampled_volume_iou(refined, fine, seed=s) for s in range(3)]) >= 0.947


def test_same_input_same_output(shared_chairs) -> None:
    sdf, _, mp, refined = shared_chairs["chair6"]
    again = refine_superquadrics(mp, sdf)
    assert [(s.epsilon, s.scale, s.object_from_sq.tobytes()) for s in again] == [
        (s.epsilon, s.scale, s.object_from_sq.tobytes()) for s in refined
    ]


def test_zero_rounds_is_the_identity(shared_chairs) -> None:
    sdf, _, mp, _ = shared_chairs["chair6"]
    assert refine_superquadrics(mp, sdf, RefineParams(rounds=0)) == mp
    assert refine_superquadrics([], sdf) == []


def test_sampled_volume_iou_known_answers() -> None:
    sphere = Superquadric((1.0, 1.0), (0.2, 0.2, 0.2), np.eye(4))
    sdf = compute_sdf(superquadric_mesh(sphere, 64, 128), resolution=64)
    assert sampled_volume_iou([sphere], sdf, n=200_000) >= 0.97
    half = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), np.eye(4))
    assert abs(sampled_volume_iou([half], sdf, n=200_000) - 0.125) <= 0.01  # (1/2)^3
    assert sampled_volume_iou([], sdf, n=10_000) == 0.0
    with pytest.raises(InvalidInput, match="at least 1000"):
        sampled_volume_iou([sphere], sdf, n=10)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"rounds": -1},
        {"rounds": 1.5},
        {"truncation_voxels": 0.0},
        {"iterations": 0},
        {"max_shift_voxels": 0.0},
        {"scale_min_voxels": -1.0},
        {"max_epsilon_shift": -0.1},
    ],
)
def test_bad_params_are_rejected(kwargs) -> None:
    with pytest.raises(InvalidInput, match="refinement"):
        RefineParams(**kwargs)
