"""The "built" variant's pose-free capture (``--built-capture room``): the object standing in
the textured room, built without poses or masks, brought into the object's frame by its
recovered cameras.

box_1 (0.61 x 0.41 x 0.39 m), 30 views of 256 x 192 px on two rings (25 and 45 deg: what
pycolmap and the mask-free isolation need of a box), the sparse field at 48 cells, 60 steps,
1 torch thread: through the harness's model stage, so the fidelity row is the one the
report writes.
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.evaluation import cli
from sqgrasp.evaluation.built import CAPTURES, ROOM_BUILD, BuildParams, _moved_plane
from sqgrasp.evaluation.dataset import EvalObject, load_object
from sqgrasp.evaluation.harness import (
    QUICK_BUILD,
    EvalConfig,
    Fidelity,
    ObjectResult,
    _model,
    _Timer,
    object_seed,
    quick_config,
)
from sqgrasp.evaluation.report import _fidelity_rows
from sqgrasp.model_builder.poses import align_cameras

ROOM = replace(
    ROOM_BUILD,
    n_views=30,
    elevations_deg=(25.0, 45.0),
    resolution=48,
    iterations=60,
    threads=1,
)
CFG = quick_config(("box_1",), variant="built", build=ROOM, pictures=False)


def _built(cfg: EvalConfig, obj: EvalObject) -> tuple[trimesh.Trimesh | None, Fidelity]:
    fid = Fidelity()
    model = _model(cfg, obj, object_seed(cfg.seed, obj.name), fid, _Timer(), lambda _m: None)
    return model, fid


@pytest.fixture(scope="module")
def box() -> EvalObject:
    return load_object("box_1")


@pytest.fixture(scope="module")
def room_build(box: EvalObject) -> tuple[trimesh.Trimesh | None, Fidelity]:
    return _built(CFG, box)


def test_the_pose_free_model_lands_in_the_objects_frame(
    box: EvalObject, room_build: tuple[trimesh.Trimesh | None, Fidelity]
) -> None:
    model, fid = room_build
    assert model is not None, fid.error
    assert fid.error == ""
    # pycolmap's frame has nothing to do with the object's: only the alignment by the
    # recovered cameras puts the mesh there. Measured: bounds within 2.0 cm, IoU 0.92,
    # Chamfer 1.6 cm (1.9 % of the diagonal).
    assert np.abs(model.bounds - box.mesh.bounds).max() < 0.03
    assert fid.model_iou_gt >= 0.8
    assert fid.model_chamfer_m < 0.025
    # Measured: 30 of 30 registered (pycolmap's mapper runs threads: the count can vary),
    # cameras 2.2 mm RMS from the truth, the known distance's scale off by 0.1 %.
    assert fid.build_capture == "room" and fid.build_views == 30
    assert fid.registered >= 27
    assert fid.isolation == "region"
    assert fid.scale_source.startswith("known distance")
    assert 0.0 < fid.align_rms_m < 0.01
    assert fid.align_scale == pytest.approx(1.0, abs=0.01)
    # The floor the build found, moved into the object's frame with the cameras: the true
    # floor (box_1 stands on z = 0) within a few mm and under a degree.
    assert fid.floor_source == "build" and fid.floor_plane is not None
    assert abs(fid.floor_error_m) < 0.005, fid.floor_error_m
    assert fid.floor_tilt_deg < 1.0, fid.floor_tilt_deg


def test_the_report_row_carries_the_capture(
    box: EvalObject, room_build: tuple[trimesh.Trimesh | None, Fidelity]
) -> None:
    _, fid = room_build
    gt = box.mesh
    res = ObjectResult(
        box.name, box.category, box.source, "built", len(gt.faces), 1.0, [], {}, fid, {}, gt
    )
    (row,) = _fidelity_rows([res])
    assert row["build_capture"] == "room" and row["build_views"] == 30
    assert row["registered"] == fid.registered
    assert row["isolation"] == "region" and row["scale_source"] == fid.scale_source
    assert row["align_rms_m"] == fid.align_rms_m and row["align_scale"] == fid.align_scale
    assert row["floor_source"] == "build" and row["floor_error_m"] == fid.floor_error_m


def test_a_capture_that_does_not_register_is_reported_for_its_object(box: EvalObject) -> None:
    # Three views 120 degrees apart share no features: pycolmap registers (almost) none. The
    # build fails for this object only; the harness records why instead of raising.
    cfg = replace(CFG, build=replace(ROOM, n_views=3))
    model, fid = _built(cfg, box)
    assert model is None
    assert re.search(r"(0|only [0-2]) of 3 images registered", fid.error), fid.error
    assert fid.build_capture == "room" and fid.build_views == 3
    assert math.isnan(fid.model_iou_gt)


def test_a_plane_moves_with_the_frame() -> None:
    rng = np.random.default_rng(3)
    b_from_a = trimesh.transformations.rotation_matrix(0.9, [0.2, 1.0, -0.4])
    b_from_a[:3, 3] = [0.4, -1.2, 2.0]
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    plane_a = (*normal, 0.37)
    # Points of the plane in A are points of the moved plane in B.
    in_plane = rng.normal(size=(20, 3))
    in_plane -= np.outer(in_plane @ normal + 0.37, normal)
    moved = np.asarray(_moved_plane(plane_a, b_from_a))
    in_b = in_plane @ b_from_a[:3, :3].T + b_from_a[:3, 3]
    np.testing.assert_allclose(in_b @ moved[:3] + moved[3], 0.0, atol=1e-12)
    # ... and the side the normal points to stays that side.
    above = (normal * 0.5 - normal * 0.37) @ b_from_a[:3, :3].T + b_from_a[:3, 3]
    assert above @ moved[:3] + moved[3] == pytest.approx(0.5)


def test_the_rigid_alignment_keeps_the_recovered_scale() -> None:
    rng = np.random.default_rng(0)
    truth = [np.eye(4) for _ in range(6)]
    for p in truth:
        p[:3, 3] = rng.normal(size=3)
    rot = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 0.5])
    recovered: list[np.ndarray | None] = []
    for p in truth:
        q = np.eye(4)
        q[:3, 3] = 1.01 * (rot[:3, :3].T @ (p[:3, 3] - [0.3, 0.0, 0.0]))  # 1 % too large
        recovered.append(q)
    recovered[2] = None  # not registered: skipped
    rigid = align_cameras(recovered, truth, fit_scale=False)
    similar = align_cameras(recovered, truth)
    assert rigid.pairs == similar.pairs == 5
    assert similar.scale == pytest.approx(1 / 1.01) == rigid.scale
    assert similar.rms_m < 1e-9 < rigid.rms_m
    np.testing.assert_allclose(np.linalg.det(rigid.to_known[:3, :3]), 1.0)
    np.testing.assert_allclose(rigid.to_known[:3, :3], similar.to_known[:3, :3] * 1.01)
    with pytest.raises(InvalidInput, match="needs >= 3 views posed in both"):
        align_cameras([None, None, recovered[0], recovered[1]], truth[:4])


def _flags(*extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    return parser.parse_args(["eval", "--out", "x", "--variant", "built", *extra])


def test_the_cli_selects_the_capture_and_its_settings() -> None:
    assert cli.CAPTURES == CAPTURES == ("plain", "room")
    assert cli.build_params_of(_flags()) is None  # the harness's own default
    assert cli.build_params_of(_flags("--built-capture", "room")) == ROOM_BUILD
    assert cli.build_params_of(_flags("--built-capture", "plain")) == BuildParams()
    room = cli.build_params_of(_flags("--built-capture", "room", "--build-steps", "300",
                                      "--build-threads", "1"))  # fmt: skip
    assert room == replace(ROOM_BUILD, iterations=300, threads=1)
    quick = _flags("--build-resolution", "40")
    quick.quick = True
    assert cli.build_params_of(quick) == replace(QUICK_BUILD, resolution=40)
    args = _flags("--built-capture", "room", "--build-views", "40")
    assert "--built-capture room --build-views 40" in cli._command_line(args)
    with pytest.raises(InvalidInput, match="needs >= 3 views"):
        cli.build_params_of(_flags("--build-views", "2"))
    with pytest.raises(InvalidInput, match="build capture must be one of"):
        replace(ROOM_BUILD, capture="phone")
