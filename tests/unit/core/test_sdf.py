"""Signed distance fields of shapes with known answers (sphere, boxes, soups, holes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.mesh_io import load_mesh
from sqgrasp.core.sdf import compute_sdf
from sqgrasp.core.shapes import box_mesh

R = 0.3  # sphere radius [m]
DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture(scope="module")
def sphere() -> trimesh.Trimesh:
    # 20480 faces: the chord error (~R * 1.2e-4 = 0.036 mm) is < 0.003 voxel at 48^3.
    return trimesh.creation.icosphere(subdivisions=5, radius=R)


@pytest.fixture(scope="module")
def sphere_sdf(sphere: trimesh.Trimesh):
    return compute_sdf(sphere, resolution=48)


def _box_sdf(p: np.ndarray, half: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Analytic SDF of an axis-aligned box [m]."""
    q = np.abs(p - centre) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


def test_grid_is_fitted_and_coordinates_are_the_samples(
    sphere: trimesh.Trimesh, sphere_sdf
) -> None:
    g = sphere_sdf
    assert g.shape == (48, 48, 48)
    side = float(np.max(sphere.extents)) * 1.25
    np.testing.assert_allclose(g.spacing, side / 47, rtol=1e-12)
    np.testing.assert_allclose(g.origin + 0.5 * side, sphere.bounds.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(g.upper(), g.origin + side, atol=1e-12)
    i, j, k = 5, 17, 40
    np.testing.assert_array_equal(
        g.points().reshape(48, 48, 48, 3)[i, j, k], g.origin + g.spacing * np.array([i, j, k])
    )
    np.testing.assert_allclose(g.truncation, 3.0 * g.spacing, rtol=1e-12)


def test_sphere_matches_analytic_in_band_and_is_clipped_outside(sphere_sdf) -> None:
    g = sphere_sdf
    p, v = g.points(), g.values.ravel()
    analytic = np.linalg.norm(p, axis=1) - R
    band = np.abs(analytic) <= g.truncation - 0.01 * g.spacing
    err_vox = np.abs(v[band] - analytic[band]) / g.spacing
    assert band.sum() > 10_000
    assert err_vox.max() <= 0.01  # chord error of the mesh + rounding, in voxels
    assert np.all(np.abs(v) <= g.truncation + 1e-15)
    far = np.abs(analytic) > g.truncation + 0.01 * g.spacing
    np.testing.assert_array_equal(np.abs(v[far]), g.truncation)
    # Signs right everywhere (no grid point is within the chord error of the surface here).
    assert np.all(np.sign(v) == np.sign(analytic))


def test_band_values_are_exact_point_triangle_distances(
    sphere: trimesh.Trimesh, sphere_sdf
) -> None:
    # Brute force over every face with trimesh's own closest-point-on-triangle routine
    # (trimesh.proximity.closest_point is not used: its candidate search can miss the
    # nearest face by ~1e-7 m).
    g = sphere_sdf
    p, v = g.points(), g.values.ravel()
    idx = np.flatnonzero(np.abs(v) < g.truncation)
    pick = idx[np.random.default_rng(0).choice(len(idx), 40, replace=False)]
    tri = sphere.triangles
    for i in pick:
        foot = trimesh.triangles.closest_point(tri, np.repeat(p[i][None], len(tri), axis=0))
        d = np.min(np.linalg.norm(foot - p[i], axis=1))
        assert abs(abs(v[i]) - d) <= 1e-12, (i, v[i], d)


def test_box_matches_analytic_sdf() -> None:
    half, centre = np.array([0.2, 0.1, 0.05]), np.array([0.01, -0.02, 0.03])
    mesh = box_mesh(2 * half, trimesh.transformations.translation_matrix(centre))
    g = compute_sdf(mesh, resolution=40)
    analytic = np.clip(_box_sdf(g.points(), half, centre), -g.truncation, g.truncation)
    np.testing.assert_allclose(g.values.ravel(), analytic, atol=1e-9)
    assert np.count_nonzero(g.values < 0) > 100  # the box is 5+ voxels thick: it has an inside


@pytest.mark.parametrize("hole_voxels", [0.7, 2.0])
def test_sphere_with_a_hole_keeps_its_inside(sphere: trimesh.Trimesh, hole_voxels: float) -> None:
    # Remove a cap of faces: a hole about 0.7 / 2 voxels across at 48^3 (spacing 15.96 mm;
    # the faces are ~10 mm, so the cap radius is at least one face).
    n_vox = 48
    spacing = 2 * R * 1.25 / (n_vox - 1)
    c = sphere.triangles_center
    keep = np.linalg.norm(c - np.array([0.0, 0.0, R]), axis=1) > max(
        0.5 * hole_voxels * spacing, 8e-3
    )
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    assert not holed.is_watertight and keep.sum() < len(sphere.faces)
    g = compute_sdf(holed, resolution=n_vox)
    analytic = np.linalg.norm(g.points(), axis=1) - R
    wrong = np.sign(g.values.ravel()) != np.sign(analytic)
    assert wrong.mean() < 1e-4
    assert np.count_nonzero(g.values < 0) > 0.9 * np.count_nonzero(analytic < 0)


def test_soup_of_intersecting_boxes_with_flipped_winding() -> None:
    half_a, ca = np.array([0.2, 0.08, 0.08]), np.array([0.0, 0.0, 0.0])
    half_b, cb = np.array([0.06, 0.06, 0.25]), np.array([0.1, 0.02, 0.1])
    a = box_mesh(2 * half_a, trimesh.transformations.translation_matrix(ca))
    b = box_mesh(2 * half_b, trimesh.transformations.translation_matrix(cb))
    b.invert()  # inconsistent winding between the parts
    soup = trimesh.util.concatenate([a, b])
    assert not soup.is_watertight or not soup.is_winding_consistent or soup.body_count == 2
    g = compute_sdf(soup, resolution=48)
    p, v = g.points(), g.values.ravel()
    union = np.minimum(_box_sdf(p, half_a, ca), _box_sdf(p, half_b, cb))
    decided = np.abs(union) > 1e-9
    wrong = np.sign(v[decided]) != np.sign(union[decided])
    # Every point more than half a voxel from all faces (internal ones included) is right;
    # nearer an internal face inside a sub-voxel corner of the other box the sign is
    # decided by crossing parity, which an internal face fools (documented limit).
    assert not np.any(wrong & (np.abs(v[decided]) > 0.5 * g.spacing))
    assert wrong.mean() < 2e-3  # measured 1.5e-3: all within 0.5 voxel of an internal face
    # Outside the union the nearest soup point is on the union's boundary: exact distances
    # (signs: checked above).
    out = union > 0
    np.testing.assert_allclose(np.abs(v[out]), np.minimum(union[out], g.truncation), atol=1e-9)


def _board(
    thickness: float, length: float, width: float, lean: float
) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A board leaning by ``lean`` [rad] about y, its foot edge's middle at the origin.

    Returns the mesh and its world_from_board (4, 4) [m]."""
    world_from_board = trimesh.transformations.rotation_matrix(lean, [0, 1, 0])
    world_from_board[:3, 3] = world_from_board[:3, :3] @ [0.0, 0.0, length / 2]
    return box_mesh([thickness, width, length], world_from_board), world_from_board


def _board_sdf(p: np.ndarray, size: list[float], world_from_board: np.ndarray) -> np.ndarray:
    local = (p - world_from_board[:3, 3]) @ world_from_board[:3, :3]
    return _box_sdf(local, np.asarray(size) / 2, np.zeros(3))


@pytest.mark.parametrize("lean", [0.13, 0.23])
def test_boards_thinner_than_a_voxel_meeting_at_a_crease(lean: float) -> None:
    # Two 4 mm boards (a third of a voxel) leaning apart from a shared foot, a V: grid
    # points in the gap of the crease and just outside a board reach a labelled point
    # only through a whole board (two faces), so they are outside; inside a board, one face.
    size = [0.004, 0.6, 1.0]
    left, left_pose = _board(size[0], size[2], size[1], -lean)
    right, right_pose = _board(size[0], size[2], size[1], lean)
    g = compute_sdf(trimesh.util.concatenate([left, right]), resolution=100)
    p, v = g.points(), g.values.ravel()
    union = np.minimum(_board_sdf(p, size, left_pose), _board_sdf(p, size, right_pose))
    decided = np.abs(union) > 1e-6 * g.spacing
    wrong = decided & (np.sign(v) != np.sign(union))
    assert np.count_nonzero(union < 0) > 1000  # the boards do have grid points inside
    # Only at the foot, where the boards overlap, may an internal face fool the parity.
    assert not np.any(wrong & (p[:, 2] > 0.02)), np.round(p[wrong][:5], 4)
    assert wrong.sum() <= 0.01 * np.count_nonzero(union < 0)


def test_open_sheet_is_outside_from_both_sides() -> None:
    sheet = trimesh.Trimesh(
        vertices=[[-0.2, -0.2, 0.0], [0.2, -0.2, 0.0], [0.2, 0.2, 0.0], [-0.2, 0.2, 0.0]],
        faces=[[0, 1, 2], [0, 2, 3]],
        process=False,
    )
    g = compute_sdf(sheet, resolution=24)
    assert np.all(g.values >= 0)
    p = g.points()
    near = np.abs(g.values.ravel()) < g.truncation
    inside_xy = np.all(np.abs(p[:, :2]) <= 0.2, axis=1)
    np.testing.assert_allclose(
        g.values.ravel()[near & inside_xy], np.abs(p[near & inside_xy, 2]), atol=1e-12
    )


def test_deterministic(sphere: trimesh.Trimesh) -> None:
    a = compute_sdf(sphere, resolution=32)
    b = compute_sdf(sphere, resolution=32)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.origin, b.origin)


@pytest.mark.parametrize("res", [7, 513, 0, -5, 10.5, True])
def test_bad_resolution(sphere: trimesh.Trimesh, res) -> None:
    with pytest.raises(InvalidInput, match="resolution"):
        compute_sdf(sphere, resolution=res)


def test_empty_and_degenerate_meshes() -> None:
    with pytest.raises(InvalidInput, match="empty"):
        compute_sdf(trimesh.Trimesh())
    flat = trimesh.Trimesh(
        vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], faces=[[0, 1, 2]], process=False
    )
    with pytest.raises(InvalidInput, match="zero area"):
        compute_sdf(flat)


def test_bad_band_and_padding(sphere: trimesh.Trimesh) -> None:
    with pytest.raises(InvalidInput, match="band_voxels"):
        compute_sdf(sphere, band_voxels=0.5)
    with pytest.raises(InvalidInput, match="padding"):
        compute_sdf(sphere, padding=float("nan"))


def _brute_distance(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(p,) distance [m] from each point to the nearest of all triangles (trimesh's routine)."""
    out = np.zeros(len(p))
    for i, x in enumerate(p):
        foot = trimesh.triangles.closest_point(tri, np.repeat(x[None], len(tri), axis=0))
        out[i] = np.min(np.linalg.norm(foot - x, axis=1))
    return out


@pytest.mark.parametrize("kc", [1, 2, 3])
def test_cell_search_is_exact_within_the_radius(kc: int) -> None:
    # Small slivers, one large slanted triangle (listed only in the cells it can cross) and
    # a random soup, on a grid with cells of 1, 2 and 3 grid points per edge.
    from sqgrasp.core._sdf_cells import bucket_triangles, nearest_triangles

    rng = np.random.default_rng(3)
    centres = rng.uniform(0.2, 0.8, size=(60, 1, 3))
    small = centres + rng.normal(scale=0.03, size=(60, 3, 3)) * np.array([1.0, 0.1, 0.1])
    big = np.array([[[0.05, 0.1, 0.9], [0.95, 0.2, 0.1], [0.5, 0.9, 0.5]]])
    tri = np.ascontiguousarray(np.concatenate([small, big]))
    n, spacing, origin = 24, 1.0 / 23, np.zeros(3)
    buckets = bucket_triangles(tri, origin, spacing, n, kc)
    ijk = rng.integers(0, n, size=(300, 3))
    radius = 2.5 * spacing
    dist, face, foot = nearest_triangles(ijk, tri, buckets, origin, spacing, n, kc, radius)
    truth = _brute_distance(tri, origin + spacing * ijk)
    hit = truth < radius * (1 - 1e-9)
    assert 50 < hit.sum() < 300  # both cases occur
    np.testing.assert_allclose(dist[hit], truth[hit], rtol=0, atol=1e-12)
    assert np.all(np.isinf(dist[truth > radius * (1 + 1e-9)]))
    # The reported face and foot agree with the distance.
    np.testing.assert_allclose(
        np.linalg.norm(foot[hit] - (origin + spacing * ijk[hit]), axis=1), dist[hit], atol=1e-12
    )
    f_foot = trimesh.triangles.closest_point(tri[face[hit]], origin + spacing * ijk[hit])
    np.testing.assert_allclose(f_foot, foot[hit], atol=1e-12)
    # Bit-for-bit the same on one thread.
    d1, f1, q1 = nearest_triangles(ijk, tri, buckets, origin, spacing, n, kc, radius, workers=1)
    np.testing.assert_array_equal(d1, dist)
    np.testing.assert_array_equal(f1, face)
    np.testing.assert_array_equal(q1, foot)


def test_unique_triangles_drops_duplicates_and_zero_area() -> None:
    from sqgrasp.core._sdf_triangles import unique_triangles

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0], [2, 0, 0]], dtype=float)
    # Face 1 repeats face 0 reversed; face 2 repeats it through a vertex copy (4 == 1);
    # face 4 has a repeated corner, face 5 three collinear corners.
    f = np.array([[0, 1, 2], [2, 1, 0], [0, 4, 2], [0, 1, 3], [0, 0, 3], [0, 1, 5]])
    tri = unique_triangles(v, f, 1.0)
    np.testing.assert_array_equal(tri, v[f[[0, 3]]])


