"""A finer grid where the caller's cannot resolve the object (core.finer_grid).

Known answer: a ring wall 1 cm thick on a 0.34 m diameter, at 50^3 (8.5 mm voxels, so the
curved wall is 1.2 voxels), is fitted a fraction of a voxel off; on a 100^3 grid it is
not. An object the caller's grid resolves never pays for a second fit.
"""

from __future__ import annotations

import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.finer_grid import FinerGridParams, finer_fit, thin_fraction
from sqgrasp.core.pipeline import DecomposeParams, build_sdf, decompose
from sqgrasp.evaluation.shape_set import true_volume_iou

RING = trimesh.creation.annulus(0.16, 0.17, height=0.25, sections=64)


def test_a_curved_wall_a_voxel_thick_is_fitted_on_a_finer_grid() -> None:
    coarse = decompose(RING, DecomposeParams(resolution=50, finer=FinerGridParams(below=0)))
    finer = decompose(RING, DecomposeParams(resolution=50))
    # The IoU is still the one against the caller's 50^3 SDF, the stored artifact.
    assert finer.sdf.shape == (50, 50, 50)
    assert coarse.iou < 0.88  # the case this is for (0.84 when written)
    assert finer.iou >= 0.9 and finer.iou > coarse.iou + 0.05
    true_coarse = true_volume_iou(coarse.superquadrics, [RING], n=200_000)
    true_finer = true_volume_iou(finer.superquadrics, [RING], n=200_000)
    assert true_finer >= 0.9 and true_finer > true_coarse + 0.05
    assert finer.coverage.surface >= 0.95


def test_an_object_the_grid_resolves_is_not_fitted_again() -> None:
    box = trimesh.creation.box([0.4, 0.3, 0.2])
    dec = decompose(box, DecomposeParams(resolution=40))
    assert dec.iou >= 0.9

    def must_not_run(_sdf: object) -> list:
        raise AssertionError("fitted again although the grid resolves the box")

    out = finer_fit(dec.superquadrics, dec.sdf, box, must_not_run)
    assert out is dec.superquadrics


def test_the_better_fit_is_kept_judged_on_the_finer_grid() -> None:
    """A finer fit that is worse there (here: no SQs at all) leaves the caller's SQs."""
    sdf = build_sdf(RING, DecomposeParams(resolution=50))
    sqs = decompose(RING, DecomposeParams(resolution=50, finer=FinerGridParams(below=0)))
    seen: list[int] = []

    def empty(fine: object) -> list:
        seen.append(fine.shape[0])  # type: ignore[attr-defined]
        return []

    out = finer_fit(sqs.superquadrics, sdf, RING, empty, FinerGridParams(factors=(1.5, 2.0)))
    assert out is sqs.superquadrics
    assert seen == [75, 100]  # both tried, each from the caller's resolution


@pytest.mark.parametrize(
    "kwargs",
    [
        {"below": 1.5},
        {"below": -0.1},
        {"factors": (0.5,)},
        {"max_resolution": 4},
        {"thin_fraction": 2.0},
    ],
)
def test_bad_settings_are_refused(kwargs: dict) -> None:
    with pytest.raises(InvalidInput):
        FinerGridParams(**kwargs)


def test_a_thick_body_fitted_loosely_is_not_fitted_again() -> None:
    """A low IoU on a thick body is a loose fit, not a wall the grid cannot see."""
    box = trimesh.creation.box([0.4, 0.3, 0.2])
    sdf = build_sdf(box, DecomposeParams(resolution=40))
    assert thin_fraction(sdf) < 0.5
    none: list = []  # IoU 0: as loose as a fit can be

    def must_not_run(_sdf: object) -> list:
        raise AssertionError("fitted again although the box is thick")

    assert finer_fit(none, sdf, box, must_not_run) is none
    assert thin_fraction(build_sdf(RING, DecomposeParams(resolution=50))) >= 0.9
