"""Marching Primitives: known answers (single SQs, a box chair, a shared chair), the analytic
Jacobian, switching candidates, determinism and parameter checks."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core import _lm_kernel as lm_kernel
from sqgrasp.core import mesh_io, pipeline
from sqgrasp.core._mp_fit import Grid, switch_candidates
from sqgrasp.core._mp_fit_kernel import FitBounds, PaddedBox, iteration_setup, size_valid
from sqgrasp.core._mp_kernel import (
    SampleSet,
    Window,
    active_band,
    apply_step,
    cost,
    decided,
    distances,
    g_floor,
    local_point,
    normal_equations,
    radial_bounds,
)
from sqgrasp.core._mp_lm import Samples, SQState, residual
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.marching_primitives import (
    MPParams,
    _regions,
    eul2rotm,
    marching_primitives,
    rotm2eul,
)
from sqgrasp.core.metrics import superquadric_occupancy, volume_iou
from sqgrasp.core.sdf import compute_sdf
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.shapes import box_chair, superquadric_mesh
from sqgrasp.core.superquadric import Superquadric


def _pose(
    euler_zyx_deg: tuple[float, float, float], position: tuple[float, float, float]
) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("ZYX", euler_zyx_deg, degrees=True).as_matrix()
    t[:3, 3] = position
    return t


def _occupancy_iou(
    a: list[Superquadric], b: list[Superquadric], sdf: SDFGrid, n: int = 96
) -> float:
    """IoU of two SQ unions on a grid n^3 over the same box as ``sdf`` (finer than it)."""
    spacing = sdf.spacing * (max(sdf.shape) - 1) / (n - 1)
    fine = SDFGrid(np.zeros((n, n, n)), sdf.origin, spacing, 1.0)
    occ_a = superquadric_occupancy(a, fine)
    occ_b = superquadric_occupancy(b, fine)
    return float(np.count_nonzero(occ_a & occ_b) / np.count_nonzero(occ_a | occ_b))


# (epsilon, scale [m], ZYX Euler [deg], parameters comparable?) -- a grid of 40^3 with a
# wide margin (padding 0.5), so the reference's scale bound (mean distance to the corners of
# the region's box) does not bind. The (1.5, 0.5) square-ish disc converges to its dual
# (45 degrees about z, exponent 2 - 0.5, longer sides): the same occupancy within 10%, other
# parameters, which is what MP's duality switching means; only its occupancy is compared.
SINGLE_CASES = [
    ((0.2, 0.2), (0.30, 0.20, 0.10), (0.0, 0.0, 0.0), True),
    ((1.0, 1.0), (0.20, 0.15, 0.10), (30.0, 20.0, 10.0), True),
    ((0.8, 0.3), (0.25, 0.12, 0.08), (-40.0, 10.0, 25.0), True),
    ((1.2, 1.2), (0.10, 0.10, 0.10), (0.0, 0.0, 0.0), True),
    ((1.5, 0.5), (0.20, 0.20, 0.10), (10.0, 0.0, 70.0), False),
]


@pytest.mark.parametrize(("eps", "scale", "euler", "comparable"), SINGLE_CASES)
def test_single_superquadric_is_recovered(eps, scale, euler, comparable) -> None:
    truth = Superquadric(eps, scale, _pose(euler, (0.05, -0.02, 0.01)))
    sdf = compute_sdf(superquadric_mesh(truth), resolution=40, padding=0.5)
    out = marching_primitives(sdf, MPParams(workers=1))
    assert len(out) == 1, [s.to_dict() for s in out]
    got = out[0]
    # Occupancy against the true SQ on a 96^3 grid: within the voxel size of the fit grid.
    assert _occupancy_iou([got], [truth], sdf) >= 0.9
    # The centre is found to well under a voxel (symmetry makes it unambiguous).
    assert np.linalg.norm(got.position - truth.position) <= 0.5 * sdf.spacing
    if comparable:
        # Axis permutations and sign flips are equivalent, so compare sorted semi-axes.
        np.testing.assert_allclose(np.sort(got.scale), np.sort(scale), rtol=0.05)


def test_ellipsoid_parameters_and_axes() -> None:
    """An ellipsoid: exponents near 1 and each semi-axis along the right direction."""
    truth = Superquadric((1.0, 1.0), (0.2, 0.15, 0.1), _pose((30.0, 20.0, 10.0), (0.0, 0.0, 0.0)))
    sdf = compute_sdf(superquadric_mesh(truth), resolution=40, padding=0.5)
    (got,) = marching_primitives(sdf, MPParams(workers=1))
    np.testing.assert_allclose(got.epsilon, (1.0, 1.0), atol=0.1)
    for k in range(3):
        # The fitted axis with the same length as true axis k points the same way (up to sign).
        j = int(np.argmin(np.abs(np.asarray(got.scale) - truth.scale[k])))
        cos = abs(float(got.rotation[:, j] @ truth.rotation[:, k]))
        assert cos >= np.cos(np.radians(5.0))


def test_box_chair_decomposes_into_its_parts() -> None:
    """Six boxes (4 legs, seat, backrest; parts 4 voxels thick) -> about one SQ per box,
    IoU >= 0.95. (A box may come out as its dual: e2 = 2 turned 45 degrees is also a box.)"""
    sdf = compute_sdf(box_chair(leg=0.1, seat_thickness=0.1), resolution=48)
    out = marching_primitives(sdf, MPParams(workers=1))
    assert 5 <= len(out) <= 10
    assert volume_iou(out, sdf) >= 0.95
    for sq in out:  # boxes: at least one flat exponent
        assert min(sq.epsilon) <= 0.2


def _box_sdf(n: int, centre: np.ndarray, half: tuple[float, float, float]) -> SDFGrid:
    """Exact SDF of an axis-aligned box on an n^3 grid of spacing 1 (voxel units), clipped at 3."""
    ax = np.arange(n, dtype=np.float64)
    grid = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"))
    q = np.abs(grid - centre[:, None, None, None]) - np.asarray(half)[:, None, None, None]
    d = np.linalg.norm(np.maximum(q, 0.0), axis=0) + np.minimum(q.max(axis=0), 0.0)
    return SDFGrid(np.clip(d, -3.0, 3.0), np.zeros(3), 1.0, 3.0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_slab_thinner_than_the_truncation_is_recovered(seed: int) -> None:
    """A plate 1.5 voxels thick (half 0.75 < T = 1.2 voxels, deepest sample <= 0.3 T deep for
    some offsets) at a random sub-voxel offset: one SQ, its occupancy the plate's. With the
    reference's thresholds applied to the exact surface (shell_offset_voxels=0) such a plate
    can come out with no SQ at all (the semi-axis floor T is wider than the plate)."""
    rng = np.random.default_rng(seed)
    sdf = _box_sdf(40, 20.0 + rng.uniform(0.0, 1.0, 3), (12.0, 0.75, 5.0))
    out = marching_primitives(sdf, MPParams(workers=1))
    assert len(out) == 1
    assert volume_iou(out, sdf) >= 0.9
    assert min(out[0].scale) < 1.2  # below the reference's floor T


def test_same_input_same_output_for_any_worker_count() -> None:
    sdf = compute_sdf(box_chair(leg=0.08, seat_thickness=0.08), resolution=40)
    runs = [marching_primitives(sdf, MPParams(workers=w)) for w in (1, 1, 2, 3)]
    ref = [(s.epsilon, s.scale, s.object_from_sq.tobytes()) for s in runs[0]]
    for other in runs[1:]:
        assert [(s.epsilon, s.scale, s.object_from_sq.tobytes()) for s in other] == ref


def test_shared_chair6_at_100() -> None:
    """Marching Primitives alone on the shared chair6's 100^3 SDF: issue 2's fitting-grid IoU
    target (measured 0.984 with 16 SQs). The seat's fit has 13,000 samples, so the threaded
    LM kernels run (``_threads``); two decompositions at once in two Python threads (as the
    service runs them) give the same SQs, bit for bit."""
    sdf = pipeline.build_sdf(mesh_io.load_mesh("tests/data/mp-chair6.obj"))
    sqs = marching_primitives(sdf)
    assert 8 <= len(sqs) <= 30
    assert volume_iou(sqs, sdf) >= 0.885
    with ThreadPoolExecutor(max_workers=2) as pool:
        both = list(pool.map(marching_primitives, [sdf, sdf]))
    ref = [(s.epsilon, s.scale, s.object_from_sq.tobytes()) for s in sqs]
    for other in both:
        assert [(s.epsilon, s.scale, s.object_from_sq.tobytes()) for s in other] == ref


def test_threaded_kernels_give_the_serial_bits() -> None:
    """cost and normal_equations with ``parallel`` spread the 512-sample blocks over threads
    and add the block sums in order: the serial results bit for bit, and so is the LM that
    calls them."""
    rng = np.random.default_rng(21)
    state = SQState(
        np.array([0.4, 1.3]),
        np.array([0.3, 0.2, 0.1]),
        Rotation.from_euler("ZYX", [0.4, -0.3, 1.1]).as_matrix(),
        np.array([0.1, -0.05, 0.02]),
    )
    pts = np.ascontiguousarray(state.t[:, None] + rng.normal(size=(3, 6001)) * 0.25)
    sdf, sqrt_w, trunc = rng.normal(size=6001) * 0.02, rng.random(6001), 0.06
    args = (SampleSet(pts, sdf, sqrt_w, trunc), state.boxed(), state.rot)
    assert cost(*args, True) == cost(*args, False)
    serial, threaded = normal_equations(*args, False), normal_equations(*args, True)
    assert serial[0] == threaded[0]
    np.testing.assert_array_equal(serial[1], threaded[1])
    np.testing.assert_array_equal(serial[2], threaded[2])
    lb = np.concatenate([[0.01, 0.01], [0.01] * 3, state.t - 0.2])
    ub = np.concatenate([[2.0, 2.0], [1.0] * 3, state.t + 0.2])
    runs = [
        lm_kernel.levenberg_marquardt(
            lm_kernel.MP_SAMPLES, args[0], state.boxed(), state.rot, lb, ub, 3, 7, parallel
        )
        for parallel in (False, True)
    ]
    assert runs[0][3]  # steps were taken
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2]


def test_shared_chair2_at_100() -> None:
    """Marching Primitives alone on the shared chair2 (slats ~2 voxels thick at 100^3):
    measured 0.893 with 32 SQs; the reference's thresholds on this exact SDF give 0.860
    (module docstring, "Thin parts"). Its grid-aligned faces give plateaus of equal depths
    (module docstring, "Ties"): breaking them by 1e-9 voxel changes nothing."""
    sdf = pipeline.build_sdf(mesh_io.load_mesh("tests/data/mp-chair2.obj"))
    sqs = marching_primitives(sdf)
    assert 15 <= len(sqs) <= 40
    assert volume_iou(sqs, sdf) >= 0.88
    noise = 1e-9 * sdf.spacing * np.random.default_rng(0).standard_normal(sdf.values.shape)
    jittered = SDFGrid(
        np.clip(sdf.values + noise, -sdf.truncation, sdf.truncation),
        sdf.origin,
        sdf.spacing,
        sdf.truncation,
    )
    again = marching_primitives(jittered)
    assert len(again) == len(sqs)
    assert abs(volume_iou(again, sdf) - volume_iou(sqs, sdf)) < 0.002


def test_a_plateau_at_the_minimum_is_one_voxel() -> None:
    """The first marching level is the minimum itself: a plateau of equal values there (a
    layer of a grid-aligned plate) is taken as the single deepest voxel it is in general
    position, too small for a region; the truncation's plateau at -T stays a region."""
    sdf = _box_sdf(40, np.array([20.0, 20.0, 20.0]), (10.0, 8.0, 1.1))  # centre layer 1.1 deep
    values = np.asarray(sdf.values)
    assert np.count_nonzero(values == values.min()) > 100  # the plateau
    grid = Grid(values, (np.arange(40.0),) * 3, 1.0)
    lo, hi = np.zeros(3, dtype=np.intp), np.full(3, 39, dtype=np.intp)
    plain = _regions(values, float(values.min()), 5, 15, grid, lo, hi)
    assert [len(r.voxels) for r in plain] == [int(np.count_nonzero(values == values.min()))]
    assert _regions(values, float(values.min()), 5, 15, grid, lo, hi, deepest_only=True) == []
    single = _regions(values, float(values.min()), 1, 15, grid, lo, hi, deepest_only=True)
    assert len(single) == 1 and len(single[0].voxels) == 1
    # Through marching_primitives: the plate is still found (at the next level).
    out = marching_primitives(sdf, MPParams())
    assert len(out) == 1 and volume_iou(out, sdf) >= 0.9


