"""The surface rule of the sparse field (``coarse_to_fine.fused_values``) on thin parts, with
the true depth maps in place of the field's: what the rule itself gives, known answers.

A 2 cm rod and a 1.2 cm slab seen from 0.6 m at 96 x 72 px are 2.3 and 1.4 pixels thick
(8.8 mm per pixel). Before the rule was made conservative about the pixel grid (mask edges
midway between pixel centres, the depth at the nearest pixel centre) the same scenes gave
IoU 0.44 (rod) and 0.31 (tilted slab): every view's half-pixel error, minimised over 24
views, ate the parts' rims.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mb_scene import ELEVATIONS, SMALL, true_depth_views

from sqgrasp.model_builder.build import BuildOptions, extract_surface
from sqgrasp.model_builder.camera import orbit_poses
from sqgrasp.model_builder.coarse_to_fine import (
    TrainingViews,
    fused_values,
    nearest_corner_depth,
    silhouette_value,
)
from sqgrasp.model_builder.quality import mesh_volume_iou
from sqgrasp.model_builder.sparse_field import Lattice


def _scene(mesh: trimesh.Trimesh) -> tuple[TrainingViews, list[np.ndarray]]:
    """24 views from 0.6 m: masks and true ray distances [m] (inf off the object)."""
    return true_depth_views(mesh, orbit_poses(24, 0.6, ELEVATIONS))


def _rule_mesh(mesh: trimesh.Trimesh, cells: int) -> tuple[trimesh.Trimesh, TrainingViews]:
    views, depths = _scene(mesh)
    lat = Lattice.around(mesh.bounds[0] - 0.01, mesh.bounds[1] + 0.01, cells)
    value = fused_values(lat.points(np.arange(int(np.prod(lat.shape)))), views, depths, 0.0)
    value = np.clip(value, -3 * lat.voxel, 3 * lat.voxel).reshape(lat.shape)
    return extract_surface(value.astype(np.float32), lat, BuildOptions()), views


def _tilted_slab() -> trimesh.Trimesh:
    slab = trimesh.creation.box((0.2, 0.012, 0.2))
    return slab.apply_transform(trimesh.transformations.rotation_matrix(0.5, [1.0, 1.0, 0.0]))


@pytest.mark.parametrize(
    ("name", "mesh", "cells", "least_iou"),
    [
        # Measured 0.842 (rod) and 0.874 (tilted slab, 0.85 at 64 cells).
        ("rod 2 x 2 x 30 cm", trimesh.creation.box((0.02, 0.02, 0.3)), 96, 0.80),
        ("slab 1.2 cm, tilted", _tilted_slab(), 64, 0.80),
    ],
)
def test_thin_part_iou_with_true_depths(
    name: str, mesh: trimesh.Trimesh, cells: int, least_iou: float
) -> None:
    built, views = _rule_mesh(mesh, cells)
    iou = mesh_volume_iou(built, mesh)
    assert iou >= least_iou, f"{name}: IoU {iou:.3f}"
    # The conservative silhouettes hold the object: its surface lies inside every cone,
    # up to the bilinear reading of the edge distance between pixel centres (< 1/4 px).
    surface, _ = trimesh.sample.sample_surface(mesh, 2000, seed=0)
    assert silhouette_value(surface, views).min() > -0.25 * 0.6 / SMALL.fx


def test_nearest_corner_depth_takes_the_nearer_side_of_an_edge() -> None:
    # A near part (1 m) on the left two columns, a far wall (3 m) right, background below.
    depth = np.array([[1.0, 1.0, 3.0, 3.0], [1.0, 1.0, 3.0, 3.0], [np.inf, np.inf, np.inf, np.inf]])
    # Between columns 1 and 2 (the centre of 2 is nearer, but it sees the wall); on the
    # wall; next to the background (only the part counts); between two wall centres.
    u = np.array([2.1, 2.4, 0.8, 3.2])
    v = np.array([0.5, 1.0, 2.2, 0.7])
    np.testing.assert_array_equal(nearest_corner_depth(depth, u, v), [1.0, 1.0, 1.0, 3.0])
    # All four corners background: no surface there.
    assert nearest_corner_depth(np.full((2, 2), np.inf), np.array([1.0]), np.array([1.0]))[0] == (
        np.inf
    )


def test_a_point_no_view_sees_is_not_the_object() -> None:
    rod = trimesh.creation.box((0.02, 0.02, 0.3))
    views, depths = _scene(rod)
    # The rod's centre; a point off to the side that every view sees as background; one
    # 3 m above, outside every view's frustum (nothing shows the object there).
    points = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 3.0]])
    sil = silhouette_value(points, views)
    assert sil[0] > 0 and sil[1] < 0 and sil[2] == -np.inf
    assert fused_values(points, views, depths, 0.0)[2] == -np.inf


def test_with_two_votes_one_wrong_mask_does_not_carve_the_object() -> None:
    """A 0.3 x 0.2 x 0.2 m box seen by 24 views, one of whose masks misses a patch of the box
    (as ``isolate`` does where the object's colour matches the floor behind it). With one vote
    that view's silhouette frees a cone through the solid: the box's centre reads outside.
    With two, it stays inside; a point beside the box that every mask excludes stays outside."""
    box = trimesh.creation.box((0.3, 0.2, 0.2))
    views, depths = _scene(box)
    # The views look at the origin, the box's centre, which projects to the principal point.
    r, c = int(SMALL.cy), int(SMALL.cx)
    masks = [m.copy() for m in views.masks]
    assert masks[0][r, c]
    masks[0][r - 3 : r + 4, c - 3 : c + 4] = False  # a 7 x 7 px patch of the box missed
    points = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])  # the centre; beside the box
    one = TrainingViews(views.images, masks, views.poses, SMALL)
    two = TrainingViews(views.images, masks, views.poses, SMALL, silhouette_votes=2)
    assert silhouette_value(points, one)[0] < 0  # the wrong mask carves the centre
    assert silhouette_value(points, two)[0] > 0.05  # >= 5 cm inside: the other views hold it
    assert silhouette_value(points, two)[1] < 0
    assert fused_values(points, two, depths, 0.0)[0] > 0
    with pytest.raises(ValueError, match="silhouette_votes must be 1 or 2"):
        TrainingViews(views.images, masks, views.poses, SMALL, silhouette_votes=3)
