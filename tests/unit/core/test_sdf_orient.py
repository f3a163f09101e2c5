"""Flipped faces of a soup do not change its SDF (core._sdf_orient, sdf's winding stage)."""

from __future__ import annotations

import numpy as np
import trimesh

from sqgrasp.core._sdf_orient import orient_consistently
from sqgrasp.core.sdf import compute_sdf
from sqgrasp.evaluation.shape_set import load_set_object


def _rack() -> trimesh.Trimesh:
    """Two thin shelves on four rods: exterior pockets the winding stage probes."""
    parts = [
        trimesh.creation.box(
            extents=[0.8, 0.4, 0.012],
            transform=trimesh.transformations.translation_matrix([0, 0, z]),
        )
        for z in (0.1, 0.7)
    ]
    for x in (-0.4, 0.4):
        for y in (-0.2, 0.2):
            parts.append(trimesh.creation.cylinder(0.008, segment=[[x, y, 0.0], [x, y, 0.8]]))
    m = trimesh.util.concatenate(parts)
    return trimesh.Trimesh(m.vertices, m.faces, process=False)


def test_patches_come_out_consistently_wound() -> None:
    m = _rack()
    tri = m.vertices[m.faces]
    flipped = tri.copy()
    pick = np.random.default_rng(1).random(len(tri)) < 0.3
    flipped[pick] = flipped[pick][:, ::-1]
    fixed, n = orient_consistently(flipped, 1.0)
    assert 0 < n < len(tri)
    # Every closed part is wound one way throughout: its signed volume is +-its volume.
    start = 0
    for part_faces in [12, 12] + [
        len(trimesh.creation.cylinder(0.008, segment=[[0, 0, 0], [0, 0, 1]]).faces)
    ] * 4:
        part = fixed[start : start + part_faces]
        start += part_faces
        vol = np.einsum("ij,ij->i", part[:, 0], np.cross(part[:, 1], part[:, 2])).sum() / 6
        true = (
            np.einsum(
                "ij,ij->i",
                tri[start - part_faces : start, 0],
                np.cross(tri[start - part_faces : start, 1], tri[start - part_faces : start, 2]),
            ).sum()
            / 6
        )
        assert abs(abs(vol) - abs(true)) < 1e-12
    assert orient_consistently(tri, 1.0)[1] == 0  # a consistent mesh is left alone


def test_soup_with_flipped_faces_has_the_clean_sdf() -> None:
    # The tube rack of the shape set: with 30% of its faces flipped, the winding stage
    # used to see leaks outside it and fill 1,247 exterior grid points as interior.
    m = load_set_object("tube_rack_a").mesh
    faces = m.faces.copy()
    pick = np.random.default_rng(0).random(len(faces)) < 0.3
    faces[pick] = faces[pick][:, ::-1]
    soup = trimesh.Trimesh(m.vertices, faces, process=False)
    clean, dirty = compute_sdf(m, resolution=100), compute_sdf(soup, resolution=100)
    assert dirty.info["sign_decided"]["winding_faces_flipped"] > 0
    np.testing.assert_array_equal(np.sign(clean.values), np.sign(dirty.values))
