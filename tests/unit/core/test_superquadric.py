"""Superquadric maths on shapes with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.shapes import superquadric_mesh
from sqgrasp.core.superquadric import Superquadric, superquadrics_inside
from sqgrasp.core.transforms import matrix_from_pq


def _sq(
    eps=(1.0, 1.0), scale=(0.1, 0.2, 0.3), euler=(0.3, -0.5, 1.1), t=(0.1, -0.2, 0.05)
) -> Superquadric:
    rot = Rotation.from_euler("ZYX", euler)
    return Superquadric.from_pq(eps, scale, t, rot.as_quat(scalar_first=True))


def test_mp_row_round_trip_intrinsic_zyx() -> None:
    sq = _sq()
    row = sq.to_mp_row()
    np.testing.assert_allclose(row[5:8], [0.3, -0.5, 1.1], atol=1e-12)
    back = Superquadric.from_mp_row(row)
    np.testing.assert_allclose(back.object_from_sq, sq.object_from_sq, atol=1e-12)


def test_surface_points_have_unit_inside_outside() -> None:
    for eps in [(0.2, 0.2), (0.5, 1.5), (1.0, 1.0), (1.9, 0.3)]:
        sq = _sq(eps=eps)
        f = sq.inside_outside(sq.surface_points(40, 40))
        np.testing.assert_allclose(f, 1.0, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(sq.radial_distance(sq.surface_points(40, 40)), 0.0, atol=1e-9)


def test_ellipsoid_radial_distance_on_axes() -> None:
    sq = Superquadric.from_pq((1.0, 1.0), (0.1, 0.2, 0.3), [0, 0, 0], [1, 0, 0, 0])
    pts = np.array([[0.15, 0, 0], [0, 0.1, 0], [0, 0, 0.6]])
    np.testing.assert_allclose(sq.radial_distance(pts), [0.05, -0.1, 0.3], atol=1e-12)


def test_volume_matches_mesh() -> None:
    for eps in [(0.3, 0.3), (1.0, 1.0), (1.5, 0.5)]:
        sq = _sq(eps=eps)
        m = superquadric_mesh(sq, 96, 192)
        assert m.is_watertight
        assert m.volume == pytest.approx(sq.volume(), rel=0.01)


def test_box_like_volume_is_box() -> None:
    sq = Superquadric.from_pq((0.01, 0.01), (0.1, 0.2, 0.3), [0, 0, 0], [1, 0, 0, 0])
    assert sq.volume() == pytest.approx(0.2 * 0.4 * 0.6, rel=0.02)


def test_union_inside() -> None:
    a = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), matrix_from_pq([0, 0, 0], [1, 0, 0, 0]))
    b = Superquadric((1.0, 1.0), (0.1, 0.1, 0.1), matrix_from_pq([1, 0, 0], [1, 0, 0, 0]))
    inside = superquadrics_inside([a, b], [[0, 0, 0], [1, 0.05, 0], [0.5, 0, 0]])
    assert inside.tolist() == [True, True, False]


@pytest.mark.parametrize(
    "eps,scale",
    [
        ((0.0, 1.0), (1, 1, 1)),
        ((1.0, 2.5), (1, 1, 1)),
        ((1.0, 1.0), (1, -1, 1)),
        ((1.0, 1.0), (1, np.nan, 1)),
    ],
)
def test_bad_parameters(eps, scale) -> None:
    with pytest.raises(InvalidInput):
        Superquadric(eps, scale, np.eye(4))
