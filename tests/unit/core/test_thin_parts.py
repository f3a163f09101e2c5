"""Thin parts get superquadrics, and coverage says what is left (core.thin_parts, core.coverage).

Shapes with known answers at the default 100^3 grid: a 1.5 cm slab and a 1 cm rod of a
0.9 m object (1.4 and 0.9 voxels thick), and a ladder whose rungs are 0.6 voxel.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.coverage import coverage
from sqgrasp.core.pipeline import DecomposeParams, decompose
from sqgrasp.core.thin_parts import ThinPartParams
from sqgrasp.evaluation.shape_set import load_set_object, solid_occupancy, true_volume_iou


def _soup(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    m = trimesh.util.concatenate(parts)
    return trimesh.Trimesh(m.vertices, m.faces, process=False)


def _post_with(part: trimesh.Trimesh) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    """A 0.9 m post (thick: Marching Primitives fits it) with the thin part beside it."""
    post = trimesh.creation.box([0.06, 0.06, 0.9])
    post.apply_translation([-0.3, 0.0, 0.0])
    return _soup([post, part]), [post, part]


SLAB = trimesh.creation.box([0.4, 0.015, 0.8])  # 1.5 cm thick
ROD = trimesh.creation.cylinder(0.005, segment=[[0.0, 0.0, -0.4], [0.0, 0.0, 0.4]], sections=24)


@pytest.mark.parametrize("part", [SLAB, ROD], ids=["slab_1.5cm", "rod_1cm"])
def test_a_thin_part_is_covered_and_fitted(part: trimesh.Trimesh) -> None:
    mesh, solids = _post_with(part.copy())
    dec = decompose(mesh)
    assert dec.coverage.surface >= 0.95 and not dec.coverage.uncovered
    assert true_volume_iou(dec.superquadrics, solids, n=200_000) >= 0.85
    # The part's own SQ has its true thickness (not a voxel's): an SQ centred in it whose
    # smallest semi-axis is within 1 mm of the part's half thickness.
    half = {id(SLAB): 0.0075, id(ROD): 0.005}[id(part)]
    thin = [sq for sq in dec.superquadrics if abs(sq.position[0]) < 0.05]
    assert thin and min(abs(min(sq.scale) - half) for sq in thin) < 0.001


def test_a_ladder_is_covered() -> None:
    obj = load_set_object("ladder_a")  # 1.2-1.6 cm rungs on a 1.4-1.9 m ladder
    dec = decompose(obj.mesh)
    assert dec.coverage.surface >= 0.95
    assert true_volume_iou(dec.superquadrics, obj.solids, n=200_000) >= 0.85


def test_a_soup_with_flipped_and_duplicated_faces_decomposes_like_its_clean_version() -> None:
    clean = load_set_object("slat_chair_a")
    m = clean.mesh
    rng = np.random.default_rng(3)
    faces = m.faces.copy()
    flip = rng.random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    faces = np.vstack([faces, faces[rng.random(len(faces)) < 0.15][:, ::-1]])
    corners = m.vertices[faces.reshape(-1)]  # every face with its own vertices
    soup = trimesh.Trimesh(corners, np.arange(len(corners)).reshape(-1, 3), process=False)
    a, b = decompose(m), decompose(soup)
    np.testing.assert_array_equal(np.sign(a.sdf.values), np.sign(b.sdf.values))
    iou_a = true_volume_iou(a.superquadrics, clean.solids, n=200_000)
    iou_b = true_volume_iou(b.superquadrics, clean.solids, n=200_000)
    assert abs(iou_a - iou_b) < 0.03 and min(iou_a, iou_b) >= 0.85
    assert b.coverage.surface >= 0.95


def test_coverage_names_a_part_left_uncovered() -> None:
    # The thin pass is off, so the rod 0.3 m beside the post is deliberately left
    # uncoverable; the report must box it (and nothing else).
    mesh, _ = _post_with(ROD.copy())
    dec = decompose(mesh, DecomposeParams(thin=ThinPartParams(enabled=False)))
    parts = dec.coverage.uncovered
    assert parts, "the rod must be reported uncovered"
    lo, hi = np.array(parts[0].lower), np.array(parts[0].upper)
    assert np.all(lo > [-0.01, -0.01, -0.41]) and np.all(hi < [0.01, 0.01, 0.41])
    assert hi[2] - lo[2] > 0.7  # most of the rod's length
    assert parts[0].area_fraction == pytest.approx(1 - dec.coverage.surface, abs=0.01)


def test_coverage_of_a_single_superquadric_shape_is_full() -> None:
    box = trimesh.creation.box([0.5, 0.3, 0.2])
    dec = decompose(box)
    cov = coverage(dec.superquadrics, box, dec.sdf)
    assert cov.surface == 1.0 and cov.volume == 1.0 and cov.uncovered == ()
    pts = np.random.default_rng(0).uniform(-0.3, 0.3, (1000, 3))
    assert np.array_equal(solid_occupancy([box], pts), box.contains(pts))


def test_a_face_standing_off_a_thin_seat_is_pulled_in() -> None:
    # A 2 cm seat (half 1 cm) given an SQ 3.2 cm thick, the way Marching Primitives can
    # leave it between two grid planes; its faces off the seat are moved in to the surface.
    from sqgrasp.core.coverage import surface_samples
    from sqgrasp.core.sdf import compute_sdf
    from sqgrasp.core.superquadric import Superquadric
    from sqgrasp.core.thin_parts import _shrunk

    seat = trimesh.creation.box([0.44, 0.42, 0.02])
    post = trimesh.creation.box([0.06, 0.06, 0.9])  # sets the grid: 0.9 m / 100
    post.apply_translation([0.0, 0.0, -0.46])
    mesh = _soup([seat, post])
    sdf = compute_sdf(mesh, resolution=100)
    pose = np.eye(4)
    pose[2, 3] = 0.002  # off centre as well
    loose = Superquadric((0.1, 0.1), (0.22, 0.21, 0.016), pose)
    params = ThinPartParams()
    pts, normals = surface_samples(mesh, params.samples, params.seed)
    (tight,) = _shrunk([loose], pts, normals, sdf, sdf.spacing, params)
    lo = tight.position[2] - tight.scale[2]
    hi = tight.position[2] + tight.scale[2]
    assert abs(lo + 0.01) < 0.001 and abs(hi - 0.01) < 0.001, (lo, hi)
    # Its sides end where the seat ends (and where the post's face meets it, not moved).
    assert abs(tight.scale[0] - 0.22) < 0.002 and abs(tight.scale[1] - 0.21) < 0.002


def test_a_face_over_a_slope_is_not_pulled_to_a_face_elsewhere() -> None:
    # A roof-shaped prism (45-degree slopes) inside a box SQ: the SQ's top face stands off
    # the ridge's slopes, and the only samples facing along z are the bottom's. Before the
    # face-share rule the top face was pulled down to the bottom (the SQ cut to 1 mm; a
    # bentwood chair's curved back did the same). No samples near it face along z, so
    # it stays.
    from sqgrasp.core.coverage import surface_samples
    from sqgrasp.core.sdf import compute_sdf
    from sqgrasp.core.superquadric import Superquadric
    from sqgrasp.core.thin_parts import _shrunk

    section = [[-0.15, 0.0], [0.15, 0.0], [0.0, 0.15]]  # x, z
    verts = [[x, y, z] for y in (-0.2, 0.2) for x, z in section]
    faces = [[0, 1, 2], [3, 5, 4], [0, 3, 4], [0, 4, 1], [1, 4, 5], [1, 5, 2], [2, 5, 3], [2, 3, 0]]
    roof = trimesh.Trimesh(verts, faces)
    assert roof.is_watertight and roof.volume > 0
    sdf = compute_sdf(roof, resolution=100)
    pose = np.eye(4)
    pose[2, 3] = 0.075
    box = Superquadric((0.1, 0.1), (0.15, 0.2, 0.075), pose)
    params = ThinPartParams()
    pts, normals = surface_samples(roof, params.samples, params.seed)
    (kept,) = _shrunk([box], pts, normals, sdf, sdf.spacing, params)
    assert kept.scale[2] > 0.07, kept.scale


def test_two_boards_meeting_at_a_crease_get_one_sq_each_part() -> None:
    # An A-frame sign's 4 mm boards in a V (a third of a voxel): parted by their normals
    # where they touch, not cut into dozens of pieces along the crease.
    obj = load_set_object("sign_board_a")
    dec = decompose(obj.mesh)
    assert dec.coverage.surface >= 0.95
    assert dec.iou >= 0.9
    assert true_volume_iou(dec.superquadrics, obj.solids, n=200_000) >= 0.9
    assert len(dec.superquadrics) <= 100  # 119 before the normal parting, 49 with a wrong SDF


def test_the_rest_of_a_part_around_another_sq_is_one_fit_not_its_rim() -> None:
    # The folding chair's seat: Marching Primitives covers a round patch of it; the rest
    # is fitted by boxes that may overlap the patch (their surface inside it needs no
    # samples), not by ~50 pieces around the patch's rim (94 SQs before, 35 after).
    obj = load_set_object("folding_chair_a")
    dec = decompose(obj.mesh)
    assert dec.coverage.surface >= 0.95
    assert true_volume_iou(dec.superquadrics, obj.solids, n=200_000) >= 0.9
    assert len(dec.superquadrics) <= 50
