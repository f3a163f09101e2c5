"""Validation on a reconstructed model: averaged sample normals and RECONSTRUCTION_VALIDATION.

A reconstruction's surface is bumpy at its voxel scale. On a bumpy slab the paper's count
accepts a closing axis 35 deg off the slab's normal (bump normals fall inside the 30 deg cone),
which the flat slab it stands for refuses; with averaged normals it is refused too, while
grasps up to 20 deg off stay valid. On a round tube, jaws holding only its end (a small patch
between the pads) are refused by RECONSTRUCTION_VALIDATION's doubled contact area. A block
between the jaws with a few mm to spare on each side passes as placed and is refused once the
hand may be 3 mm off along the closing axis (``shift_m``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from sqgrasp.core import _validation_samples as validation_samples
from sqgrasp.core._validation_samples import smooth_normals
from sqgrasp.core.grasp_validation import (
    RECONSTRUCTION_VALIDATION,
    GraspValidator,
    ValidationParams,
)
from sqgrasp.core.gripper import SPOT

SLAB = (0.1, 0.04, 0.01)  # x, y, z [m]: 1 cm thick, the jaws close across z
ROLLS_DEG = (0.0, 10.0, 20.0, 35.0)


def bumpy_slab(amplitude: float = 0.0015, period: float = 0.02) -> trimesh.Trimesh:
    """SLAB with its two large faces bumped by amplitude * sin(2 pi x / p) sin(2 pi y / p)
    (slopes up to 25 deg, mean normal still +-z)."""
    box = trimesh.creation.box(extents=SLAB)
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, max_edge=0.002)
    v = np.array(v)
    half = np.asarray(SLAB) / 2
    inner = (
        (np.abs(np.abs(v[:, 2]) - half[2]) < 1e-9)
        & (np.abs(v[:, 0]) < half[0] - 1e-9)
        & (np.abs(v[:, 1]) < half[1] - 1e-9)
    )
    bump = amplitude * np.sin(2 * np.pi * v[:, 0] / period) * np.sin(2 * np.pi * v[:, 1] / period)
    v[inner, 2] += np.sign(v[inner, 2]) * bump[inner]
    return trimesh.Trimesh(v, f, process=True)


def rolled_grasps() -> np.ndarray:
    """(4, 4, 4): approach +x from the slab's -x end (palm 1 cm off it), the closing axis
    rolled about the approach by each of ROLLS_DEG away from the slab's normal z."""
    out = []
    for deg in ROLLS_DEG:
        a = np.radians(deg)
        x, z = np.array([1.0, 0.0, 0.0]), np.array([0.0, np.sin(a), np.cos(a)])
        g = np.eye(4)
        g[:3, 0], g[:3, 1], g[:3, 2], g[:3, 3] = x, np.cross(z, x), z, [-0.06, 0.0, 0.0]
        out.append(g)
    return np.stack(out)


@pytest.fixture(scope="module")
def slab() -> trimesh.Trimesh:
    return bumpy_slab()


def test_bump_normals_pass_the_paper_count_off_the_cone(slab: trimesh.Trimesh) -> None:
    flat = GraspValidator(trimesh.creation.box(extents=SLAB), SPOT).validate(rolled_grasps())
    assert flat.reason.tolist() == ["ok", "ok", "ok", "antipodal"]
    bumpy = GraspValidator(slab, SPOT).validate(rolled_grasps())
    assert bumpy.reason.tolist() == ["ok", "ok", "ok", "ok"]  # the failure mode


@pytest.mark.parametrize(
    "params", [ValidationParams(normal_radius_m=0.015), RECONSTRUCTION_VALIDATION]
)
def test_averaged_normals_refuse_the_grasp_the_flat_slab_refuses(
    slab: trimesh.Trimesh, params: ValidationParams
) -> None:
    r = GraspValidator(slab, SPOT, params=params).validate(rolled_grasps())
    assert r.reason.tolist() == ["ok", "ok", "ok", "antipodal"]
    # Up to 20 deg off the slab's normal nearly every sample of the two faces still counts
    # (4 cm x 8 cm of each face in the closing region, 2 samples per cm^2).
    assert r.contacts[:3].min() >= 55


def test_smoothing_keeps_plate_faces_and_edges_apart() -> None:
    """A 4 mm plate: the two faces lie within the radius of each other but face apart, and
    its 90 deg edges are sharper than the 45 deg the mean takes in: every face keeps its
    exact normal."""
    plate = trimesh.creation.box(extents=(0.1, 0.1, 0.004))
    points, face = trimesh.sample.sample_surface_even(plate, 4000, seed=0)
    normals = plate.face_normals[face]
    out = smooth_normals(points, normals, radius=0.015)
    np.testing.assert_allclose(out, normals, atol=1e-12)


