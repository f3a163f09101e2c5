"""Marching Primitives' box start (``marching_primitives``, "Box start"): a solid that fills
its box is one superquadric, on the project's own 100^3 grid with its default padding.

From the reference's small start alone, a thick solid's fit stalls (its cost per active voxel
does not change as it grows through a uniform truncated inside, so the stopping rule ends it
early) and marching fills the rest with more SQs: a 0.5 m cube came out as the 50 SQs of
``max_division`` covering grid IoU 0.55 (measured before the box start).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.marching_primitives import MPParams, _tightest_box, marching_primitives
from sqgrasp.core.metrics import volume_iou
from sqgrasp.core.sdf import compute_sdf

TURN = trimesh.transformations.euler_matrix(0.4, 0.3, 0.2)


@pytest.mark.parametrize(
    ("name", "mesh", "flat"),
    [
        ("cube 0.5 m", trimesh.creation.box((0.5, 0.5, 0.5)), True),
        ("turned box", trimesh.creation.box((0.6, 0.4, 0.45), transform=TURN), True),
        ("cylinder", trimesh.creation.cylinder(0.2, 0.6, sections=64), None),
        ("sphere", trimesh.creation.icosphere(4, 0.3), False),
    ],
)
def test_a_solid_that_fills_its_box_is_one_superquadric(
    name: str, mesh: trimesh.Trimesh, flat: bool | None
) -> None:
    sdf = compute_sdf(mesh, resolution=100)
    sqs = marching_primitives(sdf)
    assert len(sqs) == 1, f"{name}: {len(sqs)} SQs"
    assert volume_iou(sqs, sdf) >= 0.97, name
    (sq,) = sqs
    # Its size is the solid's: the volume within 5 % (the box's corners are rounded a little).
    assert abs(sq.volume() / mesh.volume - 1.0) < 0.05, (name, sq.volume(), mesh.volume)
    if flat is True:  # box-like exponents
        assert max(sq.epsilon) <= 0.3, (name, sq.epsilon)
    elif flat is False:  # round
        assert min(sq.epsilon) >= 0.8, (name, sq.epsilon)


def test_the_turned_box_keeps_its_axes() -> None:
    box = trimesh.creation.box((0.6, 0.4, 0.45), transform=TURN)
    (sq,) = marching_primitives(compute_sdf(box, resolution=100))
    for k, side in enumerate((0.6, 0.4, 0.45)):
        j = int(np.argmin(np.abs(2.0 * np.asarray(sq.scale) - side)))
        assert abs(2.0 * sq.scale[j] - side) < 0.02, (side, sq.scale)
        assert abs(float(sq.rotation[:, j] @ TURN[:3, k])) >= np.cos(np.radians(3.0))


def test_without_the_box_start_a_cube_is_many_superquadrics() -> None:
    # The reference's behaviour, kept behind box_start_fill=0: what the box start fixes.
    sdf = compute_sdf(trimesh.creation.box((0.5, 0.5, 0.5)), resolution=100)
    plain = marching_primitives(sdf, MPParams(box_start_fill=0.0))
    assert len(plain) > 10
    assert volume_iou(plain, sdf) < 0.9


def test_tightest_box_of_known_voxel_sets() -> None:
    # An axis-aligned 4 x 3 x 2 block: its own box, filled.
    block = np.argwhere(np.ones((4, 3, 2), dtype=bool)).astype(float)
    rot, centre, half, fill = _tightest_box(block)
    np.testing.assert_allclose(rot, np.eye(3))
    np.testing.assert_allclose(centre, [1.5, 1.0, 0.5])
    np.testing.assert_allclose(half, [2.0, 1.5, 1.0])
    assert fill == pytest.approx(1.0)
    # A diagonal bar fills little of its axis-aligned box: its principal axes hold it.
    bar = np.array([[i + d, i, 0.0] for i in range(30) for d in (0, 1)])
    rot, _, half, fill = _tightest_box(bar)
    assert abs(rot[:, int(np.argmax(half))] @ np.array([1.0, 1.0, 0.0]) / np.sqrt(2)) > 0.99
    assert fill > 0.5 > len(bar) / (31 * 30)


def test_box_start_fill_is_checked() -> None:
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(InvalidInput, match="box_start_fill"):
            MPParams(box_start_fill=bad)


def test_a_flat_thick_box_is_one_superquadric() -> None:
    # 10 x 5 x 2 cm: the published fit holds the region of voxels deeper than T, so a box start
    # tried only where that fit fell short left the shallower voxels around it to 4 more SQs.
    box = trimesh.creation.box((0.1, 0.05, 0.02))
    sqs = marching_primitives(compute_sdf(box, resolution=100))
    assert len(sqs) == 1
    np.testing.assert_allclose(
        np.sort(2.0 * np.asarray(sqs[0].scale)), [0.02, 0.05, 0.1], atol=0.003
    )
