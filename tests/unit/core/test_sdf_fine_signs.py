"""The finer grid's SDF costs (core.sdf sign hint, core._sdf_sign hole closing).

Known answers: the hole-closing split equals the round-by-round growth it replaces on
random label grids; an SDF taking its far signs from a coarser one is the SDF computed
without it, on an open thin-walled pail (whose cavity is what the hint skips).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from sqgrasp.core._sdf_sign import _nearer_to_inside
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.sdf import compute_sdf, hinted_states

_SIX = ndimage.generate_binary_structure(3, 1)


def _grown_by_rounds(todo: np.ndarray, outside: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Both labels one 6-step per round through ``todo``; a tie stays outside."""
    grown = np.zeros(todo.shape, dtype=np.int8)
    grown[outside], grown[inside] = 1, -1
    todo = todo.copy()
    while todo.any():
        ext = ndimage.binary_dilation(grown == 1, structure=_SIX) & todo
        inn = ndimage.binary_dilation(grown == -1, structure=_SIX) & todo & ~ext
        if not (ext.any() or inn.any()):
            break
        grown[ext], grown[inn] = 1, -1
        todo &= ~(ext | inn)
    return grown == -1


@pytest.mark.parametrize("seed", range(6))
def test_the_split_is_the_equal_speed_growth(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(30):
        shape = tuple(int(s) for s in rng.integers(3, 16, 3))
        labels = rng.choice(4, size=shape, p=[0.55, 0.2, 0.05, 0.2])  # todo/out/in/wall
        if rng.random() < 0.5:
            labels = ndimage.median_filter(labels, 3)  # corridors, not salt and pepper
        todo, outside, inside = labels == 0, labels == 1, labels == 2
        want = _grown_by_rounds(todo, outside, inside) & todo
        assert np.array_equal(_nearer_to_inside(todo, outside, inside), want)


def _open_pail() -> trimesh.Trimesh:
    """A 0.3 m pail open at the top: an 8 mm wall (a ring) on an 8 mm bottom disc (two
    overlapping parts, a soup), with two of the wall's outer faces missing (a hole the
    winding-number fallback closes)."""
    wall = trimesh.creation.annulus(0.142, 0.15, height=0.3, sections=48)
    wall.apply_translation([0, 0, 0.15])
    bottom = trimesh.creation.cylinder(radius=0.15, height=0.008, sections=48)
    bottom.apply_translation([0, 0, 0.004])
    keep = np.ones(len(wall.faces), dtype=bool)
    keep[np.argsort(wall.triangles_center[:, 0])[-2:]] = False
    wall = trimesh.Trimesh(wall.vertices, wall.faces[keep], process=False)
    return trimesh.util.concatenate([wall, bottom])


def test_a_coarse_sdf_gives_the_far_signs_without_changing_any() -> None:
    pail = _open_pail()
    coarse = compute_sdf(pail, resolution=40)
    plain = compute_sdf(pail, resolution=90)
    hinted = compute_sdf(pail, resolution=90, sign_hint=coarse)
    assert np.array_equal(hinted.values, plain.values)
    decided = hinted.info["sign_decided"]
    assert decided["hint_sign_points"] > 0.5 * 90**3
    assert decided["hint_sign_changed"] == 0
    # The cavity is no longer evaluated by winding numbers.
    assert decided["winding_candidates"] < 0.5 * plain.info["sign_decided"]["winding_candidates"]
    assert np.count_nonzero(plain.values < 0) > 0


def test_hint_states_are_clear_of_the_surface_only() -> None:
    box = trimesh.creation.box([0.4, 0.3, 0.2])
    coarse = compute_sdf(box, resolution=30)
    fine = compute_sdf(box, resolution=60)
    states = hinted_states(coarse, fine.origin, fine.spacing, 60)
    # Every hinted point is more than a fine voxel off the surface, with the right sign.
    assert np.all(np.abs(fine.values[states != 0]) > fine.spacing)
    assert np.array_equal(np.sign(fine.values[states != 0]), states[states != 0])
    assert np.count_nonzero(states == -1) > 0


def test_a_hint_truncated_too_close_is_refused() -> None:
    box = trimesh.creation.box([0.4, 0.3, 0.2])
    coarse = compute_sdf(box, resolution=30, band_voxels=2.0)
    with pytest.raises(InvalidInput, match="truncated at 2 voxels"):
        compute_sdf(box, resolution=60, sign_hint=coarse)


def test_a_hint_of_another_cube_is_refused() -> None:
    small = compute_sdf(trimesh.creation.box([0.2, 0.2, 0.2]), resolution=30)
    with pytest.raises(InvalidInput, match="does not cover the grid"):
        compute_sdf(trimesh.creation.box([0.4, 0.3, 0.2]), resolution=60, sign_hint=small)