def test_smoothing_averages_a_bumpy_face_and_keeps_a_cylinder_radial() -> None:
    rng = np.random.default_rng(0)
    n = 3000
    # A flat face with normals scattered by ~15 deg: their means lie within a few deg of +z.
    pts = np.c_[rng.uniform(-0.1, 0.1, (n, 2)), np.zeros(n)]
    tilt = rng.normal(0.0, 0.25, (n, 2))
    nrm = np.c_[tilt, np.ones(n)]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    out = smooth_normals(pts, nrm, radius=0.015)
    inner = np.all(np.abs(pts[:, :2]) < 0.08, axis=1)
    raw_deg = np.degrees(np.arccos(nrm[inner, 2]))
    mean_deg = np.degrees(np.arccos(np.clip(out[inner, 2], -1.0, 1.0)))
    assert raw_deg.mean() > 12.0 and np.percentile(raw_deg, 90) > 20.0
    assert mean_deg.mean() < 5.0 and np.percentile(mean_deg, 90) < 8.0
    # A 1 cm rod sampled on a grid: the mean of the radial normals within 45 deg of each is
    # radial again (its neighbours lie evenly on both sides).
    phi, z = np.meshgrid(
        np.linspace(0.0, 2 * np.pi, 60, endpoint=False), np.linspace(-0.1, 0.1, 50)
    )
    rod_n = np.c_[np.cos(phi.ravel()), np.sin(phi.ravel()), np.zeros(phi.size)]
    rod_p = np.c_[0.01 * rod_n[:, :2], z.ravel()]
    out = smooth_normals(rod_p, rod_n, radius=0.015)
    assert np.einsum("ij,ij->i", out, rod_n).min() > np.cos(np.radians(2.0))
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0)


def test_smoothing_is_the_brute_force_mean_in_any_number_of_slabs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.05, 0.05, (600, 3))
    nrm = rng.normal(size=(600, 3)) + np.array([0.0, 0.0, 2.0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    near = np.linalg.norm(pts[:, None] - pts[None], axis=2) <= 0.02
    alike = nrm @ nrm.T >= np.cos(np.radians(45.0))
    expected = (near & alike).astype(float) @ nrm
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(smooth_normals(pts, nrm, 0.02), expected, atol=1e-12)
    monkeypatch.setattr(validation_samples, "_SMOOTH_BLOCK", 7)  # 86 slabs
    np.testing.assert_allclose(smooth_normals(pts, nrm, 0.02), expected, atol=1e-12)


TUBE_RADIUS, TUBE_LENGTH = 0.015, 0.2  # [m], a 3 cm round tube along x from x = 0


def round_tube() -> trimesh.Trimesh:
    tube = trimesh.creation.cylinder(radius=TUBE_RADIUS, height=TUBE_LENGTH, sections=96)
    tube.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0.0, 1.0, 0.0]))
    tube.apply_translation([TUBE_LENGTH / 2, 0.0, 0.0])
    return tube


