"""The "built" variant: rendered views -> model builder -> the mesh the methods see.

One small object (box_1) with a tiny capture and build (8 views of 48 x 36 px, a 24^3
field, 30 steps) through the harness API and the report writer; the capture geometry and
the settings' checks on their own.
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.evaluation.built import BuildParams, build_from_views, capture_poses
from sqgrasp.evaluation.dataset import load_object
from sqgrasp.evaluation.harness import METHODS, ObjectResult, quick_config, run
from sqgrasp.evaluation.report import write_report

TINY = BuildParams(n_views=8, width=48, resolution=24, iterations=30)
CFG = quick_config(("box_1",), variant="built", build=TINY, pictures=False)


@pytest.fixture(scope="module")
def built_run() -> list[ObjectResult]:
    return run(CFG)


def test_built_variant_rows_exist_and_are_finite(built_run: list[ObjectResult]) -> None:
    (res,) = built_run
    assert res.name == "box_1" and res.variant == "built"
    assert list(res.methods) == list(METHODS)
    for name, m in res.methods.items():
        assert m.error == "", (name, m.error)
        s = m.summary
        assert s.views == CFG.n_views and math.isfinite(s.mNum) and 0.0 <= s.mNum <= CFG.top_k
        # mTD / mRD exist exactly when some view had a valid grasp.
        assert math.isfinite(s.mTD) == math.isfinite(s.mRD) == (s.views_ok > 0)
    # No assertion on how many grasps are valid: at a 24^3 field (3.7 cm voxels) box_1's lid
    # overhang and handles, its only graspable parts, are below the build's resolution.
    f = res.fidelity
    assert f.error == "" and f.n_sq >= 1
    assert (f.build_capture, f.build_views, f.registered) == ("plain", 8, 8)
    assert f.isolation == "plain background" and math.isnan(f.align_rms_m)
    # The built box is near the true one (measured: IoU 0.81, Chamfer 1.7 cm at this setting).
    assert 0.6 < f.model_iou_gt <= 1.0
    assert 0.0 < f.model_chamfer_m < 0.05
    assert all(math.isfinite(x) for x in (f.iou_model, f.iou_gt, f.chamfer_m, f.chamfer_pct))
    for stage in ("build", "build_render", "build_train", "build_carve", "model_fidelity"):
        assert res.seconds[stage] > 0.0, stage
    assert "degrade" not in res.seconds


def test_report_says_built_and_shows_the_model_fidelity(
    built_run: list[ObjectResult], tmp_path: Path
) -> None:
    files = write_report(built_run, CFG, tmp_path, "sqgrasp eval --variant built", 1.0)
    report = files["report.md"].read_text()
    assert "**Variant: `built`**" in report and "model builder" in report
    assert "8 views of 48x36 px" in report and "field grid 24^3, 30 steps" in report
    with files["fidelity.csv"].open(newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["variant"] == "built" and row["error"] == ""
    assert float(row["model_iou_gt"]) == built_run[0].fidelity.model_iou_gt
    assert (row["build_capture"], row["registered"], row["build_views"]) == ("plain", "8", "8")
    assert "### The built models' captures" in report and "| box_1 | plain | 8/8 |" in report
    assert f"| {float(row['model_iou_gt']):.3f} |" in report
    with files["timings.csv"].open(newline="") as fh:
        stages = {r["stage"] for r in csv.DictReader(fh)}
    assert {"build", "build_train"} <= stages


def test_the_build_repeats_with_the_seed() -> None:
    box = load_object("box_1").mesh
    short = replace(TINY, n_views=6, iterations=10)  # repeatability does not need a good model
    a, _, rec = build_from_views(box, 5, short)
    b, _, _ = build_from_views(box, 5, short)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    # Known poses on the plain background: every view posed, no alignment to report.
    assert (rec.capture, rec.views, rec.registered) == ("plain", 6, 6)
    assert rec.isolation == "plain background" and rec.scale_source.startswith("given poses")
    assert math.isnan(rec.align_rms_m) and math.isnan(rec.align_scale)


def test_capture_poses_look_at_the_object_from_above_and_around() -> None:
    box = load_object("box_1").mesh
    intr = TINY.intrinsics()
    assert (intr.width, intr.height) == (48, 36)
    centre = box.bounds.mean(axis=0)
    poses = capture_poses(box, intr, TINY, seed=3)
    assert len(poses) == 8
    eyes = np.array([p[:3, 3] for p in poses])
    dist = np.linalg.norm(eyes - centre, axis=1)
    np.testing.assert_allclose(dist, dist[0])  # one radius
    # The bounding sphere spans 90 % of the narrower (vertical) field of view.
    half_fov = np.arctan(0.5 * intr.height / intr.fy)
    assert dist[0] == pytest.approx(0.5 * np.linalg.norm(box.extents) / np.sin(0.9 * half_fov))
    for p, eye in zip(poses, eyes, strict=True):
        np.testing.assert_allclose(p[:3, :3].T @ p[:3, :3], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(
            p[:3, 2], (centre - eye) / np.linalg.norm(centre - eye), atol=1e-12
        )
        assert p[:3, 1] @ [0.0, 0.0, 1.0] <= 1e-12  # image "down" never points up: upright views
    elevations = np.degrees(np.arcsin((eyes[:, 2] - centre[2]) / dist))
    assert sorted({round(e, 6) for e in elevations}) == pytest.approx([10.0, 35.0, 60.0])
    assert (eyes[:, 2] > box.bounds[1, 2] - 0.5 * box.extents[2]).all()  # never below the centre
    # The seed turns the orbit about the vertical and nothing else.
    other = capture_poses(box, intr, TINY, seed=4)
    assert not np.allclose(eyes, [p[:3, 3] for p in other])
    np.testing.assert_allclose([p[2, 3] for p in other], eyes[:, 2])
    np.testing.assert_array_equal(eyes, [p[:3, 3] for p in capture_poses(box, intr, TINY, seed=3)])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"n_views": 2}, r"needs >= 3 views"),
        ({"width": 8}, r"width must be in \[16, 640\]"),
        ({"elevations_deg": (-20.0, 30.0)}, r"elevations must be in \[0, 85\] deg"),
        ({"elevations_deg": ()}, r"elevations must be in"),
        ({"threads": 0}, r"threads must be >= 1"),
        ({"resolution": 4}, r"resolution must be in \[8, 256\]"),
    ],
)
def test_bad_build_settings_are_refused(change: dict[str, object], message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        replace(TINY, **change)


def test_the_variant_is_checked() -> None:
    with pytest.raises(
        InvalidInput, match=r"variant must be one of \('reconstructed', 'built', 'original'\)"
    ):
        quick_config(("box_1",), variant="nerf")
