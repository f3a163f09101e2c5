"""Volume IoU and Chamfer distance against known answers."""

from __future__ import annotations

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.metrics import (
    chamfer_distance,
    superquadric_occupancy,
    union_surface_samples,
    volume_iou,
)
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.shapes import superquadric_mesh
from sqgrasp.core.superquadric import Superquadric


def _translated(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def _box_sdf(half: float, n: int = 21, spacing: float = 0.01) -> SDFGrid:
    """Analytic (Chebyshev) SDF of an axis-aligned cube of half side ``half`` at the origin.

    Its sign (all that the IoU reads) is exact: inside iff max |x_i| <= half.
    """
    origin = np.full(3, -0.5 * spacing * (n - 1))
    ax = origin[0] + spacing * np.arange(n)
    gx, gy, gz = np.meshgrid(ax, ax, ax, indexing="ij")
    values = np.maximum(np.maximum(np.abs(gx), np.abs(gy)), np.abs(gz)) - half
    return SDFGrid(values, origin, spacing, 1.0)


def test_occupancy_of_a_sphere_counts_the_grid_points_inside() -> None:
    sdf = _box_sdf(0.05)
    sphere = Superquadric((1.0, 1.0), (0.055, 0.055, 0.055), np.eye(4))
    occ = superquadric_occupancy([sphere], sdf)
    pts = sdf.points()
    expected = (np.linalg.norm(pts, axis=1) <= 0.055).reshape(sdf.shape)
    assert np.array_equal(occ, expected)


def test_iou_of_a_box_with_itself_and_with_a_half() -> None:
    sdf = _box_sdf(0.05)  # 11^3 grid points inside
    cube = Superquadric((0.01, 0.01), (0.0505, 0.0505, 0.0505), np.eye(4))
    assert volume_iou([cube], sdf) == pytest.approx(1.0)
    # A slab over x >= 0 only: 6 of the 11 x-layers -> IoU 6/11.
    half = Superquadric((0.01, 0.01), (0.0255, 0.0505, 0.0505), _translated(0.025, 0.0, 0.0))
    assert volume_iou([half], sdf) == pytest.approx(6 / 11)
    # Two halves overlapping on the x = 0 layer: the union is the cube.
    other = Superquadric((0.01, 0.01), (0.0255, 0.0505, 0.0505), _translated(-0.025, 0.0, 0.0))
    assert volume_iou([half, other], sdf) == pytest.approx(1.0)


def test_iou_edge_cases() -> None:
    sdf = _box_sdf(0.05)
    assert volume_iou([], sdf) == 0.0
    empty = SDFGrid(np.full((5, 5, 5), 0.01), np.zeros(3), 0.01, 0.03)
    assert volume_iou([], empty) == 1.0
    far = Superquadric((1.0, 1.0), (0.01, 0.01, 0.01), _translated(5.0, 5.0, 5.0))
    assert volume_iou([far], sdf) == 0.0  # entirely off the grid


def test_chamfer_of_an_sq_against_its_own_mesh_is_small_and_grows_with_a_shift() -> None:
    sq = Superquadric((0.5, 1.0), (0.1, 0.08, 0.05), np.eye(4))
    mesh = superquadric_mesh(sq, 64, 128)
    d0 = chamfer_distance([sq], mesh, n=4000, seed=0)
    # Two independent samplings of one surface: the mean nearest-sample distance is about
    # 0.5 sqrt(area / n) (points ~sqrt(area / n) apart).
    noise = 0.5 * np.sqrt(mesh.area / 4000)
    assert d0 < 1.5 * noise
    shifted = Superquadric(sq.epsilon, sq.scale, _translated(0.02, 0.0, 0.0))
    d1 = chamfer_distance([shifted], mesh, n=4000, seed=0)
    assert d1 > 2.0 * d0 and d1 < 0.02  # at most the shift
    assert chamfer_distance([sq], mesh, n=4000, seed=0) == d0  # seeded: repeatable


def test_union_samples_drop_points_inside_another_sq() -> None:
    a = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), np.eye(4))
    b = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), _translated(0.1, 0.0, 0.0))
    pts = union_surface_samples([a, b], 2000, seed=1)
    assert len(pts) < 2000
    inside_both = (a.inside_outside(pts) < 1.0 - 1e-6) & (b.inside_outside(pts) < 1.0 - 1e-6)
    assert not inside_both.any()
    # Every kept point lies outside (or on) the other SQ.
    on_a = np.abs(a.inside_outside(pts) - 1.0) < 1e-6
    assert np.all(b.inside_outside(pts[on_a]) >= 1.0 - 1e-9)


def test_bad_inputs() -> None:
    sq = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), np.eye(4))
    mesh = superquadric_mesh(sq, 16, 32)
    with pytest.raises(InvalidInput):
        chamfer_distance([sq], mesh, n=0)
    with pytest.raises(InvalidInput):
        union_surface_samples([], 10)
