"""Gripper validation (paper Sec. IV-C) on meshes with known answers.

Spot gripper: opening W = 0.09 m, finger length L = 0.09 m, T = 0.089 m, clearance
eps = 0.03 * W = 2.7 mm. Grasp frame: +x approach, fingers over x in [0, L] at z = +-W/2.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_sampling import sample_candidates
from sqgrasp.core.grasp_validation import GraspValidator, ValidationParams, level_floor
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import DecomposeParams, decompose
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.shapes import box_chair, box_mesh
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.core.transforms import matrix_from_pq

EPS = 0.03 * SPOT.opening
BOX = np.array([0.1, 0.1, 0.06])  # 0.06 m thick along z: fits the 0.09 m opening


# ---------------------------------------------------------------- analytic SDFs and poses


def box_sdf(points: np.ndarray, centre: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """Exact signed distance [m] of axis-aligned boxes, negative inside."""
    q = np.abs(points - centre) - 0.5 * np.asarray(extents)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def grid_sdf(fn, lo, hi, spacing: float) -> SDFGrid:
    lo = np.asarray(lo, float)
    n = np.ceil((np.asarray(hi, float) - lo) / spacing).astype(int) + 1
    axes = [lo[d] + spacing * np.arange(n[d]) for d in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    trunc = 0.1
    values = np.clip(fn(pts), -trunc, trunc).reshape(tuple(n))
    return SDFGrid(values=values, origin=lo, spacing=spacing, truncation=trunc)


def pose(x_axis, z_axis, origin) -> np.ndarray:
    """object_from_grasp with the given approach (+x) and closing (z) axes."""
    x = np.asarray(x_axis, float) / np.linalg.norm(x_axis)
    z = np.asarray(z_axis, float) / np.linalg.norm(z_axis)
    g = np.eye(4)
    g[:3, 0], g[:3, 1], g[:3, 2], g[:3, 3] = x, np.cross(z, x), z, origin
    return g


def box_grasp(push: float = 0.0) -> np.ndarray:
    """Approach along +x from the -x side, palm 1 cm off the face, jaws on the z faces."""
    return pose([1, 0, 0], [0, 0, 1], [-0.05 - 0.01 + push, 0.0, 0.0])


@pytest.fixture(scope="module")
def box_sdf_grid() -> SDFGrid:
    return grid_sdf(lambda p: box_sdf(p, np.zeros(3), BOX), [-0.1] * 3, [0.1] * 3, 0.005)


@pytest.fixture(scope="module")
def box_validator(box_sdf_grid: SDFGrid) -> GraspValidator:
    return GraspValidator(box_mesh(BOX), SPOT, sdf=box_sdf_grid)


# ---------------------------------------------------------------- independent collision check


def assert_collision_free(
    mesh: trimesh.Trimesh, parts: list[trimesh.Trimesh], g: np.ndarray
) -> None:
    """Independent of fcl: points on the gripper boxes are >= eps from the mesh (trimesh
    closest point) and inside no closed part; no mesh vertex lies inside a gripper box."""
    pq = trimesh.proximity.ProximityQuery(mesh)
    for name, centre, ext in SPOT.boxes():
        shrunk = trimesh.creation.box(extents=ext - 1e-4)
        shrunk.apply_transform(g @ trimesh.transformations.translation_matrix(centre))
        pts = np.vstack(
            [shrunk.vertices, trimesh.sample.sample_surface_even(shrunk, 400, seed=1)[0]]
        )
        _, dist, _ = pq.on_surface(pts)
        assert dist.min() >= EPS - 1e-4, f"{name} within {dist.min():.4f} m of the mesh"
        for part in parts:
            assert not part.contains(pts).any(), f"{name} inside the object"
        local = trimesh.transform_points(mesh.vertices, np.linalg.inv(g)) - centre
        assert not np.all(np.abs(local) < ext / 2, axis=1).any(), f"object inside {name}"


# ---------------------------------------------------------------- known answers on one box


def test_centred_grasp_on_thin_box_is_valid(box_validator: GraspValidator) -> None:
    r = box_validator.validate(box_grasp()[None])
    assert r.reason.tolist() == ["ok"] and r.valid.tolist() == [True]
    # The jaws see the z faces over 8 cm (x) x 8.9 cm (y) = 71 cm^2 at 2 samples/cm^2.
    expected = 0.08 * SPOT.finger_thickness * box_validator.params.surface_density
    np.testing.assert_allclose(r.contacts[0], expected, rtol=0.2)
    np.testing.assert_allclose(r.width[0], 0.06, atol=2e-3)
    assert_collision_free(box_validator.mesh, [box_validator.mesh], box_grasp())


def test_pushed_two_cm_into_the_object_collides(box_validator: GraspValidator) -> None:
    r = box_validator.validate(box_grasp(push=0.02)[None])
    assert r.reason.tolist() == ["collision"] and not r.valid[0]
    assert r.contacts.tolist() == [[0, 0]] and np.isnan(r.width[0])  # antipodal skipped


def test_clearance_is_enforced_at_the_palm(box_validator: GraspValidator) -> None:
    # The palm face is 10 mm off the box; pushing 8 mm leaves 2 mm < eps = 2.7 mm.
    r = box_validator.validate(np.stack([box_grasp(push=0.006), box_grasp(push=0.008)]))
    assert r.reason.tolist() == ["ok", "collision"]


def test_a_margin_widens_the_clearance(box_sdf_grid: SDFGrid) -> None:
    # Palm 10 mm off the box: pushed 4 mm it is 6 mm off, clear of eps = 2.7 mm; a 4 mm margin
    # (a mesh whose surface may be 4 mm inside the real one) makes eps 6.7 mm: a collision.
    grasps = np.stack([box_grasp(), box_grasp(push=0.004)])
    plain = GraspValidator(box_mesh(BOX), SPOT, sdf=box_sdf_grid)
    wide = GraspValidator(box_mesh(BOX), SPOT, box_sdf_grid, ValidationParams(margin_m=0.004))
    assert wide.clearance == pytest.approx(plain.clearance + 0.004)
    assert plain.validate(grasps).reason.tolist() == ["ok", "ok"]
    assert wide.validate(grasps).reason.tolist() == ["ok", "collision"]


def test_grasp_in_free_space_fails_antipodal(box_validator: GraspValidator) -> None:
    far = pose([1, 0, 0], [0, 0, 1], [3.0, 2.0, 1.0])
    r = box_validator.validate(far[None])
    assert r.reason.tolist() == ["antipodal"]
    assert r.contacts.tolist() == [[0, 0]] and np.isnan(r.width[0])


def test_single_pose_accepted(box_validator: GraspValidator) -> None:
    r = box_validator.validate(box_grasp())
    assert r.reason.tolist() == ["ok"]


def test_box_too_thick_is_a_collision() -> None:
    """0.15 m across a 0.09 m opening: the fingers (inner faces at z = +-0.045) would sit
    inside the box (faces at z = +-0.075), so fcl finds them crossing the box's -x face:
    "collision", which is checked first, rather than "width"."""
    v = GraspValidator(box_mesh([0.1, 0.1, 0.15]), SPOT)
    r = v.validate(box_grasp()[None])
    assert r.reason.tolist() == ["collision"]


def test_jaws_in_a_gap_fail_width() -> None:
    """Two wedges, flat faces toward each other across a 3 cm gap, sloped (51 deg) outer faces:
    inside C(g) the only -z-facing surface is *above* the only +z-facing one, so the jaws
    would close on nothing: width = -0.03 m, reason "width"."""
    x = (0.01, 0.08)
    up = [(xi, y, z) for xi in x for y, z in ((-0.02, 0.015), (0.02, 0.015), (0.0, 0.04))]
    down = [(xi, y, -z) for xi, y, z in up]
    mesh = trimesh.util.concatenate(
        [trimesh.convex.convex_hull(up), trimesh.convex.convex_hull(down)]
    )
    v = GraspValidator(mesh, SPOT)
    r = v.validate(pose([1, 0, 0], [0, 0, 1], [0, 0, 0])[None])
    assert r.reason.tolist() == ["width"]
    assert (r.contacts[0] >= 5).all()
    np.testing.assert_allclose(r.width[0], -0.03, atol=1e-3)


# ---------------------------------------------------------------- inside, soups, resolution


def test_gripper_wholly_inside_is_a_collision() -> None:
    big = box_mesh([1.0, 1.0, 1.0])
    g = pose([1, 0, 0], [0, 0, 1], [0, 0, 0])
    sdf = grid_sdf(lambda p: box_sdf(p, np.zeros(3), np.ones(3)), [-0.6] * 3, [0.6] * 3, 0.05)
    assert GraspValidator(big, SPOT, sdf=sdf).validate(g).reason.tolist() == ["collision"]
    # Without an SDF a watertight mesh's ray test decides.
    assert GraspValidator(big, SPOT).validate(g).reason.tolist() == ["collision"]


def flip_top_faces(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    faces = mesh.faces.copy()
    top = mesh.face_normals[:, 2] > 0.5
    faces[top] = faces[top][:, ::-1]
    return trimesh.Trimesh(mesh.vertices, faces, process=False)


def test_flipped_winding_is_corrected_by_the_sdf(box_sdf_grid: SDFGrid) -> None:
    mesh = box_mesh(BOX)
    flipped = flip_top_faces(mesh)
    g = np.stack(
        [
            box_grasp(),
            box_grasp(0.02),
            pose([0, 1, 0], [0, 0, 1], [0, -0.06, 0.0]),
            pose([1, 0, 0], [0, 0, 1], [-0.06, 0.03, 0.01]),
        ]
    )
    ref = GraspValidator(mesh, SPOT, sdf=box_sdf_grid).validate(g)
    got = GraspValidator(flipped, SPOT, sdf=box_sdf_grid).validate(g)
    assert ref.reason.tolist() == ["ok", "collision", "ok", "ok"]
    np.testing.assert_array_equal(got.reason, ref.reason)
    np.testing.assert_array_equal(got.contacts, ref.contacts)
    np.testing.assert_array_equal(got.width, ref.width)
    # Trusting the winding, the flipped top faces look like -z-facing ones: no +z contacts.
    raw = GraspValidator(flipped, SPOT).validate(g)
    assert raw.reason.tolist() == ["antipodal", "collision", "antipodal", "antipodal"]
    assert (raw.contacts[[0, 2, 3], 0] == 0).all()


def test_interior_faces_of_a_soup_are_dropped() -> None:
    """Two overlapping boxes: the faces of each inside the other are no contact surface."""
    a_c, b_c, ext = np.array([-0.03, 0, 0]), np.array([0.03, 0, 0]), np.array([0.1, 0.1, 0.06])
    soup = trimesh.util.concatenate(
        [
            box_mesh(ext, trimesh.transformations.translation_matrix(a_c)),
            box_mesh(ext, trimesh.transformations.translation_matrix(b_c)),
        ]
    )

    def union(p: np.ndarray) -> np.ndarray:
        return np.minimum(box_sdf(p, a_c, ext), box_sdf(p, b_c, ext))

    sdf = grid_sdf(union, [-0.15] * 3, [0.15] * 3, 0.005)
    v = GraspValidator(soup, SPOT, sdf=sdf)
    assert union(v.index.points).min() > -1e-3
    # ... and without the SDF they are kept (two walls at x = -0.02 and x = +0.02).
    raw = GraspValidator(soup, SPOT)
    assert union(raw.index.points).min() < -0.01


def test_counts_do_not_depend_on_mesh_resolution(box_sdf_grid: SDFGrid) -> None:
    coarse = box_mesh(BOX)
    v, f = coarse.vertices, coarse.faces
    for _ in range(4):
        v, f = trimesh.remesh.subdivide(v, f)
    fine = trimesh.Trimesh(v, f, process=False)
    assert len(fine.faces) == 256 * len(coarse.faces)
    g = np.stack([box_grasp(), pose([0, 1, 0], [0, 0, 1], [0.02, -0.07, 0.0])])
    rc = GraspValidator(coarse, SPOT, sdf=box_sdf_grid).validate(g)
    rf = GraspValidator(fine, SPOT, sdf=box_sdf_grid).validate(g)
    assert rc.reason.tolist() == rf.reason.tolist() == ["ok", "ok"]
    np.testing.assert_allclose(rf.contacts, rc.contacts, rtol=0.15)


# ---------------------------------------------------------------- a chair-shaped soup


def chair_poses(seed: int = 0) -> np.ndarray:
    """Poses across the four legs (jaws closing horizontally across a 4 cm leg, from random
    horizontal directions and heights) plus random near-surface poses: valid and invalid."""
    rng = np.random.default_rng(seed)
    seat, leg = 0.45, 0.04
    out = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = np.array([sx * (seat / 2 - leg / 2), sy * (seat / 2 - leg / 2)])
            for _ in range(12):
                a = rng.uniform(0, 2 * np.pi)
                x = np.array([np.cos(a), np.sin(a), 0.0])
                z = np.array([-np.sin(a), np.cos(a), 0.0])
                centre = np.r_[c, rng.uniform(0.05, 0.36)] + rng.normal(0, 0.01, 3)
                out.append(pose(x, z, centre - x * SPOT.finger_length / 2))
    mesh = box_chair()
    p, face = trimesh.sample.sample_surface(mesh, 60, seed=seed)
    for pi, ni in zip(p, mesh.face_normals[face], strict=True):
        helper = [1.0, 0, 0] if abs(ni[0]) < 0.9 else [0, 1.0, 0]
        out.append(pose(-ni, np.cross(-ni, helper), pi + ni * rng.uniform(0.005, 0.05)))
    return np.stack(out)


def chair_sdf() -> SDFGrid:
    parts = box_chair().split(only_watertight=False)
    boxes = [(0.5 * (pt.bounds[0] + pt.bounds[1]), pt.extents) for pt in parts]

    def fn(p: np.ndarray) -> np.ndarray:
        return np.min([box_sdf(p, c, e) for c, e in boxes], axis=0)

    return grid_sdf(fn, [-0.3, -0.3, -0.05], [0.3, 0.3, 0.95], 0.01)


def test_valid_chair_grasps_pass_an_independent_collision_check() -> None:
    mesh = box_chair()
    parts = mesh.split(only_watertight=False)
    assert len(parts) == 6 and all(p.is_watertight for p in parts)
    g = chair_poses()
    r = GraspValidator(mesh, SPOT, sdf=chair_sdf()).validate(g)
    counts = {k: int((r.reason == k).sum()) for k in ("ok", "collision", "antipodal", "width")}
    assert counts["ok"] >= 20 and counts["collision"] >= 10, counts
    for i in np.flatnonzero(r.valid):
        assert_collision_free(mesh, parts, g[i])
        assert (r.contacts[i] >= 5).all() and 0 < r.width[i] < SPOT.opening
    # Across a 4 cm leg the width is the leg's chord: 4 cm to 4*sqrt(2) cm.
    legs = r.valid[:48]
    assert legs.sum() >= 20
    assert np.all((r.width[:48][legs] > 0.035) & (r.width[:48][legs] < 0.058))


def test_deterministic() -> None:
    mesh, g = box_chair(), chair_poses(seed=3)
    a = GraspValidator(mesh, SPOT, sdf=chair_sdf()).validate(g)
    b = GraspValidator(mesh, SPOT, sdf=chair_sdf()).validate(g)
    np.testing.assert_array_equal(a.reason, b.reason)
    np.testing.assert_array_equal(a.contacts, b.contacts)
    np.testing.assert_array_equal(a.width, b.width)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((3, 4)),
        np.zeros((2, 3, 3)),
        np.zeros((1, 2, 4, 4)),
        np.full((1, 4, 4), np.nan),
        2.0 * np.eye(4)[None],
    ],
)
def test_bad_poses_raise(box_validator: GraspValidator, bad: np.ndarray) -> None:
    with pytest.raises(InvalidInput, match="object_from_grasp"):
        box_validator.validate(bad)


def test_empty_batch(box_validator: GraspValidator) -> None:
    r = box_validator.validate(np.zeros((0, 4, 4)))
    assert r.valid.shape == (0,) and r.contacts.shape == (0, 2) and r.width.shape == (0,)


@pytest.mark.parametrize(
    "kw",
    [
        {"min_contacts": 0},
        {"min_contacts": True},
        {"max_angle_deg": 95.0},
        {"clearance_ratio": -0.1},
        {"margin_m": -0.001},
        {"margin_m": 0.06},
        {"normal_radius_m": -0.001},
        {"normal_radius_m": float("inf")},
        {"shift_m": -0.001},
        {"shift_m": 0.03},
        {"shift_min_contacts": 0},
        {"shift_min_contacts": 2.5},
        {"surface_density": 0.0},
        {"surface_density": float("nan")},
        {"floor_plane": (0.0, 0.0, 1.0, float("nan"))},
        {"floor_plane": (0.0, 0.0, 1.0)},
        {"floor_plane": (0.0, 0.0, True, 0.0)},
        {"floor_plane": "0 0 1 0"},
        {"floor_plane": (0.0, 0.0, 0.0, 1.0)},
    ],
)
def test_bad_params_raise(kw: dict) -> None:
    with pytest.raises(InvalidInput, match=next(iter(kw))):
        ValidationParams(**kw)


def _lowest_corner_height(g: np.ndarray, grow: float, plane: np.ndarray) -> float:
    """Independent of the validator: the least height [m] above ``plane`` (a, b, c, d; unit
    normal) of the corners of the gripper's boxes, each grown by ``grow``, at
    object_from_grasp g (4, 4)."""
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    lowest = np.inf
    for _, centre, ext in SPOT.boxes():
        corners = (centre + signs * (0.5 * ext + grow)) @ g[:3, :3].T + g[:3, 3]
        lowest = min(lowest, float((corners @ plane[:3] + plane[3]).min()))
    return lowest


def test_a_floor_refuses_a_finger_under_the_object(box_sdf_grid: SDFGrid) -> None:
    g = box_grasp()  # jaws on the box's top and bottom faces: one finger under the box
    # The lower finger's grown box: centre W/2 + fw/2 under the middle, half height fw/2 + eps.
    lowest = -(SPOT.opening / 2 + SPOT.finger_width + EPS)
    assert _lowest_corner_height(g, EPS, np.array(level_floor(0.0))) == pytest.approx(lowest)
    for floor, valid in ((lowest - 1e-4, True), (lowest + 1e-4, False), (-BOX[2] / 2, False)):
        params = ValidationParams(floor_plane=level_floor(floor))
        v = GraspValidator(box_mesh(BOX), SPOT, sdf=box_sdf_grid, params=params)
        res = v.validate(g)
        assert bool(res.valid[0]) is valid, floor
        if not valid:
            assert res.reason[0] == "collision"


def test_a_floor_plane_is_scaled_to_a_unit_normal() -> None:
    assert ValidationParams(floor_plane=(0, 0, 2, -1)).floor_plane == (0.0, 0.0, 1.0, -0.5)
    assert ValidationParams(floor_plane=(0, 0, 2, -1)) == ValidationParams(
        floor_plane=level_floor(0.5)
    )


@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.3, -0.2, 1.0), (1.0, 0.5, 0.2)])
def test_the_floor_test_is_the_lowest_grown_corner(
    box_sdf_grid: SDFGrid, normal: tuple[float, float, float]
) -> None:
    rng = np.random.default_rng(7)
    unit = np.asarray(normal) / np.linalg.norm(normal)
    base = np.array([2.0, 0.0, 0.0])  # 2 m from the box: only the floor can refuse them
    plane = np.append(unit, -unit @ base)
    poses = []
    for _ in range(300):
        q = rng.normal(size=4)
        t = base + unit * rng.uniform(-0.1, 0.3)
        poses.append(matrix_from_pq(t, q / np.linalg.norm(q)))
    poses_arr = np.stack(poses)
    params = ValidationParams(floor_plane=(*normal, float(plane[3] * np.linalg.norm(normal))))
    v = GraspValidator(box_mesh(BOX), SPOT, sdf=box_sdf_grid, params=params)
    hit = v.collider.collides(poses_arr)
    expected = np.array([_lowest_corner_height(g, EPS, plane) < 0.0 for g in poses])
    assert 50 < expected.sum() < 250  # both answers are exercised
    np.testing.assert_array_equal(hit, expected)


def test_bad_mesh_raises() -> None:
    with pytest.raises(InvalidInput, match="mesh"):
        GraspValidator(trimesh.Trimesh(), SPOT)
    with pytest.raises(InvalidInput, match="samples"):
        GraspValidator(
            box_mesh([10.0, 10.0, 10.0]), SPOT, params=ValidationParams(surface_density=1e6)
        )


# ---------------------------------------------------------------- SQ candidates on the chair


def chair_sqs() -> list[Superquadric]:
    """One box-like SQ per part of the box chair, by hand (not Marching Primitives)."""
    return [
        Superquadric(
            (0.1, 0.1), tuple(0.5 * p.extents), matrix_from_pq(p.bounds.mean(axis=0), [1, 0, 0, 0])
        )
        for p in box_chair().split(only_watertight=False)
    ]


@pytest.fixture(scope="module")
def chair_candidates() -> tuple[np.ndarray, np.ndarray, object]:
    g, idx = sample_candidates(chair_sqs(), SPOT)
    return g, idx, GraspValidator(box_chair(), SPOT, sdf=chair_sdf()).validate(g)


def exterior_samples(
    parts: list[trimesh.Trimesh], n: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Independent area-weighted samples of the chair's outer surface with outward normals:
    trimesh's sampler on each box, dropping points strictly inside another box."""
    area = sum(p.area for p in parts)
    pts, nrm = [], []
    for i, part in enumerate(parts):
        p, face = trimesh.sample.sample_surface(part, round(n * part.area / area), seed=seed + i)
        keep = np.ones(len(p), dtype=bool)
        for j, other in enumerate(parts):
            if j != i:
                lo, hi = other.bounds
                keep &= ~np.all((p > lo + 1e-6) & (p < hi - 1e-6), axis=1)
        pts.append(p[keep])
        nrm.append(part.face_normals[face][keep])
    return np.vstack(pts), np.vstack(nrm)


