"""Diamond cross-sections: a square bar fitted with its SQ axes along the bar's diagonals.

An SQ section with exponent near 2 is a rhombus with its corners on the SQ's axes. Closing
along those axes puts the jaws on two corners (the reconstructed mp_chair6's square legs and
stretchers, eps 1.75: 39 returned grasps failed on the true mesh), so the sampler closes along
the rhombus's face normals instead. Spot gripper: 9 cm opening, l_t = 27 mm.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_sampling import (
    PAPER_SAMPLING,
    SamplingParams,
    diamond_closings,
    level_section,
    sample_planes,
    sample_superquadric,
)
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import PlanParams, plan_grasps
from sqgrasp.core.superquadric import Superquadric, inside_outside_local
from sqgrasp.core.transforms import matrix_from_pq

L_T = 0.3 * SPOT.finger_length


def _turn_z(deg: float) -> np.ndarray:
    t = np.radians(deg)
    out = np.eye(4)
    out[:3, :3] = [[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]]
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) angle [deg] between the lines (unsigned) of (n, 3) unit vectors a and (3,) b."""
    return np.degrees(np.arccos(np.clip(np.abs(a @ b), 0.0, 1.0)))


POSE = matrix_from_pq([0.3, -0.2, 0.5], [0.8, 0.2, -0.4, 0.3])
# (SQ, normal axis k of its diamond section, the section's in-plane axes u, v)
CASES = [
    # a standing bar: the section across its z is the diamond (exponent eps2)
    (Superquadric((0.3, 1.8), (0.015, 0.017, 0.1), POSE), 2, (0, 1)),
    # a bar along its x, as mp_chair6's leg: the y-z section is the diamond (exponent eps1)
    (Superquadric((1.8, 0.1), (0.1, 0.015, 0.018), POSE), 0, (1, 2)),
]


@pytest.mark.parametrize("sq, k, uv", CASES)
def test_a_diamond_section_closes_along_its_face_normals(sq, k, uv) -> None:
    u, v = uv
    a_u, a_v = sq.scale[u], sq.scale[v]
    closings = diamond_closings(sq, SPOT.opening)
    assert [c[0] for c in closings] == [k, k]
    rot = sq.object_from_sq[:3, :3]
    for _, closing in closings:
        assert closing[k] == 0.0
        # Normal to the rhombus's edge from (a_u, 0) to (0, +-a_v): the face between corners.
        assert abs(closing[u] * a_u) == pytest.approx(abs(closing[v] * a_v), rel=1e-12)
    g = sample_superquadric(sq, SPOT)
    assert len(g) == 2 * SamplingParams().diamond_plane_per_sq  # the axis planes are gone
    closing_local = g[:, :3, 2] @ rot
    for i, (_, closing) in enumerate(closings):
        part = closing_local[40 * i : 40 * (i + 1)]
        np.testing.assert_allclose(np.abs(part @ closing), 1.0, atol=1e-12)
    # None closes along the diamond's own axes (its corners): all 37-53 degrees off them.
    for axis in (u, v):
        assert np.all(_angle_deg(closing_local, np.eye(3)[axis]) > 37.0)
    # Frames: orthonormal and right-handed, approach across the closing axis.
    rots = g[:, :3, :3]
    np.testing.assert_allclose(
        rots.transpose(0, 2, 1) @ rots, np.broadcast_to(np.eye(3), rots.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rots), 1.0, atol=1e-12)
    # Every foot (position + l_t * approach) is on the SQ's surface, and the approach points
    # into it (the foot moves inside when pushed along the approach).
    feet = g[:, :3, 3] + L_T * g[:, :3, 0]
    local = (feet - sq.object_from_sq[:3, 3]) @ rot
    np.testing.assert_allclose(inside_outside_local(local, sq.epsilon, sq.scale), 1.0, atol=1e-9)
    pushed = (feet + 1e-4 * g[:, :3, 0] - sq.object_from_sq[:3, 3]) @ rot
    assert np.all(inside_outside_local(pushed, sq.epsilon, sq.scale) < 1.0)


