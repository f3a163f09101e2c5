"""The sparse field: lattice geometry, exact trilinear queries, empty space never sampled,
refinement keeping the values, the levels' steps (the training itself: test_build_model)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sqgrasp.core.errors import InvalidInput
from sqgrasp.model_builder.build import held_out_views
from sqgrasp.model_builder.coarse_to_fine import _upsample_axis, level_steps
from sqgrasp.model_builder.radiance_field import FieldParams, Rays
from sqgrasp.model_builder.sparse_field import Lattice, SparseGridField

LAT = Lattice(np.array([-0.5, -0.25, 0.0]), 0.1, (11, 6, 5))


def _linear(points: np.ndarray) -> np.ndarray:
    return 0.3 + points @ np.array([1.5, -2.0, 0.7])


def _field_with(values: np.ndarray, active: np.ndarray) -> SparseGridField:
    flat = np.flatnonzero(active.ravel())
    d = values[flat].astype(np.float32)
    return SparseGridField(LAT, active, d, np.zeros((len(flat), 3), np.float32))


def test_lattice_points_refinement_and_cover() -> None:
    pts = LAT.points(np.array([0, 5 * 6 * 5 + 2 * 5 + 3]))
    np.testing.assert_allclose(pts, [[-0.5, -0.25, 0.0], [0.0, -0.05, 0.3]])
    np.testing.assert_allclose(LAT.upper, [0.5, 0.25, 0.4])
    fine = LAT.refined()
    assert fine.shape == (21, 11, 9) and fine.voxel == pytest.approx(0.05)
    np.testing.assert_allclose(fine.upper, LAT.upper)
    cover = Lattice.around(np.zeros(3), np.array([1.0, 0.5, 0.26]), 4)
    assert cover.voxel == 0.25 and cover.shape == (5, 3, 3)
    assert np.all(cover.upper >= [1.0, 0.5, 0.26])


def test_upsampling_sets_a_fine_vertex_from_its_coarse_neighbours() -> None:
    a = np.array([False, True, False, False, True])
    up = _upsample_axis(a[:, None], 0)[:, 0]
    assert up.tolist() == [False, True, True, True, False, False, False, True, True]


def test_query_is_exact_trilinear_inside_active_cells() -> None:
    values = _linear(LAT.points(np.arange(np.prod(LAT.shape))))
    rf = _field_with(values, np.ones(LAT.shape, bool))
    rng = np.random.default_rng(0)
    pts = rng.uniform(LAT.lower, LAT.upper, (500, 3))
    sigma, _ = rf.query(torch.as_tensor(pts, dtype=torch.float32))
    raw = np.log(np.expm1(sigma.detach().numpy().astype(np.float64) * LAT.voxel / 4.0))
    np.testing.assert_allclose(raw, _linear(pts), atol=2e-4)


def test_empty_space_is_never_sampled_and_renders_background() -> None:
    active = np.zeros(LAT.shape, bool)
    active[2:4, 2:4, 1:3] = True  # one 1x1x1-cell block
    rf = _field_with(np.full(np.prod(LAT.shape), 8.0), active)
    assert rf.n_active == 8
    inside = torch.tensor([[-0.25, -0.02, 0.15]])
    far = torch.tensor([[0.4, 0.2, 0.35]])
    assert rf.occupied(inside).tolist() == [True] and rf.occupied(far).tolist() == [False]
    o = torch.tensor([[-2.0, -0.02, 0.15], [-2.0, 0.2, 0.35]])
    d = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    colour, acc = rf.render(Rays(o, d), 0.02, background=1.0)
    assert acc[0] > 0.99 and acc[1] == 0.0
    assert torch.allclose(colour[1], torch.ones(3))
    depth = rf.render_depth(Rays(o, d), 0.02)
    assert 1.6 < float(depth[0]) < 1.8 and depth[1] == float("inf")


def test_refined_field_keeps_the_values() -> None:
    values = _linear(LAT.points(np.arange(np.prod(LAT.shape))))
    rf = _field_with(values, np.ones(LAT.shape, bool))
    fine = rf.refined(np.ones(LAT.refined().shape, bool))
    pts = torch.as_tensor(
        np.random.default_rng(1).uniform(LAT.lower, LAT.upper, (300, 3)), dtype=torch.float32
    )
    np.testing.assert_allclose(
        fine.query(pts)[0].detach().numpy(), rf.query(pts)[0].detach().numpy(), rtol=2e-3
    )


def test_an_empty_occupancy_grid_is_refused() -> None:
    with pytest.raises(InvalidInput, match="occupancy grid is empty"):
        SparseGridField(LAT, np.zeros(LAT.shape, bool))


def test_levels_share_the_steps() -> None:
    assert level_steps(FieldParams(iterations=600)) == [180, 180, 240]
    assert FieldParams(resolution=24).level_count == 2
    assert FieldParams(resolution=256, levels=1).level_count == 1
    assert sum(level_steps(FieldParams(resolution=24, iterations=31))) == 31


def test_held_out_views_are_every_tenth() -> None:
    assert held_out_views(60) == (5, 15, 25, 35, 45, 55)
    assert held_out_views(9) == ()