def test_deterministic_across_thread_counts_and_exact_in_band(
    sphere: trimesh.Trimesh, monkeypatch
) -> None:
    from sqgrasp.core import _sdf_triangles

    a = compute_sdf(sphere, resolution=40)
    real = _sdf_triangles.os.sched_getaffinity
    monkeypatch.setattr(_sdf_triangles.os, "sched_getaffinity", lambda pid: {0})
    b = compute_sdf(sphere, resolution=40)
    monkeypatch.setattr(_sdf_triangles.os, "sched_getaffinity", real)
    np.testing.assert_array_equal(a.values, b.values)
    assert a.info["uncertified_points"] == 0 and a.info["max_error_bound"] == 0.0


def test_previous_kdtree_stage_agrees(sphere: trimesh.Trimesh) -> None:
    # The k-d tree stage kept for the bench: exact where it says so, upper bounds elsewhere.
    from sqgrasp.core._sdf_kdtree import kdtree_distances
    from sqgrasp.core.sdf import build_sdf

    new = compute_sdf(sphere, resolution=32)
    old = build_sdf(sphere, 32, 0.125, 3.0, kdtree_distances)
    np.testing.assert_array_equal(np.sign(new.values), np.sign(old.values))
    assert np.all(np.abs(old.values) >= np.abs(new.values) - 1e-12)
    near = np.abs(new.values) < 0.6 * new.spacing
    np.testing.assert_allclose(old.values[near], new.values[near], atol=1e-12)