def test_reference_optimiser_recovers_a_sphere() -> None:
    """The scipy TRF baseline (bench comparison) runs the same algorithm."""
    truth = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), np.eye(4))
    sdf = compute_sdf(superquadric_mesh(truth, 24, 48), resolution=24, padding=0.5)
    out = marching_primitives(sdf, MPParams(workers=1, optimizer="reference"))
    assert len(out) == 1
    assert _occupancy_iou(out, [truth], sdf, n=48) >= 0.85


def _moved(state: SQState, step: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SQState:
    """``state`` moved by an LM step (11,), as the compiled LM moves it (``apply_step``)."""
    x8, rot = apply_step(state.boxed(), state.rot, step, lb, ub)
    return SQState(x8[0:2], x8[2:5], rot, x8[5:8])


def _normal(state: SQState, s: Samples) -> tuple[float, np.ndarray, np.ndarray]:
    """Cost, J^T J and J^T r of the samples at ``state`` (the kernel the LM uses)."""
    return normal_equations(s.arrays()[1], state.boxed(), state.rot, False)


def _central_jacobian(state: SQState, s: Samples, h: float) -> np.ndarray:
    """(11, n) central differences of the residual over the 11 LM parameters (step h)."""
    free = np.full(8, np.inf)
    jac = np.zeros((11, s.sdf.shape[0]))
    for k in range(11):
        step = np.zeros(11)
        step[k] = h
        plus = residual(_moved(state, step, -free, free), s)
        step[k] = -h
        jac[k] = (plus - residual(_moved(state, step, -free, free), s)) / (2 * h)
    return jac


@pytest.mark.parametrize(("e1", "e2"), [(0.3, 1.5), (1.0, 1.0), (1.8, 0.2), (0.05, 0.1)])
def test_analytic_jacobian_matches_central_differences(e1: float, e2: float) -> None:
    rng = np.random.default_rng(0)
    state = SQState(
        np.array([e1, e2]),
        np.array([0.3, 0.2, 0.1]),
        Rotation.from_euler("ZYX", [0.4, -0.3, 1.1]).as_matrix(),
        np.array([0.1, -0.05, 0.02]),
    )
    pts = np.ascontiguousarray(state.t[:, None] + rng.normal(size=(3, 500)) * 0.2)
    s = Samples(pts, rng.normal(size=500) * 0.01, rng.random(500), 10.0)
    cost, hess, grad = _normal(state, s)
    r = residual(state, s)
    jac = _central_jacobian(state, s, 1e-6)
    assert cost == pytest.approx(float(r @ r), rel=1e-12)
    np.testing.assert_allclose(grad, jac @ r, rtol=1e-5, atol=1e-7 * np.abs(jac @ r).max())
    np.testing.assert_allclose(hess, jac @ jac.T, rtol=1e-5, atol=1e-7 * np.abs(jac @ jac.T).max())


@pytest.mark.parametrize(("e1", "e2"), [(0.1, 0.1), (1.0, 1.0)])
def test_truncated_samples_give_the_plain_clipped_residual(e1: float, e2: float) -> None:
    """The kernels skip the distance of samples at least T from the SQ's box (it clips to T
    there); cost and normal equations must still be those of the plain clipped residual."""
    rng = np.random.default_rng(3)
    state = SQState(
        np.array([e1, e2]),
        np.array([0.3, 0.05, 0.1]),
        Rotation.from_euler("ZYX", [0.7, 0.2, -0.4]).as_matrix(),
        np.array([0.0, 0.1, 0.0]),
    )
    pts = np.ascontiguousarray(state.t[:, None] + rng.uniform(-0.5, 0.5, size=(3, 2000)))
    s = Samples(pts, rng.normal(size=2000) * 0.02, rng.random(2000), 0.05)
    r = residual(state, s)
    gap = np.linalg.norm(
        np.maximum(np.abs(state.rot.T @ (pts - state.t[:, None])) - state.scale[:, None], 0.0),
        axis=0,
    )
    assert np.count_nonzero(gap >= s.truncation) > 1000  # most samples take the shortcut
    cost, hess, grad = _normal(state, s)
    assert cost == pytest.approx(float(r @ r), rel=1e-12)
    assert s.cost(state) == cost
    jac = _central_jacobian(state, s, 1e-7)
    np.testing.assert_allclose(grad, jac @ r, rtol=1e-5, atol=1e-7 * np.abs(jac @ r).max())
    np.testing.assert_allclose(hess, jac @ jac.T, rtol=1e-5, atol=1e-7 * np.abs(jac @ jac.T).max())


@pytest.mark.parametrize(
    ("e1", "e2"), [(0.05, 0.1), (0.3, 1.5), (1.0, 1.0), (1.8, 0.2), (2.0, 2.0), (0.9, 1.1)]
)
def test_radial_bounds_enclose_the_radial_distance(e1: float, e2: float) -> None:
    """The logarithm-free bounds the kernels use to skip samples hold at points inside, on
    and outside the SQ, including its centre (where F sits on its floor)."""
    rng = np.random.default_rng(11)
    rot = Rotation.from_euler("ZYX", [0.3, -0.8, 0.5]).as_matrix()
    t = np.array([0.1, -0.2, 0.05])
    a = np.array([0.3, 0.05, 0.12])
    pts = t[:, None] + rng.uniform(-0.5, 0.5, size=(3, 4000)) * rng.choice(
        [0.05, 0.3, 1.0], size=4000
    )
    pts = np.ascontiguousarray(np.concatenate([pts, t[:, None]], axis=1))
    d = distances(pts, rot, t, e1, e2, a)
    inv_a = 1.0 / a
    gf = g_floor(e1)
    for i in range(pts.shape[1]):
        d_lo, d_hi = radial_bounds(*local_point(pts, i, rot, t), inv_a, e1, e2, gf)
        slack = 1e-12 * (1.0 + abs(d[i]))
        assert d_lo - slack <= d[i] <= d_hi + slack, (i, d_lo, d[i], d_hi)
        for limit in (0.01, 0.05, 0.2):
            sure = decided(d_lo, d_hi, limit)
            assert sure == 0.0 or (sure > 0 and d[i] >= limit) or (sure < 0 and d[i] <= -limit)


def test_radial_bounds_are_exact_for_an_ellipsoid() -> None:
    """For e1 = e2 = 1 the lower bound is the ellipsoid norm itself, so it equals d."""
    rng = np.random.default_rng(12)
    a = np.array([0.4, 0.2, 0.1])
    pts = np.ascontiguousarray(rng.uniform(-0.6, 0.6, size=(3, 500)))
    rot, t = np.eye(3), np.zeros(3)
    d = distances(pts, rot, t, 1.0, 1.0, a)
    lows = np.array(
        [
            radial_bounds(*local_point(pts, i, rot, t), 1.0 / a, 1.0, 1.0, g_floor(1.0))[0]
            for i in range(pts.shape[1])
        ]
    )
    np.testing.assert_allclose(lows, d, rtol=1e-12, atol=1e-12)


def test_active_band_is_the_plain_band_filter() -> None:
    """active_band skips voxels far from the SQ's box; its output must be exactly the voxels
    with a finite SDF and |d| < band, in C order, with their distances."""
    rng = np.random.default_rng(4)
    x, y, z = (np.linspace(-0.6, 0.6, n) for n in (23, 19, 21))
    sdf_box = rng.normal(size=(23, 19, 21)) * 0.05
    sdf_box[rng.random(sdf_box.shape) < 0.1] = np.nan
    rot = Rotation.from_euler("ZYX", [0.5, -0.3, 0.9]).as_matrix()
    t = np.array([0.05, -0.02, 0.1])
    a = np.array([0.4, 0.08, 0.15])
    gx, gy, gz = np.meshgrid(x, y, z, indexing="ij")
    grid_pts = np.ascontiguousarray(np.stack([gx.ravel(), gy.ravel(), gz.ravel()]))
    for e1, e2 in [(0.1, 0.2), (1.0, 1.0), (1.7, 0.6)]:
        d = distances(grid_pts, rot, t, e1, e2, a)
        keep = np.isfinite(sdf_box.ravel()) & (np.abs(d) < 0.1)
        x8 = np.concatenate([[e1, e2], a, t])
        for parallel in (False, True):
            pts, obs, dist = active_band(Window(x, y, z, sdf_box), x8, rot, 0.1, parallel)
            np.testing.assert_array_equal(pts, grid_pts[:, keep])
            np.testing.assert_array_equal(obs, sdf_box.ravel()[keep])
            np.testing.assert_array_equal(dist, d[keep])


def test_iteration_setup_is_the_numpy_form() -> None:
    """The compiled per-iteration set-up of a region fit equals, bit for bit, the numpy form
    it replaced: the band of the SQ's grown box, the outlier weights and the scale bounds;
    serial and threaded alike."""
    rng = np.random.default_rng(6)
    axes = tuple(np.linspace(-1.0, 1.0, 41) for _ in range(3))
    spacing = 2.0 / 40
    values = rng.normal(size=(41, 41, 41)) * 0.05
    values[rng.random(values.shape) < 0.05] = np.nan
    lo, hi = np.array([3, 5, 2]), np.array([35, 30, 38])
    t_lb = np.array([axes[d][lo[d]] for d in range(3)])
    t_ub = np.array([axes[d][hi[d]] for d in range(3)])
    corners = np.array(
        [
            [x, y, z]
            for x in (t_lb[0], t_ub[0])
            for y in (t_lb[1], t_ub[1])
            for z in (t_lb[2], t_ub[2])
        ]
    )
    lb = np.concatenate([[0.01, 0.01], [0.06] * 3, t_lb])
    ub = np.concatenate([[2.0, 2.0], [1.0] * 3, t_ub])
    trunc, band, sigma2, w = 0.06, 0.18, 0.003, 0.99
    const = w / ((1.0 - w) * (2.0 * np.pi * sigma2) ** -0.5 * trunc)
    box = PaddedBox(values, *axes, spacing, lo, hi)
    bounds = FitBounds(corners, lb, ub, 1.0)
    for seed in range(5):
        r = np.random.default_rng(seed)
        rot = Rotation.from_euler("ZYX", r.uniform(-np.pi, np.pi, 3)).as_matrix()
        x8 = np.concatenate(
            [r.uniform(0.1, 1.9, 2), r.uniform(0.05, 0.5, 3), r.uniform(-0.3, 0.3, 3)]
        )
        pts, obs, weight, sqrt_w, ub_x, x8_c = iteration_setup(
            box, x8, rot, band, trunc, sigma2, const, bounds, 0
        )
        # The threaded scan (parallel_min = 1: every window) gives the same arrays, bit for bit.
        for serial, threaded in zip(
            (pts, obs, weight, sqrt_w, ub_x, x8_c),
            iteration_setup(box, x8, rot, band, trunc, sigma2, const, bounds, 1),
            strict=True,
        ):
            np.testing.assert_array_equal(serial, threaded)
        # numpy form: the grown box's index range, the band, weights, bounds
        half = np.abs(rot) @ (x8[2:5] + band)
        i0 = np.maximum(lo, np.ceil((x8[5:8] - half - axes[0][0]) / spacing - 1e-9).astype(int))
        i1 = np.minimum(hi, np.floor((x8[5:8] + half - axes[0][0]) / spacing + 1e-9).astype(int))
        gx, gy, gz = np.meshgrid(*(axes[d][i0[d] : i1[d] + 1] for d in range(3)), indexing="ij")
        grid_pts = np.ascontiguousarray(np.stack([gx.ravel(), gy.ravel(), gz.ravel()]))
        sub = values[i0[0] : i1[0] + 1, i0[1] : i1[1] + 1, i0[2] : i1[2] + 1].ravel()
        d = distances(grid_pts, rot, x8[5:8], x8[0], x8[1], x8[2:5])
        keep = np.isfinite(sub) & (np.abs(d) < band)
        assert (
            np.count_nonzero(keep) > 100 and np.count_nonzero(sub[keep] < 0.0) > 10
        )  # a real band
        np.testing.assert_array_equal(pts, grid_pts[:, keep])
        np.testing.assert_array_equal(obs, sub[keep])
        want = np.ones(np.count_nonzero(keep))
        inside = sub[keep] < 0.0
        diff = np.clip(d[keep][inside], -trunc, trunc) - sub[keep][inside]
        p = np.exp(-(diff * diff) / (2.0 * sigma2))
        want[inside] = p / (const + p)
        # numpy's exp is its own SIMD code, chosen by the CPU; the kernel's is LLVM's libm:
        # they may differ by an ulp on some CPUs (seen on an AMD EPYC), so not bit for bit.
        np.testing.assert_allclose(weight, want, rtol=1e-14, atol=0)
        np.testing.assert_allclose(sqrt_w, np.sqrt(want), rtol=1e-14, atol=0)
        limit = np.maximum(np.minimum(np.abs((corners - x8[5:8]) @ rot).mean(axis=0), 1.0), lb[2:5])
        np.testing.assert_array_equal(ub_x, np.concatenate([ub[:2], limit, ub[5:]]))
        np.testing.assert_array_equal(x8_c, np.clip(x8, lb, ub_x))
        ends = rot * x8[2:5]
        ends_pts = np.concatenate([x8[5:8, None] - ends, x8[5:8, None] + ends], axis=1)
        np.testing.assert_array_equal(
            size_valid(x8, rot, t_lb, t_ub, trunc),
            np.concatenate(
                [ends_pts.min(axis=1) >= t_lb - trunc, ends_pts.max(axis=1) <= t_ub + trunc]
            ),
        )


def test_kernel_distance_matches_superquadric_radial_distance() -> None:
    rng = np.random.default_rng(1)
    sq = Superquadric((0.4, 1.3), (0.3, 0.2, 0.1), _pose((20.0, -35.0, 50.0), (0.1, 0.2, -0.1)))
    pts = sq.position + rng.normal(size=(300, 3)) * 0.3
    s = Samples(np.ascontiguousarray(pts.T), np.zeros(300), np.ones(300), 1e9)
    state = SQState(np.array(sq.epsilon), np.array(sq.scale), sq.rotation, sq.position)
    np.testing.assert_allclose(residual(state, s), sq.radial_distance(pts), rtol=1e-9, atol=1e-12)


def test_axis_mismatch_candidates_of_an_ellipsoid_are_the_same_shape() -> None:
    """With e1 = e2 = 1 a cyclic relabelling of the axes describes exactly the same solid."""
    rng = np.random.default_rng(2)
    state = SQState(
        np.array([1.0, 1.0]),
        np.array([0.3, 0.2, 0.1]),
        Rotation.from_euler("ZYX", [0.3, 0.2, -0.4]).as_matrix(),
        np.array([0.0, 0.1, 0.0]),
    )
    pts = np.ascontiguousarray(rng.normal(size=(3, 200)) * 0.3)
    s = Samples(pts, np.zeros(200), np.ones(200), 1e9)
    cands = switch_candidates(state)
    assert len(cands) == 2  # no two semi-axes within 20%: no duality candidate
    for c in cands:
        np.testing.assert_allclose(residual(c, s), residual(state, s), rtol=1e-9, atol=1e-12)


def test_duality_candidate_for_equal_sides() -> None:
    """A square cross-section (e2 small, a1 = a2) gets its 45-degree dual with exponent 2 - e2."""
    state = SQState(np.array([0.5, 0.2]), np.array([0.2, 0.2, 0.1]), np.eye(3), np.zeros(3))
    cands = switch_candidates(state)
    dual = [c for c in cands if abs(c.eps[1] - 1.8) < 1e-12]
    assert len(dual) == 1
    d = dual[0]
    assert d.scale[0] == d.scale[1] and d.scale[2] == pytest.approx(0.1)
    np.testing.assert_allclose(d.rot[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    assert abs(float(d.rot[:, 0] @ [1.0, 0.0, 0.0])) == pytest.approx(np.cos(np.pi / 4))


@pytest.mark.parametrize("euler", [(0.3, -0.2, 1.0), (2.5, 1.2, -3.0), (0.1, np.pi / 2, 0.0)])
def test_euler_zyx_is_intrinsic_both_ways(euler) -> None:
    rot = eul2rotm(euler)
    z, y, x = euler

    def rz(a: float) -> np.ndarray:
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    def ry(a: float) -> np.ndarray:
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rx(a: float) -> np.ndarray:
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    np.testing.assert_allclose(rot, rz(z) @ ry(y) @ rx(x), atol=1e-12)
    np.testing.assert_allclose(eul2rotm(rotm2eul(rot)), rot, atol=1e-9)  # also at gimbal lock


def test_marching_stops_on_an_sdf_with_no_inside() -> None:
    sdf = SDFGrid(np.full((10, 10, 10), 0.03), np.zeros(3), 0.01, 0.03)
    assert marching_primitives(sdf, MPParams(workers=1)) == []


def test_progress_is_reported() -> None:
    sdf = compute_sdf(box_chair(leg=0.08, seat_thickness=0.08), resolution=32)
    seen: list[tuple[float, str]] = []
    marching_primitives(sdf, MPParams(workers=1), progress=lambda f, m: seen.append((f, m)))
    assert seen and seen[-1][0] == 1.0
    assert all(0.0 <= f <= 1.0 for f, _ in seen)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"truncation_ratio": 0.0},
        {"truncation_ratio": float("nan")},
        {"padding_voxels": -1},
        {"min_area": 0},
        {"max_division": 0},
        {"scale_init_ratio": -0.1},
        {"w": 1.0},
        {"tolerance": 0.0},
        {"max_switch": -1},
        {"max_opti_iter": 0},
        {"max_iter": 0},
        {"active_multiplier": float("inf")},
        {"conn_ratio": 1.0},
        {"workers": -1},
        {"max_iter": 2.5},
        {"optimizer": "newton"},
        {"shell_offset_voxels": -1.0},
        {"shell_offset_voxels": float("nan")},
    ],
)
def test_bad_params_are_rejected(kwargs) -> None:
    with pytest.raises(InvalidInput):
        MPParams(**kwargs)


def test_bad_inputs_are_rejected() -> None:
    sdf = SDFGrid(np.full((8, 8, 8), np.nan), np.zeros(3), 0.01, 0.03)
    with pytest.raises(InvalidInput):
        marching_primitives(sdf, MPParams())
    with pytest.raises(InvalidInput):
        marching_primitives(SDFGrid(np.zeros((8, 8, 8)), np.zeros(3), 0.01, 0.03), {"w": 0.9})  # type: ignore[arg-type]
    with pytest.raises(InvalidInput):
        eul2rotm([0.0, 1.0])
