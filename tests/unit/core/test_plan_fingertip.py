"""Handles close to a wall are held near the fingertips (pipeline.plan_grasps).

The evaluation's box_1 is a storage box whose handles stand 1.4 cm off its walls and whose
lid overhangs by 1.5 cm; with the palm l_t = 0.3 L off the surface, 6.3 cm of a Spot finger
reaches past a handle and into the wall, so every one of its candidates collided.
"""

from __future__ import annotations

import numpy as np

from sqgrasp.core.grasp_validation import GraspValidator
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import PlanParams, decompose, plan_grasps
from sqgrasp.evaluation.dataset import load_object


def test_a_box_with_close_handles_gets_fingertip_grasps() -> None:
    obj = load_object("box_1")
    dec = decompose(obj.mesh)
    plain = plan_grasps(
        obj.mesh, dec.sdf, dec.superquadrics, SPOT, PlanParams(shallow_standoff_ratio=0)
    )
    assert not plain.valid.any()  # what the paper's standoff alone gives
    gs = plan_grasps(obj.mesh, dec.sdf, dec.superquadrics, SPOT)
    assert gs.valid.sum() > 0
    # The added copies are the valid ones only, each a colliding candidate moved back along
    # its approach by (0.75 - 0.3) L, and each valid on the mesh when checked again alone.
    n = len(plain.valid)
    added = gs.object_from_grasp[n:]
    assert len(added) == gs.valid.sum() and gs.valid[n:].all()
    again = GraspValidator(obj.mesh, SPOT, sdf=dec.sdf).validate(added)
    assert again.valid.all()
    shift = 0.45 * SPOT.finger_length
    moved = [
        np.min(
            np.linalg.norm(
                plain.object_from_grasp[:, :3, 3] - (g[:3, 3] + shift * g[:3, 0]), axis=1
            )
        )
        for g in added
    ]
    assert max(moved) < 1e-9