def across_tube(x_centre: float) -> np.ndarray:
    """(4, 4) object_from_grasp: approach +y across the tube, jaws closing along z, the pads'
    8.9 cm (grasp y = -x world) centred on world x = x_centre [m]."""
    g = np.eye(4)
    g[:3, 0], g[:3, 2] = [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
    g[:3, 1] = np.cross(g[:3, 2], g[:3, 0])
    g[:3, 3] = [x_centre, -0.045, 0.0]  # the tube's axis 4.5 cm in front of the palm
    return g


def test_reconstruction_asks_twice_the_contact_area_refusing_a_tube_end() -> None:
    """Jaws holding the last 2.5 or 3 cm of a tube (its end inside the pads) have 2.5-3.5 cm^2
    facing each jaw: the paper's 5 samples pass, so does the reconstruction's cone and
    normals with 5; RECONSTRUCTION_VALIDATION's 10 refuse them. The same grasp 4 cm onto the
    tube and one on its middle (8.9 cm of tube between the pads) are kept."""
    half = SPOT.finger_thickness / 2
    inside = (0.025, 0.03, 0.04)
    grasps = np.stack([across_tube(-half + d) for d in inside] + [across_tube(0.1)])
    tube = round_tube()
    paper = GraspValidator(tube, SPOT).validate(grasps)
    five = GraspValidator(
        tube,
        SPOT,
        params=dataclasses.replace(RECONSTRUCTION_VALIDATION, min_contacts=5, shift_m=0.0),
    ).validate(grasps)
    recon = GraspValidator(tube, SPOT, params=RECONSTRUCTION_VALIDATION).validate(grasps)
    assert RECONSTRUCTION_VALIDATION.min_contacts == 2 * ValidationParams().min_contacts
    assert paper.reason.tolist() == ["ok"] * 4
    assert five.reason.tolist() == ["ok"] * 4
    assert recon.reason.tolist() == ["antipodal", "antipodal", "ok", "ok"]
    # Refused for the area alone: the same samples face the jaws with 5 or 10 asked.
    np.testing.assert_array_equal(recon.contacts, five.contacts)
    assert five.contacts[:2].min() >= 5 and five.contacts[:2].min() < 10
    # Contact area grows with the tube's length between the pads.
    assert np.all(np.diff(five.contacts.min(axis=1)) > 0)


def block_between_jaws(width: float) -> trimesh.Trimesh:
    """A block ``width`` [m] across the closing axis (z), centred between the jaws of a grasp
    at the identity pose: 6 cm deep (x 1.5-7.5 cm, clear of the palm), 20 cm along y."""
    block = trimesh.creation.box(extents=(0.06, 0.2, width))
    block.apply_translation([0.045, 0.0, 0.0])
    return block


@pytest.mark.parametrize(("width", "reason"), [(0.070, "ok"), (0.078, "shifted")])
def test_a_grasp_must_clear_the_object_with_the_hand_3_mm_off(width: float, reason: str) -> None:
    """Each jaw's pad is 4.5 cm from the centre and the clearance is 2.7 + 2 mm, so a block
    7.8 cm across (3.9 cm to each face) clears both jaws by 1.3 mm as placed: the check
    without shifts keeps it. Shifted 3 mm along z one jaw lies within the clearance, and
    RECONSTRUCTION_VALIDATION refuses it as "shifted"; a 7 cm block (5.3 mm to spare) is
    kept. Both hold well over 10 samples per jaw (6 x 8.9 cm of each face)."""
    mesh = block_between_jaws(width)
    grasp = np.eye(4)
    eps = 0.03 * SPOT.opening + RECONSTRUCTION_VALIDATION.margin_m
    assert width / 2 < SPOT.opening / 2 - eps  # both blocks clear the jaws as placed
    shifted_clear = width / 2 < SPOT.opening / 2 - eps - RECONSTRUCTION_VALIDATION.shift_m
    assert shifted_clear == (reason == "ok")
    placed = GraspValidator(
        mesh, SPOT, params=dataclasses.replace(RECONSTRUCTION_VALIDATION, shift_m=0.0)
    ).validate(grasp)
    assert placed.reason.tolist() == ["ok"] and placed.contacts.min() >= 80
    r = GraspValidator(mesh, SPOT, params=RECONSTRUCTION_VALIDATION).validate(grasp)
    assert r.reason.tolist() == [reason]
    np.testing.assert_array_equal(r.contacts, placed.contacts)  # step 4 changes no counts


def test_shifted_verdicts_are_those_of_the_six_copies() -> None:
    """Grasps of the 7 cm block moved a few mm about it (z: a jaw nearer a face; x: the palm
    nearer its back) and along it (y: its end between the pads), some also turned: a grasp
    is refused as "shifted" exactly when steps 1-3 pass and one of its six copies shifted
    3 mm along x, y or z fails them with 5 samples per jaw, as a validator without shifts
    finds on the copies themselves (the one-pass wide boxes, the shared cell lookups and the
    z copies' kept contacts change nothing)."""
    mesh = block_between_jaws(0.07)
    rng = np.random.default_rng(3)
    n = 120
    grasps = np.tile(np.eye(4), (n, 1, 1))
    grasps[:, :3, 3] = rng.uniform([-0.013, -0.16, -0.008], [0.004, 0.16, 0.008], (n, 3))
    for g, a in zip(grasps[::3], rng.uniform(-0.3, 0.3, (n + 2) // 3), strict=True):
        g[:3, :3] = trimesh.transformations.rotation_matrix(a, [0.0, 0.0, 1.0])[:3, :3]
    shift = RECONSTRUCTION_VALIDATION.shift_m
    r = GraspValidator(mesh, SPOT, params=RECONSTRUCTION_VALIDATION).validate(grasps)
    plain = dataclasses.replace(RECONSTRUCTION_VALIDATION, shift_m=0.0)
    own = GraspValidator(mesh, SPOT, params=plain).validate(grasps)
    copies_check = GraspValidator(mesh, SPOT, params=dataclasses.replace(plain, min_contacts=5))
    copies_hold = np.ones(n, dtype=bool)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            c = grasps.copy()
            c[:, :3, 3] += sign * shift * c[:, :3, axis]
            copies_hold &= copies_check.validate(c).valid
    expected = np.where(own.valid & ~copies_hold, "shifted", own.reason)
    assert r.reason.tolist() == expected.tolist()
    counts = {
        k: int(np.count_nonzero(expected == k)) for k in ("ok", "shifted", "collision", "antipodal")
    }
    assert min(counts.values()) >= 5, counts  # a mix of every verdict, not one