# --- Large holes and open boundaries: the winding-number fallback -----------------------

HALF = np.array([0.3, 0.2, 0.25])  # half extents of the holed boxes [m]


def _fine_box() -> trimesh.Trimesh:
    # 3072 faces, so a hole of a few voxels removes whole faces only near its centre.
    return box_mesh(2 * HALF).subdivide().subdivide().subdivide().subdivide()


def _occupancy_iou(g, inside: np.ndarray) -> float:
    s = g.values.ravel() < 0
    return float((s & inside).sum() / (s | inside).sum())


def test_box_with_open_bottom_keeps_its_inside() -> None:
    # An object on the ground reconstructed by NeRF: no bottom at all (an open boundary the
    # size of the footprint), which the flood fill enters everywhere.
    box = _fine_box()
    open_bottom = trimesh.Trimesh(
        box.vertices, box.faces[box.triangles_center[:, 2] > -HALF[2] + 1e-9]
    )
    assert not open_bottom.is_watertight
    g = compute_sdf(open_bottom, resolution=64)
    truth = np.all(np.abs(g.points()) <= HALF, axis=1)
    assert _occupancy_iou(g, truth) >= 0.9  # measured 1.0
    assert g.info["sign_decided"]["winding_leaks"] > 0
    # The walls and the top keep their exact distances and signs.
    band = np.abs(g.values.ravel()) < g.truncation
    above = g.points()[:, 2] > -HALF[2] + g.truncation
    analytic = _box_sdf(g.points(), HALF, np.zeros(3))
    np.testing.assert_allclose(g.values.ravel()[band & above], analytic[band & above], atol=1e-9)


