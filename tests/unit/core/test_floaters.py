"""Floaters (core.floaters): small detached pieces get no grasps; touching parts are one piece.

A rail 6 x 100 x 8 cm and a 2 cm cube: 6 cm in front of the rail the cube is a floater
(0.8% of the surface area, touching nothing), as a reconstruction leaves in free space; half
sunk into the rail it is part of a polygon soup whose parts hold together.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.floaters import FloaterParams, find_pieces
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import PlanParams, plan_grasps
from sqgrasp.core.superquadric import Superquadric

RAIL = (0.06, 1.0, 0.08)
CUBE = 0.02


def _scene(cube_x: float) -> tuple[trimesh.Trimesh, list[Superquadric], np.ndarray]:
    """The rail at the origin and the cube centred at (cube_x, 0, 0), one mesh (a soup of the
    two closed boxes), with one SQ each; returns the mesh, the SQs and the cube's centre."""
    rail = trimesh.creation.box(extents=RAIL)
    centre = np.array([cube_x, 0.0, 0.0])
    cube = trimesh.creation.box(extents=(CUBE,) * 3)
    cube.apply_translation(centre)
    mesh = trimesh.util.concatenate([rail, cube])
    sqs = [
        Superquadric((0.1, 0.1), tuple(0.5 * np.array(RAIL)), np.eye(4)),
        Superquadric((0.1, 0.1), (CUBE / 2,) * 3, _at(centre)),
    ]
    return mesh, sqs, centre


def _at(p: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = p
    return pose


def _near(gs, point: np.ndarray, radius: float) -> np.ndarray:
    lo, hi = SPOT.closing_region()
    g = gs.object_from_grasp
    centre = g[:, :3, :3] @ (0.5 * (lo + hi)) + g[:, :3, 3]
    out: np.ndarray = np.linalg.norm(centre - point, axis=1) < radius
    return out


def test_a_detached_cube_is_a_floater_and_gets_no_grasps() -> None:
    mesh, sqs, cube = _scene(RAIL[0] / 2 + 0.06 + CUBE / 2)
    pieces = find_pieces(mesh)
    assert sorted(pieces.floater.tolist()) == [False, True]
    assert pieces.on_floater(np.array([cube, [0.0, 0.3, 0.0]])).tolist() == [True, False]
    off = plan_grasps(mesh, None, sqs, SPOT, PlanParams(floaters=FloaterParams(area_fraction=0)))
    # Without the test the cube holds valid grasps (so the assertions below can fail) ...
    assert (off.valid & _near(off, cube, 0.03)).sum() > 0
    gs = plan_grasps(mesh, None, sqs, SPOT)
    # ... with it none, each of its candidates says why, and the rail keeps its grasps.
    assert not (gs.valid & _near(gs, cube, 0.03)).any()
    assert (np.asarray(gs.reason) == "floater").sum() > 0
    assert np.all(np.asarray(gs.reason)[_near(gs, cube, 0.015)] == "floater")
    rail_valid = off.valid & ~_near(off, cube, 0.05)
    assert (gs.valid & ~_near(gs, cube, 0.05)).sum() >= 0.95 * rail_valid.sum() > 0


def test_a_cube_sunk_into_the_rail_is_part_of_it() -> None:
    mesh, sqs, _ = _scene(RAIL[0] / 2)  # half inside: the two boxes interpenetrate
    assert len(mesh.split(only_watertight=False)) == 2
    assert not find_pieces(mesh).floater.any()
    gs = plan_grasps(mesh, None, sqs, SPOT)
    off = plan_grasps(mesh, None, sqs, SPOT, PlanParams(floaters=FloaterParams(area_fraction=0)))
    assert np.array_equal(gs.valid, off.valid) and "floater" not in set(gs.reason)


def test_the_largest_piece_is_never_a_floater() -> None:
    # Three cubes far apart, none with 45% of the area: the largest is still the object.
    cubes = [trimesh.creation.box(extents=(s,) * 3) for s in (0.05, 0.06, 0.05)]
    for i, c in enumerate(cubes):
        c.apply_translation([i * 0.5, 0.0, 0.0])
    pieces = find_pieces(trimesh.util.concatenate(cubes), FloaterParams(area_fraction=0.45))
    assert pieces.floater.tolist() == [True, False, True]


@pytest.mark.parametrize("kw", [{"area_fraction": -0.1}, {"area_fraction": 0.5}, {"touch_m": 0}])
def test_bad_floater_params_are_refused(kw: dict[str, float]) -> None:
    with pytest.raises(InvalidInput):
        FloaterParams(**kw)


def _unmerged(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The same surface with every face on its own three vertices (as many files store it)."""
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.faces)].reshape(-1, 3)
    return trimesh.Trimesh(corners, np.arange(len(corners)).reshape(-1, 3), process=False)


def test_a_soup_of_unmerged_faces_has_the_pieces_of_its_merged_mesh() -> None:
    for cube_x, floats in ((RAIL[0] / 2 + 0.06 + CUBE / 2, True), (RAIL[0] / 2, False)):
        mesh, _, cube = _scene(cube_x)
        merged, soup = find_pieces(mesh), find_pieces(_unmerged(mesh))
        assert sorted(soup.floater.tolist()) == sorted(merged.floater.tolist())
        assert soup.on_floater(cube[None]).tolist() == [floats]


def test_a_finely_meshed_object_is_seen_by_its_samples_not_every_vertex() -> None:
    # 80k faces on a 1 m rail: its corners are ~4 mm apart, so all of them would give
    # hundreds of pairs each within 1 cm (a 700k-face chair took 21 GB that way).
    rail = trimesh.creation.box(extents=RAIL)
    fine = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(rail.vertices, rail.faces, 0.004))
    assert len(fine.faces) > 50_000
    pieces = find_pieces(fine)
    assert len(pieces.area) == 1 and not pieces.floater.any()
    assert len(pieces._tree.data) < 0.2 * len(fine.vertices)
