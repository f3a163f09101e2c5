"""The nearest grasp from a level hand beside a box (issue 20), sampled, validated and queried.

A rail 6 cm deep (x), 50 cm long (y) and 8 cm tall (z), as a chair's back rail: its shortest
axis is x, so the paper's sampler closes the jaws along x only, approaching from above,
below or the ends. The Spot jaws (9 cm) also span its 8 cm height, so the richer sampler
adds grasps closing along z, approaching horizontally. A level hand (approach -x toward the
rail, jaws closing vertically) in front of it then gets a level grasp.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.grasp_sampling import PAPER_SAMPLING, SamplingParams
from sqgrasp.core.grasp_validation import GraspValidator
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import PlanParams, make_query_index, plan_grasps
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.core.transforms import ROLL_180_ABOUT_X

EXTENTS = (0.06, 0.5, 0.08)
CENTRE = np.array([0.0, 0.0, 0.6])


@pytest.fixture(scope="module")
def rail() -> tuple[trimesh.Trimesh, list[Superquadric]]:
    mesh = trimesh.creation.box(extents=EXTENTS)
    mesh.apply_translation(CENTRE)
    pose = np.eye(4)
    pose[:3, 3] = CENTRE
    sq = Superquadric((0.1, 0.1), tuple(0.5 * np.array(EXTENTS)), pose)
    return mesh, [sq]


def level_hand(x: float) -> np.ndarray:
    """object_from_gripper: at (x, 0.03, rail centre height), approach -x, jaws vertical."""
    hand = np.eye(4)
    hand[:3, :3] = np.column_stack([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    hand[:3, 3] = [x, 0.03, CENTRE[2]]
    return hand


def query(rail, sampling: SamplingParams, hand: np.ndarray):
    mesh, sqs = rail
    validator = GraspValidator(mesh, SPOT)
    gs = plan_grasps(mesh, None, sqs, SPOT, PlanParams(sampling=sampling), validator=validator)
    return make_query_index(gs, sqs).query(hand, k=1).grasps[0], validator


def test_a_level_hand_beside_a_box_gets_a_level_grasp(rail) -> None:
    hand = level_hand(0.3)
    got, validator = query(rail, SamplingParams(), hand)
    assert np.degrees(got.rotation_distance) <= 10.0
    assert validator.validate(got.object_from_grasp[None]).valid[0]
    # In front of the rail, approaching it: the grasp's origin is on the hand's side.
    assert got.object_from_grasp[0, 3] > 0.0 and got.object_from_grasp[0, 0] < -0.9
    # The same hand rolled 180 degrees about its approach is the same hand: same grasp.
    rolled = hand.copy()
    rolled[:3, :3] = rolled[:3, :3] @ ROLL_180_ABOUT_X
    twin, _ = query(rail, SamplingParams(), rolled)
    np.testing.assert_array_equal(twin.object_from_grasp, got.object_from_grasp)
    assert twin.score == pytest.approx(got.score, abs=1e-12)


def test_the_papers_planes_alone_offer_no_level_grasp_there(rail) -> None:
    got, _ = query(rail, PAPER_SAMPLING, level_hand(0.3))
    assert np.degrees(got.rotation_distance) > 45.0
