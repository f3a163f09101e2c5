"""Superquadric grasp candidates (paper Sec. IV-B) on shapes with known answers.

Spot gripper: finger length L = 0.09 m, so the stand-off is l_t = 0.3 L = 27 mm. Grasp frame:
+x the approach (palm toward the object), z the jaw closing axis, y = z x x.

Independent checks use trimesh meshes (a box, a cylinder, a fine triangulation of the SQ)
and trimesh's closest-point query, not the sampler's own curve.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.integrate import quad

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_sampling import (
    PAPER_SAMPLING,
    SamplingParams,
    SuperellipsePath,
    level_section,
    sample_candidates,
    sample_planes,
    sample_superquadric,
    superellipse_samples,
    turned_candidates,
    turns,
)
from sqgrasp.core.gripper import PANDA, SPOT
from sqgrasp.core.shapes import superquadric_mesh
from sqgrasp.core.superquadric import Superquadric, inside_outside_local
from sqgrasp.core.transforms import matrix_from_pq

L_T = 0.3 * SPOT.finger_length  # 27 mm


def sq_at(eps, scale, pose=None) -> Superquadric:
    return Superquadric(tuple(eps), tuple(scale), np.eye(4) if pose is None else pose)


def tilted_pose() -> np.ndarray:
    return matrix_from_pq([0.3, -0.2, 0.5], [0.8, 0.2, -0.4, 0.3])


def positions(g: np.ndarray) -> np.ndarray:
    return g[:, :3, 3]


def feet(g: np.ndarray, tolerance: float = L_T) -> np.ndarray:
    """(n, 3) points the candidates stand off from: position + l_t * approach."""
    return g[:, :3, 3] + tolerance * g[:, :3, 0]


def closest_on(mesh: trimesh.Trimesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    closest, dist, _ = trimesh.proximity.ProximityQuery(mesh).on_surface(points)
    return closest, dist


def angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", u, v), -1.0, 1.0)))


# ---------------------------------------------------------------- frames and counts


@pytest.mark.parametrize("eps", [(0.1, 0.1), (0.5, 1.0), (1.0, 1.0), (1.0, 0.3), (1.6, 1.9)])
def test_frames_are_right_handed_and_close_along_the_shortest_axis(eps) -> None:
    sq = sq_at(eps, (0.2, 0.04, 0.12), tilted_pose())
    g = sample_superquadric(sq, SPOT)
    rot = g[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", rot, rot), np.tile(np.eye(3), (len(g), 1, 1)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    np.testing.assert_array_equal(g[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (len(g), 1)))
    # Shortest axis is the SQ's y (0.04 m): every grasp closes along it.
    np.testing.assert_allclose(np.abs(rot[:, :, 2] @ sq.rotation[:, 1]), 1.0, atol=1e-12)
    # ... and lies in the cross-section through the centre perpendicular to it.
    np.testing.assert_allclose((positions(g) - sq.position) @ sq.rotation[:, 1], 0.0, atol=1e-12)


def test_counts_default_and_configurable() -> None:
    flat = sq_at((1, 1), (0.2, 0.1, 0.03))  # 2nd shortest 0.1 is far from 0.03
    assert len(sample_superquadric(flat, SPOT)) == 50
    assert len(sample_superquadric(flat, SPOT, SamplingParams(per_sq=12))) == 12
    # 2nd shortest within 25% of the shortest: a second plane perpendicular to it.
    bar = sq_at((1, 1), (0.3, 0.034, 0.03))
    assert sample_planes(bar, SamplingParams()) == [(2, 50), (1, 20)]  # the reference's 20
    assert len(sample_superquadric(bar, SPOT)) == 70
    assert len(sample_superquadric(bar, SPOT, SamplingParams(second_plane_per_sq=None))) == 100
    # Strictly within: a ratio of exactly 25% is not (the reference's strict '<').
    edge = sq_at((1, 1), (0.3, 0.0375, 0.03))
    assert sample_planes(edge, SamplingParams()) == [(2, 50)]
    assert sample_planes(edge, SamplingParams(second_plane_ratio=0.3)) == [(2, 50), (1, 20)]


def test_second_plane_candidates_close_along_the_second_shortest_axis() -> None:
    sq = sq_at((1, 1), (0.034, 0.3, 0.03), tilted_pose())
    g = sample_superquadric(sq, SPOT, SamplingParams(second_plane_per_sq=50))
    z = g[:, :3, 2]
    first, second = np.abs(z[:50] @ sq.rotation[:, 2]), np.abs(z[50:] @ sq.rotation[:, 0])
    np.testing.assert_allclose(first, 1.0, atol=1e-12)
    np.testing.assert_allclose(second, 1.0, atol=1e-12)


def test_sample_candidates_indexes_the_sqs() -> None:
    sqs = [
        sq_at((1, 1), (0.2, 0.1, 0.03)),
        sq_at((0.2, 0.2), (0.3, 0.034, 0.03)),
        sq_at((1, 0.5), (0.1, 0.2, 0.05)),
    ]
    g, idx = sample_candidates(sqs, SPOT)
    assert g.shape == (170, 4, 4) and idx.dtype == np.int64
    assert np.bincount(idx).tolist() == [50, 70, 50]
    for i, sq in enumerate(sqs):
        np.testing.assert_array_equal(g[idx == i], sample_superquadric(sq, SPOT))
    g0, i0 = sample_candidates([], SPOT)
    assert g0.shape == (0, 4, 4) and i0.shape == (0,)


def test_deterministic_and_no_duplicates() -> None:
    sqs = [sq_at((0.1, 0.3), (0.05, 0.05, 0.3), tilted_pose()), sq_at((1.2, 0.8), (0.2, 0.1, 0.03))]
    a, ia = sample_candidates(sqs, SPOT)
    b, ib = sample_candidates(sqs, SPOT)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ia, ib)
    # No two candidates share both position and closing axis (the reference drew angles with
    # replacement and produced repeats).
    key = np.hstack([positions(a), np.abs(a[:, :3, 2])])
    d = np.linalg.norm(key[:, None] - key[None], axis=2) + np.eye(len(a))
    assert d.min() > 1e-3


def test_a_moved_sq_moves_its_candidates() -> None:
    pose = tilted_pose()
    for eps in ((0.2, 0.1), (1.0, 1.5)):
        local = sample_superquadric(sq_at(eps, (0.2, 0.1, 0.03)), SPOT)
        moved = sample_superquadric(sq_at(eps, (0.2, 0.1, 0.03), pose), SPOT)
        np.testing.assert_allclose(moved, pose @ local, atol=1e-12)


def test_tolerance_scales_with_finger_length() -> None:
    sq = sq_at((1, 1), (0.2, 0.2, 0.05))
    for gripper, ratio in ((SPOT, 0.3), (PANDA, 0.3), (SPOT, 0.5)):
        g = sample_superquadric(sq, gripper, SamplingParams(tolerance_ratio=ratio))
        np.testing.assert_allclose(
            np.linalg.norm(positions(g), axis=1), 0.2 + ratio * gripper.finger_length, atol=1e-12
        )


# ---------------------------------------------------------------- known answers


def test_circle_known_answer() -> None:
    """Cylinder-like SQ, radius 0.2, height 0.1: the cross-section is the circle of radius 0.2,
    candidates at radius 0.2 + l_t, 360/50 degrees apart from +x, approaching the axis."""
    sq = sq_at((0.1, 1.0), (0.2, 0.2, 0.05))
    g = sample_superquadric(sq, SPOT)
    p = positions(g)
    np.testing.assert_allclose(np.linalg.norm(p[:, :2], axis=1), 0.2 + L_T, atol=1e-12)
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-15)
    ang = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    np.testing.assert_allclose(ang, (np.arange(50) + 0.5) * 2 * np.pi / 50, atol=1e-6)
    np.testing.assert_allclose(
        g[:, :3, 0], -p / np.linalg.norm(p, axis=1, keepdims=True), atol=1e-6
    )
    # Independent: a trimesh cylinder of the same size is l_t away along the approach.
    cyl = trimesh.creation.cylinder(radius=0.2, height=0.1, sections=720)
    closest, dist = closest_on(cyl, p)
    np.testing.assert_allclose(dist, L_T, atol=5e-5)
    assert angle_deg(closest - p, g[:, :3, 0]).max() < 0.3


@pytest.mark.parametrize("eps", [(1.0, 1.0), (1.0, 1.4), (0.7, 1.8), (1.3, 0.6), (0.4, 0.25)])
def test_offset_along_the_normal_of_the_sq_surface(eps) -> None:
    """On any SQ (convex for eps <= 2) the candidate stands exactly l_t off the surface along
    the outward normal: checked against a fine triangulation of the SQ, tilted in space."""
    sq = sq_at(eps, (0.15, 0.1, 0.04), tilted_pose())
    g = sample_superquadric(sq, SPOT)
    mesh = superquadric_mesh(sq, 128, 256)
    closest, dist = closest_on(mesh, positions(g))
    curve = ~_on_straight_segment(sq, g)
    # Triangulation error (chord sagitta) ~0.1 mm at this resolution; straight segments of
    # box-like SQs deviate from the true curve by up to ~1 mm.
    np.testing.assert_allclose(dist[curve], L_T, atol=2e-4)
    np.testing.assert_allclose(dist[~curve], L_T, atol=1.5e-3)
    assert angle_deg(closest - positions(g), g[:, :3, 0])[curve].max() < 1.5
    # The foot point lies on the analytic surface, F = 1.
    f = sq.inside_outside(feet(g))
    np.testing.assert_allclose(f[curve], 1.0, atol=1e-9)


def _on_straight_segment(sq: Superquadric, g: np.ndarray) -> np.ndarray:
    """Candidates whose foot lies off the analytic curve (on an eps < 1 asymptotic segment)."""
    return np.abs(sq.inside_outside(feet(g)) - 1.0) > 1e-9


def test_box_like_sq_known_answer() -> None:
    """A box-like SQ (eps 0.02) of half sizes 0.2 x 0.1 x 0.03: candidates on the flat sides
    face them squarely, l_t off, evenly spaced; checked against a trimesh box."""
    sq = sq_at((0.02, 0.02), (0.2, 0.1, 0.03), tilted_pose())
    g = sample_superquadric(sq, SPOT)
    box = trimesh.creation.box(extents=[0.4, 0.2, 0.06], transform=sq.object_from_sq)
    closest, dist = closest_on(box, positions(g))
    local_x = g[:, :3, 0] @ sq.rotation  # approach in the SQ frame
    flat = np.abs(local_x).max(axis=1) > np.cos(np.radians(1.0))
    # All but the few candidates at the rounded corners face a side within 1 degree.
    assert flat.sum() >= 46, flat.sum()
    np.testing.assert_allclose(dist[flat], L_T, atol=1e-3)
    assert angle_deg(closest - positions(g), g[:, :3, 0])[flat].max() < 2.0
    # Sides get candidates in proportion to their length: perimeter 1.2 m, so the two 0.4 m
    # sides get 50 * 0.8 / 1.2 = 33 and the two 0.2 m sides 17, less the rounded corners'.
    long_side = np.abs(local_x[:, 1]) > 0.99
    short_side = np.abs(local_x[:, 0]) > 0.99
    assert 31 <= long_side.sum() <= 34 and 15 <= short_side.sum() <= 17
    assert (long_side | short_side).sum() >= 46
    # On a box every candidate is outside, no nearer than l_t (corners are rounded inward).
    assert dist.min() > L_T - 1e-3


def test_box_boundary_points_meet_the_derivative_threshold() -> None:
    """For eps < 1 the curve is cut where the scaled derivative reaches the threshold:
    |dy/dw| = 4 eps b at the right boundary point, |dx/dw| = 4 eps a at the top one."""
    a, b = 0.2, 0.1
    for eps in (0.05, 0.3, 0.7):
        q = SuperellipsePath(a, b, eps, threshold=4.0).quarter
        w_r = np.arctan2((q.p_right[1] / b) ** (1 / eps), (q.p_right[0] / a) ** (1 / eps))
        w_t = np.arctan2((q.p_top[1] / b) ** (1 / eps), (q.p_top[0] / a) ** (1 / eps))
        dy = b * eps * np.sin(w_r) ** (eps - 1) * np.cos(w_r)
        dx = a * eps * np.cos(w_t) ** (eps - 1) * np.sin(w_t)
        assert dy == pytest.approx(4 * eps * b, rel=1e-6)
        assert dx == pytest.approx(4 * eps * a, rel=1e-6)
        # The segments run from the boundary points to the axis ends (a, 0) and (0, b).
        assert q.seg_right == pytest.approx(np.hypot(a - q.p_right[0], q.p_right[1]))
        assert q.seg_top == pytest.approx(np.hypot(q.p_top[0], b - q.p_top[1]))
    # A larger threshold moves the boundary point toward the axis end: longer curved part.
    assert (
        SuperellipsePath(a, b, 0.3, 8.0).quarter.curve_length
        > SuperellipsePath(a, b, 0.3, 4.0).quarter.curve_length
    )
    # eps >= 1: no discontinuity, no segments.
    q1 = SuperellipsePath(a, b, 1.0).quarter
    assert q1.seg_right == q1.seg_top == 0.0


@pytest.mark.parametrize("eps", [0.1, 0.6, 1.0, 1.7])
def test_even_arc_length_spacing(eps) -> None:
    """Path points are equally spaced in arc length around the whole cross-section; the
    reference arc length is integrated independently with scipy quad."""
    a, b, n = 0.2, 0.1, 40
    path = SuperellipsePath(a, b, eps)
    q = path.quarter
    _, _, pts = superellipse_samples(a, b, eps, n, L_T)

    def speed(w: float) -> float:
        c, s = np.cos(w), np.sin(w)
        return float(np.hypot(a * eps * c ** (eps - 1) * s, b * eps * s ** (eps - 1) * c))

    w_lo, w_hi = (0.0, np.pi / 2)
    if q.seg_right > 0:
        w_lo = np.arctan2((q.p_right[1] / b) ** (1 / eps), (q.p_right[0] / a) ** (1 / eps))
        w_hi = np.pi / 2 - w_lo
    curve = quad(speed, w_lo, w_hi, limit=200)[0]
    assert q.curve_length == pytest.approx(curve, rel=1e-5)
    assert path.length == pytest.approx(4 * (q.seg_right + curve + q.seg_top), rel=1e-5)
    # Consecutive samples: chords equal the spacing except where they cut a corner.
    chords = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    spacing = path.length / n
    assert chords.max() <= spacing * (1 + 1e-5)  # the arc table's interpolation error
    assert np.median(chords) == pytest.approx(spacing, rel=2e-3)


@pytest.mark.parametrize("eps", [0.1, 1.0, 1.5])
def test_quadrants_are_symmetric(eps) -> None:
    """With an even count the candidate set is its own mirror image about both in-plane axes."""
    sq = sq_at((1.0, eps), (0.2, 0.1, 0.03))
    g = sample_superquadric(sq, SPOT, SamplingParams(per_sq=48))
    key = np.hstack([positions(g), g[:, :3, 0]])
    for mirror in (np.diag([-1.0, 1, 1]), np.diag([1.0, -1, 1])):
        mk = np.hstack([positions(g) @ mirror, g[:, :3, 0] @ mirror])
        d = np.linalg.norm(key[:, None] - mk[None], axis=2)
        assert d.min(axis=1).max() < 1e-9
    # 48 = 12 per quadrant, none on an axis.
    p = positions(g)
    assert np.abs(p[:, :2]).min() > 1e-3
    quadrant = (p[:, 0] < 0).astype(int) * 2 + (p[:, 1] < 0)
    assert np.bincount(quadrant).tolist() == [12, 12, 12, 12]


# ---------------------------------------------------------------- richer candidates


def test_every_axis_the_jaws_span_gets_its_plane() -> None:
    """A rail 6 x 50 x 8 cm: the paper samples the plane across x only (8 cm is not within
    25% of 6 cm); the 9 cm Spot jaws also span z, so its plane (closing along z) is added."""
    rail = sq_at((0.1, 0.1), (0.03, 0.25, 0.04))
    assert sample_planes(rail, SamplingParams()) == [(0, 50)]  # no gripper: the paper's
    assert sample_planes(rail, SamplingParams(), SPOT.opening) == [(0, 50), (2, 20)]
    assert sample_planes(rail, PAPER_SAMPLING, SPOT.opening) == [(0, 50)]
    g = sample_superquadric(rail, SPOT)
    closing = g[:, :3, 2]
    np.testing.assert_allclose(np.abs(closing[:50, 0]), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(closing[50:, 2]), 1.0, atol=1e-12)
    # A panda (8 cm) does not span 8 cm: the strict inequality keeps the paper's plane only.
    assert sample_planes(rail, SamplingParams(), PANDA.opening) == [(0, 50)]


def test_turned_copies_keep_the_foot_and_turn_about_their_own_axes() -> None:
    sq = sq_at((0.5, 1.0), (0.2, 0.04, 0.12), tilted_pose())
    base = sample_superquadric(sq, SPOT, PAPER_SAMPLING)
    idx = np.arange(len(base)) % 3
    params = SamplingParams(tilts_deg=(15.0,), rolls_deg=(10.0, 20.0), swings_deg=())
    spins = turns(params)
    assert [(a, round(np.degrees(t))) for a, t in spins] == [
        (1, 15),
        (1, -15),
        (0, 10),
        (0, -10),
        (0, 20),
        (0, -20),
    ]
    g, owner = turned_candidates(base, idx, SPOT, params)
    assert g.shape == (len(spins) * len(base), 4, 4)
    np.testing.assert_array_equal(owner, np.tile(idx, len(spins)))
    n = len(base)
    for t, (axis, angle) in enumerate(spins):
        part = g[t * n : (t + 1) * n]
        np.testing.assert_allclose(feet(part), feet(base), atol=1e-12)  # same surface point
        rel = np.einsum("nji,njk->nik", base[:, :3, :3], part[:, :3, :3])
        # The turn's own axis is fixed, the angle is the one asked for.
        np.testing.assert_allclose(rel[:, :, axis], np.tile(np.eye(3)[axis], (n, 1)), atol=1e-12)
        cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
        np.testing.assert_allclose(np.arccos(np.clip(cos, -1, 1)), abs(angle), atol=1e-9)
        np.testing.assert_allclose(np.linalg.det(part[:, :3, :3]), 1.0, atol=1e-12)
    empty, none = turned_candidates(base, idx, SPOT, PAPER_SAMPLING)
    assert empty.shape == (0, 4, 4) and none.shape == (0,)
    # Grasps standing further off (the plan's fingertip copies) turn about their own feet.
    stand = np.where(np.arange(n) % 2 == 0, L_T, 0.75 * SPOT.finger_length)
    far = base.copy()
    far[:, :3, 3] -= (stand - L_T)[:, None] * base[:, :3, 0]
    g, _ = turned_candidates(far, idx, SPOT, params, stand)
    for t in range(len(spins)):
        np.testing.assert_allclose(feet(g[t * n : (t + 1) * n], stand[:, None]), feet(base))


def _rod_about_x(turn_deg: float, eps2: float = 1.0, b: float = 0.011) -> Superquadric:
    """A horizontal rod along the object's y (its SQ z), its section axes turned by
    ``turn_deg`` about the rod: where Marching Primitives puts them is arbitrary."""
    pose = np.eye(4)
    t = np.radians(turn_deg)
    pose[:3, :3] = np.column_stack(
        [
            [np.cos(t), 0.0, np.sin(t)],
            [-np.sin(t), 0.0, np.cos(t)],
            [0.0, -1.0, 0.0],
        ]
    )
    pose[:3, 3] = [0.4, 0.0, 0.2]
    return sq_at((0.3, eps2), (0.011, b, 0.06), pose)


def test_a_round_rod_gets_level_planes_whatever_its_section_axes() -> None:
    for turn in (0.0, 25.0, 70.0, 133.0):
        rod = _rod_about_x(turn)
        level = level_section(rod, SPOT.opening)
        assert level is not None
        # Its x is the object's up as seen across the rod (here the up itself).
        x_axis = level.object_from_sq[:3, 0]
        assert abs(x_axis[2]) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(level.object_from_sq[:3, 2], rod.object_from_sq[:3, 2])
        base = sample_superquadric(rod, SPOT, replace(SamplingParams(), level_plane_per_sq=0))
        g = sample_superquadric(rod, SPOT, SamplingParams())
        assert len(g) == len(base) + 40
        np.testing.assert_array_equal(g[: len(base)], base)
        extra = g[len(base) :]
        # 20 closing along the up (approaching level, across the rod or at its ends) ...
        np.testing.assert_allclose(np.abs(extra[:20, 2, 2]), 1.0, atol=1e-12)
        np.testing.assert_allclose(extra[:20, 2, 0], 0.0, atol=1e-12)
        # ... and 20 closing level across the rod (approaching from above and below).
        np.testing.assert_allclose(np.abs(extra[20:, 0, 2]), 1.0, atol=1e-12)
        # Every foot is on the rod's surface (a round section: any azimuth's radius is 11 mm),
        # to the chords the sampler lays along a box-like profile's flat sides.
        f = feet(extra)
        local = (f - rod.object_from_sq[:3, 3]) @ rod.object_from_sq[:3, :3]
        np.testing.assert_allclose(
            inside_outside_local(local, rod.epsilon, rod.scale), 1.0, atol=0.02
        )
    # A standing rod is levelled to the object's x instead.
    up = np.eye(4)
    up[:3, 3] = [0.1, 0.2, 0.3]
    standing = sq_at((0.3, 1.0), (0.01, 0.01, 0.2), up)
    level = level_section(standing, SPOT.opening)
    assert level is not None
    assert abs(level.object_from_sq[0, 0]) == pytest.approx(1.0, abs=1e-12)


def test_level_planes_follow_the_sections_radius_and_skip_what_is_not_a_round_rod() -> None:
    # An elliptic section (semi-axes 11 and 13 mm): the turned SQ's x-z section lies on the
    # original SQ's surface, its semi-axes the section's radii at those azimuths.
    rod = _rod_about_x(25.0, eps2=0.8, b=0.013)
    level = level_section(rod, SPOT.opening)
    assert level is not None
    c = level.scale[2]
    w = np.linspace(-np.pi / 2, np.pi / 2, 41)
    e1 = rod.epsilon[0]
    cos_p, sin_p = np.cos(w), np.sin(w)
    x = level.scale[0] * np.sign(cos_p) * np.abs(cos_p) ** e1
    z = c * np.sign(sin_p) * np.abs(sin_p) ** e1
    section = np.column_stack([x, np.zeros_like(x), z])  # the turned SQ's x-z section
    world = section @ level.object_from_sq[:3, :3].T + level.object_from_sq[:3, 3]
    local = (world - rod.object_from_sq[:3, 3]) @ rod.object_from_sq[:3, :3]
    np.testing.assert_allclose(inside_outside_local(local, rod.epsilon, rod.scale), 1.0, atol=1e-9)
    assert level.scale[0] != pytest.approx(rod.scale[0], rel=1e-3)  # not the semi-axis itself
    assert level_section(_rod_about_x(25.0, eps2=0.1), SPOT.opening) is None  # square section
    assert level_section(_rod_about_x(25.0, b=0.02), SPOT.opening) is None  # aspect 1.8
    assert level_section(_rod_about_x(25.0, b=0.011), 0.02) is None  # the jaws do not span it
    short = sq_at((0.3, 1.0), (0.01, 0.01, 0.012))
    assert level_section(short, SPOT.opening) is None  # not a rod
    assert len(sample_superquadric(short, SPOT)) == len(
        sample_superquadric(short, SPOT, replace(SamplingParams(), level_plane_per_sq=0))
    )


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kw",
    [
        {"per_sq": 0},
        {"per_sq": 2.5},
        {"per_sq": True},
        {"second_plane_per_sq": 0},
        {"tolerance_ratio": -0.1},
        {"tolerance_ratio": float("nan")},
        {"derivative_threshold": 1.0},
        {"second_plane_ratio": float("inf")},
        {"jaw_plane_per_sq": -1},
        {"level_plane_per_sq": -1},
        {"tilts_deg": (90.0,)},
        {"rolls_deg": (float("nan"),)},
        {"swings_deg": (0.0,)},
    ],
)
def test_bad_params_raise(kw: dict) -> None:
    with pytest.raises(InvalidInput, match=next(iter(kw))):
        SamplingParams(**kw)