def test_sq_candidates_on_the_chair_validate_independently(chair_candidates) -> None:
    """Every valid grasp among the SQ candidates is collision-free (trimesh closest points,
    slightly smaller gripper) and has antipodal contact area on both jaws (trimesh's own
    samples at 10x the density, outward normals from the boxes' geometry)."""
    g, idx, r = chair_candidates
    parts = box_chair().split(only_watertight=False)
    assert r.valid.sum() >= 300 and (r.reason == "collision").sum() >= 50
    # Every part gets valid grasps: legs from the side, the seat across its thickness.
    assert (np.bincount(idx[r.valid], minlength=6) >= 15).all()
    density = 10 * ValidationParams().surface_density
    pts, nrm = exterior_samples(parts, round(density * sum(p.area for p in parts)), seed=11)
    lo, hi = SPOT.closing_region()
    cos = np.cos(np.radians(30.0))
    need = 0.5 * ValidationParams().min_contacts * 10  # half the validator's area, in samples
    valid = np.flatnonzero(r.valid)
    tree = cKDTree(pts)
    centre = np.einsum("nij,j->ni", g[valid, :3, :3], 0.5 * (lo + hi)) + g[valid, :3, 3]
    near = tree.query_ball_point(centre, 0.5 * float(np.linalg.norm(hi - lo)))
    for i, cand in zip(valid, near, strict=True):
        local = (pts[cand] - g[i, :3, 3]) @ g[i, :3, :3]
        inside = np.all((local >= lo) & (local <= hi), axis=1)
        nz = nrm[cand][inside] @ g[i, :3, 2]
        up, down = nz >= cos, nz <= -cos
        assert up.sum() >= need and down.sum() >= need, (i, up.sum(), down.sum())
        width = local[inside][up, 2].max() - local[inside][down, 2].min()
        assert 0.0 < width < SPOT.opening
        assert width == pytest.approx(r.width[i], abs=2e-3)
    for i in valid[:: max(1, len(valid) // 30)]:  # ~30 of them: the closest-point check is slow
        assert_collision_free(box_chair(), parts, g[i])


def test_valid_sq_candidates_pushed_two_cm_into_the_chair_collide(chair_candidates) -> None:
    """Each valid grasp moved along its approach until its palm centre is 2 cm inside the
    surface it faces (ray cast from the palm) is rejected for collision."""
    g, _, r = chair_candidates
    mesh = box_chair()
    valid = np.flatnonzero(r.valid)
    origins, dirs = g[valid, :3, 3], g[valid, :3, 0]
    loc, ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    first = np.full(len(valid), np.inf)
    np.minimum.at(first, ray, np.einsum("ij,ij->i", loc - origins[ray], dirs[ray]))
    hit = np.isfinite(first)
    assert hit.mean() > 0.9  # nearly all face a surface straight ahead
    pushed = g[valid[hit]].copy()
    pushed[:, :3, 3] += dirs[hit] * (first[hit] + 0.02)[:, None]
    out = GraspValidator(mesh, SPOT, sdf=chair_sdf()).validate(pushed)
    assert out.reason.tolist() == ["collision"] * len(pushed)
    # SQ candidates stand off l_t = 0.3 L = 27 mm from the SQ, here the box faces.
    np.testing.assert_allclose(np.median(first[hit]), 0.3 * SPOT.finger_length, atol=1e-3)


def test_sq_candidate_answers_do_not_depend_on_mesh_resolution(chair_candidates) -> None:
    g, _, r = chair_candidates
    coarse = box_chair()
    v, f = coarse.vertices, coarse.faces
    for _ in range(3):
        v, f = trimesh.remesh.subdivide(v, f)
    fine = trimesh.Trimesh(v, f, process=False)
    assert len(fine.faces) == 64 * len(coarse.faces)
    rf = GraspValidator(fine, SPOT, sdf=chair_sdf()).validate(g)
    np.testing.assert_array_equal(rf.reason, r.reason)
    both = r.valid
    # Stratified samples: the counts agree within sampling noise (measured p95 12%, max 25%).
    rel = np.abs(rf.contacts[both] - r.contacts[both]) / r.contacts[both]
    assert np.percentile(rel, 95) < 0.15 and rel.max() < 0.3
    np.testing.assert_allclose(rf.width[both], r.width[both], atol=2e-3)


def _contacts_the_numpy_way(v: GraspValidator, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The contact count as (candidate, sample) rows of arrays: every cell in reach of the
    closing region, the cells an oriented-box separating-axis test keeps, their samples
    inside the region and facing a jaw; the extreme z of each side."""
    idx, half = v.index, v._region_half
    m, rot, t = len(g), g[:, :3, :3], g[:, :3, 3]
    centre = np.einsum("nij,j->ni", rot, v._region_centre) + t
    start, cell = idx.near_cells(centre, half)
    cand = np.repeat(np.arange(m), np.diff(start))
    d = np.einsum("pj,pjk->pk", idx.centres[cell] - centre[cand], rot[cand])
    reach = half + 0.5 * idx.cell_size * np.abs(rot[cand]).sum(axis=1)
    keep = np.all(np.abs(d) <= reach, axis=1)
    cand, cell = cand[keep], cell[keep]
    cnt = idx.count[cell]
    run_start = np.repeat(idx.start[cell] - np.cumsum(cnt) + cnt, cnt)
    sample = run_start + np.arange(int(cnt.sum()))  # each kept cell's run of samples
    cand = np.repeat(cand, cnt)
    local = np.einsum("pj,pjk->pk", idx.points[sample] - t[cand], rot[cand])
    inside = np.all(np.abs(local - v._region_centre) <= half, axis=1)
    cand, z = cand[inside], local[inside, 2]
    nz = np.einsum("pj,pj->p", idx.normals[sample[inside]], rot[cand][:, :, 2])
    pos, neg = nz >= v._cos, nz <= -v._cos
    counts = np.stack([np.bincount(cand[pos], minlength=m), np.bincount(cand[neg], minlength=m)], 1)
    top, bottom = np.full(m, -np.inf), np.full(m, np.inf)
    np.maximum.at(top, cand[pos], z[pos])
    np.minimum.at(bottom, cand[neg], z[neg])
    width = np.where((counts > 0).all(axis=1), top - bottom, np.nan)
    return counts, width


def test_the_compiled_contact_count_is_the_numpy_form() -> None:
    chair = box_chair()
    parts = decompose(chair, DecomposeParams(resolution=32))
    v = GraspValidator(chair, SPOT, sdf=parts.sdf)
    sqs = parts.superquadrics
    g, _ = sample_candidates(sqs, SPOT)
    rng = np.random.default_rng(5)
    jitter = g.copy()
    jitter[:, :3, 3] += rng.normal(0.0, 0.03, (len(g), 3))  # many partial contacts
    for poses in (g, jitter):
        counts, width = v._antipodal(poses)
        want_counts, want_width = _contacts_the_numpy_way(v, poses)
        assert 0 < np.count_nonzero(counts.all(axis=1)) < len(poses)  # both answers occur
        np.testing.assert_array_equal(counts, want_counts)
        np.testing.assert_array_equal(width, want_width)  # bit for bit, nan where one side