@pytest.mark.parametrize("shape", ["box", "sphere"])
def test_hole_six_voxels_across_keeps_the_inside(sphere: trimesh.Trimesh, shape: str) -> None:
    mesh = _fine_box() if shape == "box" else sphere
    spacing = 2 * float(np.max(mesh.extents)) * 1.25 / 2 / 63  # 64^3 grid
    centre = np.array([0.05, 0.0, HALF[2]]) if shape == "box" else np.array([0.0, 0.0, R])
    keep = np.linalg.norm(mesh.triangles_center - centre, axis=1) > 3.0 * spacing
    holed = trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)
    # The opening really is ~6 voxels across: the removed faces span >= 5.5 voxels.
    gone = mesh.triangles[~keep].reshape(-1, 3)
    assert np.ptp(gone[:, 0]) >= 5.5 * spacing
    g = compute_sdf(holed, resolution=64)
    p = g.points()
    truth = np.all(np.abs(p) <= HALF, axis=1) if shape == "box" else np.linalg.norm(p, axis=1) < R
    assert _occupancy_iou(g, truth) >= 0.9  # measured 1.0 (box), 0.9994 (sphere)
    assert g.info["sign_decided"]["winding_filled_points"] > 0


def test_watertight_box_is_unchanged_by_the_fallback() -> None:
    g = compute_sdf(_fine_box(), resolution=64)
    analytic = np.clip(_box_sdf(g.points(), HALF, np.zeros(3)), -g.truncation, g.truncation)
    np.testing.assert_allclose(g.values.ravel(), analytic, atol=1e-9)
    # Nothing leaked, so no winding number was evaluated at all.
    assert (
        g.info["sign_decided"]["winding_probes"] == 0
        and g.info["sign_decided"]["winding_filled_points"] == 0
    )


