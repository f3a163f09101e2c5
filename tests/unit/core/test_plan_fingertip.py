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
    # Rounds (pipeline.plan_grasps): the plane candidates, the valid fingertip copies, then
    # turned copies of every valid grasp. A fingertip copy is a colliding plane candidate
    # with its palm moved back along its approach (+x) by (0.75 - 0.3) L, same rotation.
    planes = len(plain.valid)  # no valid plane grasp, so ``plain`` has no turned copies
    shift = 0.45 * SPOT.finger_length
    cand = plain.object_from_grasp

    def is_tip(g: np.ndarray) -> bool:
        forward = g.copy()
        forward[:3, 3] += shift * g[:3, 0]
        return bool(np.min(np.abs(cand - forward).reshape(len(cand), -1).max(axis=1)) < 1e-9)

    added = gs.object_from_grasp[planes:]
    tip = np.array([is_tip(g) for g in added])
    n_tip = int(np.count_nonzero(tip))
    assert n_tip > 0 and tip[:n_tip].all()  # the fingertip round comes first
    assert gs.valid[planes : planes + n_tip].all()  # only valid copies are kept
    again = GraspValidator(obj.mesh, SPOT, sdf=dec.sdf).validate(added[:n_tip])
    assert again.valid.all()  # and they hold when checked on the mesh again
