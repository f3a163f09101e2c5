"""Sheets modelled as one layer of faces through the thin-part pass (``core.thin_parts``):
known answers. Such a sheet has no inside, so Marching Primitives fits nothing and the pass
fits it alone: before, a 1 m square sheet came out as the 256 pieces of ``max_new`` covering
a third of it (its points lie on the mid-plane of their floored box, where the first-order
distance is meaningless; and turned in its plane, its axes were eigh's rounding)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.pipeline import decompose
from sqgrasp.core.thin_parts import _rectangle_axes

TURN_Z = trimesh.transformations.rotation_matrix(np.radians(30.0), [0.0, 0.0, 1.0])
TILT = trimesh.transformations.euler_matrix(0.3, 0.5, 0.2)


def _sheet(width: float, depth: float, pose: np.ndarray) -> trimesh.Trimesh:
    """A width x depth [m] rectangle of two triangles, no thickness, moved by ``pose``."""
    w, d = 0.5 * width, 0.5 * depth
    corners = [[-w, -d, 0.0], [w, -d, 0.0], [w, d, 0.0], [-w, d, 0.0]]
    return trimesh.Trimesh(corners, [[0, 1, 2], [0, 2, 3]]).apply_transform(pose)


@pytest.mark.parametrize(
    ("name", "pose"), [("level", np.eye(4)), ("turned 30 deg", TURN_Z), ("tilted", TILT)]
)
def test_a_rectangular_sheet_is_one_flat_box(name: str, pose: np.ndarray) -> None:
    dec = decompose(_sheet(1.2, 0.8, pose))
    assert len(dec.superquadrics) == 1, name
    assert dec.coverage.surface >= 0.995, name  # coverage is judged at surface samples
    (sq,) = dec.superquadrics
    got = np.sort(2.0 * np.asarray(sq.scale))
    np.testing.assert_allclose(got[1:], [0.8, 1.2], atol=0.01)
    assert got[0] <= 0.002  # the floor's thickness, not a slab's
    normal = pose[:3, 2]  # the sheet's normal: the SQ's thinnest axis
    thinnest = int(np.argmin(sq.scale))
    assert abs(float(sq.rotation[:, thinnest] @ normal)) >= np.cos(np.radians(1.0))


def test_a_triangular_sheet_is_covered_by_a_few_boxes() -> None:
    tri = trimesh.Trimesh([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[0, 1, 2]])
    dec = decompose(tri)
    assert dec.coverage.surface >= 0.995
    assert len(dec.superquadrics) <= 40  # measured 17; 256 (the cap) before


def test_rectangle_axes_follow_the_sides() -> None:
    rng = np.random.default_rng(0)
    flat = rng.uniform([-0.6, -0.4], [0.6, 0.4], size=(500, 2))
    c, s = np.cos(0.5), np.sin(0.5)
    turned = flat @ np.array([[c, s], [-s, c]])  # the rectangle turned by 0.5 rad
    u, v = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    points = np.column_stack([turned, np.zeros(500)])
    axes = _rectangle_axes(points, u, v)
    side = np.array([c, s, 0.0])  # where the 1.2 m side went
    assert max(abs(axes[:, 0] @ side), abs(axes[:, 1] @ side)) >= np.cos(np.radians(1.0))
    np.testing.assert_allclose(axes.T @ axes, np.eye(2), atol=1e-12)
    # Points on a line span no area: the given axes come back.
    line = np.column_stack([np.linspace(0, 1, 20), np.linspace(0, 1, 20), np.zeros(20)])
    np.testing.assert_array_equal(_rectangle_axes(line, u, v), np.column_stack([u, v]))
