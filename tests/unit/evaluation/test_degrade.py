"""The NeRF-like degradation: deterministic, near the source surface, floaters and pinholes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.evaluation.degrade import DegradeParams, reconstruct_like_nerf
from sqgrasp.evaluation.harness import mesh_chamfer

BOX = trimesh.creation.box(extents=[0.4, 0.3, 0.2])
CLEAN = DegradeParams(resolution=40, noise=0.0, floaters=0, holes=0)


def test_clean_resampling_stays_within_a_voxel_of_the_surface() -> None:
    out = reconstruct_like_nerf(BOX, seed=0, params=CLEAN)
    pitch = 0.4 / 40
    assert out.is_watertight
    assert mesh_chamfer(out, BOX, 5000, seed=0) < pitch
    np.testing.assert_allclose(out.extents, BOX.extents, atol=1.5 * pitch)


def test_same_seed_same_mesh_other_seed_other_noise() -> None:
    p = DegradeParams(resolution=40)
    a, b = reconstruct_like_nerf(BOX, 3, p), reconstruct_like_nerf(BOX, 3, p)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    c = reconstruct_like_nerf(BOX, 4, p)
    assert len(c.vertices) != len(a.vertices) or not np.allclose(c.vertices, a.vertices)


def test_floaters_are_detached_pieces_and_holes_open_the_surface() -> None:
    with_floaters = reconstruct_like_nerf(
        BOX, 0, DegradeParams(resolution=40, noise=0.0, floaters=4, holes=0)
    )
    assert len(with_floaters.split(only_watertight=False)) > 1
    with_holes = reconstruct_like_nerf(
        BOX, 0, DegradeParams(resolution=40, noise=0.0, floaters=0, holes=3)
    )
    assert not with_holes.is_watertight


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(InvalidInput, match="resolution"):
        DegradeParams(resolution=4)
    with pytest.raises(InvalidInput):
        DegradeParams(holes=-1)
