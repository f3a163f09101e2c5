"""The grid laid along a turned object's own box axes (``core.grid_frame``,
``pipeline.decompose_sdf``): shapes with known axes, and a turned object decomposes like
its upright self.

Before, a 0.6 x 0.6 x 0.012 m slab turned 30 degrees in its plane came out as 53 SQs (5
upright) and a table turned at random as 14-60 SQs (11 upright).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from sqgrasp.core import pipeline
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grid_frame import GridFrameParams, alignment, grid_frame
from sqgrasp.core.pipeline import DecomposeParams, decompose
from sqgrasp.evaluation.shape_set import true_volume_iou

YAW_30 = trimesh.transformations.rotation_matrix(np.radians(30.0), [0, 0, 1])
RANDOM = np.eye(4)
RANDOM[:3, :3] = Rotation.from_euler("zyx", [0.7, -0.4, 0.25]).as_matrix()


def _table() -> list[trimesh.Trimesh]:
    """A 1.2 x 0.8 m table, 2.5 cm top, four 4 cm legs: 5 watertight parts."""
    top = trimesh.creation.box((1.2, 0.8, 0.025))
    top.apply_translation([0, 0, 0.7375])
    legs = []
    for x in (-0.55, 0.55):
        for y in (-0.35, 0.35):
            leg = trimesh.creation.box((0.04, 0.04, 0.725))
            leg.apply_translation([x, y, 0.3625])
            legs.append(leg)
    return [top, *legs]


def _axis_error_deg(rotation: np.ndarray, truth: np.ndarray) -> float:
    """Largest angle [deg] between a column of ``rotation`` and its nearest column of
    ``truth`` (either sign): 0 when they are the same axes in any order."""
    cos = np.max(np.abs(truth.T @ rotation), axis=0)
    return float(np.degrees(np.arccos(np.clip(cos.min(), -1.0, 1.0))))


@pytest.mark.parametrize("turn", [YAW_30, RANDOM], ids=["yaw 30", "random"])
def test_turned_box_gives_its_own_axes(turn: np.ndarray) -> None:
    box = trimesh.creation.box((0.6, 0.4, 0.3), transform=turn)
    frame = grid_frame(box)
    assert frame is not None
    assert frame.alignment == pytest.approx(1.0)
    pose = frame.object_from_grid
    assert _axis_error_deg(pose[:3, :3], turn[:3, :3]) < 0.5
    assert np.isclose(np.linalg.det(pose[:3, :3]), 1.0)
    # A rotation about the centre of the bounds: that point stays where it is.
    centre = box.bounds.mean(axis=0)
    assert np.allclose(pose[:3, :3] @ centre + pose[:3, 3], centre)


@pytest.mark.parametrize(
    "mesh",
    [
        trimesh.creation.box((0.6, 0.4, 0.3)),
        trimesh.creation.cylinder(0.2, 0.6, sections=64),
        trimesh.util.concatenate(_table()),
    ],
    ids=["upright box", "upright cylinder", "upright table"],
)
def test_an_upright_or_round_object_keeps_its_frame(mesh: trimesh.Trimesh) -> None:
    assert grid_frame(mesh) is None


def test_alignment_scores() -> None:
    axes = np.eye(3)
    assert alignment(axes, np.eye(3)) == pytest.approx(1.0)
    turned = Rotation.from_euler("z", 45, degrees=True).as_matrix()
    # x and y normals at 45 degrees: 2 cos^4 45 = 0.5 each; z still 1.
    assert alignment(axes, turned) == pytest.approx((0.5 + 0.5 + 1.0) / 3)


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), "0.1"])
@pytest.mark.parametrize("name", ["min_gain", "sure"])
def test_bad_settings_are_refused(name: str, value: object) -> None:
    with pytest.raises(InvalidInput, match=name):
        GridFrameParams(**{name: value})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("name", "solids"),
    [
        ("slab 12 mm", [trimesh.creation.box((0.6, 0.6, 0.012))]),
        ("table", _table()),
    ],
)
@pytest.mark.parametrize("turn", [YAW_30, RANDOM], ids=["yaw 30", "random"])
def test_a_turned_object_decomposes_like_its_upright_self(
    name: str, solids: list[trimesh.Trimesh], turn: np.ndarray
) -> None:
    upright = decompose(trimesh.util.concatenate(solids))
    turned_solids = [s.copy().apply_transform(turn) for s in solids]
    turned = decompose(trimesh.util.concatenate(turned_solids))
    assert len(turned.superquadrics) <= len(upright.superquadrics) + 6
    assert true_volume_iou(turned.superquadrics, turned_solids, n=100_000) >= 0.97
    assert turned.coverage.surface >= 0.99


def test_the_first_fit_is_kept_when_the_turned_one_scores_lower(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    slab = trimesh.creation.box((0.6, 0.6, 0.012), transform=YAW_30)
    sdf = pipeline.build_sdf(slab)
    own = pipeline.decompose_sdf(
        sdf, DecomposeParams(frame=GridFrameParams(min_gain=2.0)), mesh=slab
    )
    turned = pipeline.decompose_sdf(sdf, mesh=slab)  # its frame scores 1: fitted alone
    checked = DecomposeParams(frame=GridFrameParams(sure=2.0))
    assert len(turned) < len(own)  # 5 against 53 when measured
    assert len(pipeline.decompose_sdf(sdf, checked, mesh=slab)) == len(turned)
    # With no slack the turned fit must beat the first on the slab's staircase SDF, which
    # it does not: the first is returned as it is.
    monkeypatch.setattr(pipeline, "GRID_FRAME_IOU_SLACK", -1.0)
    kept = pipeline.decompose_sdf(sdf, checked, mesh=slab)
    assert len(kept) == len(own)
    assert all(
        np.allclose(a.object_from_sq, b.object_from_sq) for a, b in zip(kept, own, strict=True)
    )