def test_section_samples_are_even_in_arc_length_on_a_known_section() -> None:
    # eps1 = 1: the central section through z and any direction q across it is the ellipse
    # with semi-axes r(q) (the diamond's radius there) and c, so its samples lie on it, in
    # order, 1/n of the ellipse's perimeter apart.
    a, b, c, e2 = 0.015, 0.017, 0.02, 1.8
    sq = Superquadric((1.0, e2), (a, b, c), np.eye(4))
    (_, closing), _ = diamond_closings(sq, SPOT.opening)
    q = np.cross(closing, [0.0, 0.0, 1.0])
    q /= np.linalg.norm(q)
    phi = np.arctan2(q[1], q[0])
    r_q = (abs(np.cos(phi) / a) ** (2 / e2) + abs(np.sin(phi) / b) ** (2 / e2)) ** (-e2 / 2)
    g = sample_superquadric(sq, SPOT)[-80:-40]  # after the z plane the jaws span
    feet = g[:, :3, 3] + L_T * g[:, :3, 0]
    rho, z = feet @ q, feet[:, 2]
    np.testing.assert_allclose(feet @ closing, 0.0, atol=1e-12)
    np.testing.assert_allclose((rho / r_q) ** 2 + (z / c) ** 2, 1.0, atol=1e-9)
    t = np.linspace(0, 2 * np.pi, 200001)
    perimeter = np.sum(np.hypot(np.diff(r_q * np.cos(t)), np.diff(c * np.sin(t))))
    chords = np.linalg.norm(np.diff(np.vstack([feet, feet[:1]]), axis=0), axis=1)
    # Chords are a hair shorter than the arcs they cut (1/40 of an ellipse of aspect 1.7).
    np.testing.assert_allclose(chords, perimeter / 40, rtol=0.01)
    # The approach is the ellipse's inward normal in the section's plane.
    normal = np.column_stack([rho / r_q**2, z / c**2])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    approach = np.column_stack([g[:, :3, 0] @ q, g[:, 2, 0]])
    np.testing.assert_allclose(approach, -normal, atol=1e-9)


def test_a_square_bar_turned_45_degrees_is_held_on_its_faces() -> None:
    # A 3 x 3 x 30 cm bar turned 45 degrees about its length, and the SQ with its axes along
    # the bar's diagonals (a diamond section, eps2 = 1.8), validated on the sharp bar.
    bar = trimesh.creation.box(extents=(0.03, 0.03, 0.3), transform=_turn_z(45.0))
    half_diagonal = 0.015 * np.sqrt(2.0)
    sq = Superquadric((0.2, 1.8), (half_diagonal, half_diagonal, 0.15), np.eye(4))
    faces = np.array([[1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]]) / np.sqrt(2.0)
    gs = plan_grasps(bar, None, [sq], SPOT, PlanParams())
    z = gs.object_from_grasp[gs.valid][:, :3, 2]
    assert len(z) >= 80
    off_face = np.min([_angle_deg(z, f) for f in faces], axis=0)
    plane = np.arange(len(gs.valid)) < 80
    assert np.all(gs.valid[plane])  # every face-normal candidate holds the sharp bar ...
    np.testing.assert_allclose(off_face[: int(plane.sum())], 0.0, atol=1e-6)
    assert off_face.max() <= 15.0 + 1e-9  # ... and so do their 15 degree turned copies
    # The axis planes close across the corners: on the sharp bar none of them holds.
    old = plan_grasps(
        bar,
        None,
        [sq],
        SPOT,
        PlanParams(sampling=replace(SamplingParams(), diamond_plane_per_sq=0)),
    )
    assert len(old.valid) > 0 and not old.valid.any()
    assert set(old.reason.tolist()) == {"antipodal"}


def test_what_is_not_a_spanned_diamond_keeps_its_axis_planes() -> None:
    rod = Superquadric((0.3, 1.8), (0.015, 0.015, 0.1), np.eye(4))
    assert sample_planes(rod, SamplingParams(), SPOT.opening) == []
    assert level_section(rod, SPOT.opening) is not None  # a round rod by its own test ...
    assert len(sample_superquadric(rod, SPOT)) == 80  # ... but no level planes on a diamond
    off = replace(SamplingParams(), diamond_plane_per_sq=0)
    assert sample_planes(rod, off, SPOT.opening) == [(0, 50), (1, 20)]
    assert len(sample_superquadric(rod, SPOT, off)) == 50 + 20 + 40  # the level planes back
    assert sample_planes(rod, PAPER_SAMPLING, SPOT.opening) == [(0, 50), (1, 20)]
    assert len(sample_superquadric(rod, SPOT, PAPER_SAMPLING)) == 70
    rounder = Superquadric((0.3, 1.4), (0.015, 0.015, 0.1), np.eye(4))
    flatter = Superquadric((0.3, 1.8), (0.015, 0.021, 0.1), np.eye(4))  # aspect 1.4
    wide = Superquadric((0.3, 1.8), (0.07, 0.07, 0.3), np.eye(4))  # faces 10.6 cm apart
    for sq in (rounder, flatter, wide):
        assert diamond_closings(sq, SPOT.opening) == []
        assert sample_planes(sq, SamplingParams(), SPOT.opening) == sample_planes(
            sq, off, SPOT.opening
        )
    assert diamond_closings(wide, 0.11) != []  # a wider gripper spans it
    with pytest.raises(InvalidInput, match="diamond_plane_per_sq"):
        SamplingParams(diamond_plane_per_sq=-1)