def test_holed_soup_with_an_inverted_part() -> None:
    # Two intersecting boxes, one wound inward, with a hole ~8 voxels across in the other:
    # |w| keeps the inverted part inside, the fill keeps the sub-voxel details.
    a = box_mesh([0.4, 0.16, 0.16]).subdivide().subdivide().subdivide()
    b = box_mesh([0.12, 0.12, 0.5], trimesh.transformations.translation_matrix([0.1, 0.02, 0.1]))
    b = b.subdivide().subdivide().subdivide()
    b.invert()
    keep = np.linalg.norm(a.triangles_center - [-0.1, 0.0, 0.08], axis=1) > 0.05
    soup = trimesh.util.concatenate([trimesh.Trimesh(a.vertices, a.faces[keep]), b])
    g = compute_sdf(soup, resolution=48)
    p = g.points()
    truth = np.all(np.abs(p) <= [0.2, 0.08, 0.08], axis=1) | np.all(
        np.abs(p - [0.1, 0.02, 0.1]) <= [0.06, 0.06, 0.25], axis=1
    )
    assert _occupancy_iou(g, truth) >= 0.98


def test_shared_chair_with_a_hole_in_a_thin_part() -> None:
    # chair2 is a soup of open, intersecting parts; removing the faces within 10 cm of the
    # point nearest its centre opens a 2-4 voxel thick part that the fill then loses.
    chair = load_mesh(DATA / "mp-chair2.obj")
    intact = compute_sdf(chair, resolution=100)
    c = chair.triangles_center
    q = c[np.argmin(np.linalg.norm(c - chair.bounds.mean(axis=0), axis=1))]
    holed = trimesh.Trimesh(
        chair.vertices, chair.faces[np.linalg.norm(c - q, axis=1) > 0.1], process=False
    )
    g = compute_sdf(holed, resolution=100)
    assert g.info["sign_decided"]["winding_filled_points"] > 0
    assert (
        _occupancy_iou(g, intact.values.ravel() < 0) >= 0.9
    )  # measured 0.949 (0.658 by the fill alone)


def test_intact_chairs_never_trigger_the_fallback() -> None:
    # The soups' exterior has |w| <= 0.17: the leak test finds nothing, the signs are the fill's.
    for name in ("mp-chair6.obj", "mp-chair2.obj"):
        g = compute_sdf(load_mesh(DATA / name), resolution=100)
        assert g.info["sign_decided"]["winding_probes"] > 0
        assert g.info["sign_decided"]["winding_leaks"] == 0


def test_winding_numbers_fast_matches_exact() -> None:
    from sqgrasp.core._sdf_winding import build_winding_tree, winding_numbers

    s = trimesh.creation.icosphere(subdivisions=4, radius=R)
    tree = build_winding_tree(s.triangles, np.full(3, -0.4), 0.8, 0.01)
    assert tree.depth >= 4
    p = np.random.default_rng(1).uniform(-0.45, 0.45, size=(2000, 3))
    fast = winding_numbers(tree, p)
    exact = winding_numbers(tree, p, beta=1e9)  # every leaf summed exactly
    assert np.abs(fast - exact).max() < 0.05  # measured 0.032 (first order, beta = 2)
    r = np.linalg.norm(p, axis=1)
    clear = np.abs(r - R) > 0.01  # off the polyhedron's chord error
    np.testing.assert_allclose(exact[clear], (r[clear] < R).astype(float), atol=1e-9)
    np.testing.assert_array_equal(winding_numbers(tree, p, workers=1), fast)
