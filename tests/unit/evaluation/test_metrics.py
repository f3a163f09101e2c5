"""Table I metrics on hand-made cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.evaluation.metrics import ViewResult, evaluate_view, folded_euler_deg, summarise


def pose(rotvec_deg=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0)) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    out[:3, 3] = t
    return out


def test_grasp_at_the_gripper_pose_gives_zero() -> None:
    g = pose((10, 20, 30), (1, 2, 3))
    v = evaluate_view(g, g[None], np.array([True]))
    assert v.n_valid == 1 and v.chosen == 0
    assert v.translation == pytest.approx(0.0, abs=1e-12)
    assert v.rotation_deg == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(v.euler_deg, 0.0, atol=1e-6)


def test_ninety_degree_rotation_gives_ninety() -> None:
    cur = pose((0, 0, 0), (0, 0, 0))
    g = pose((0, 0, 90), (0.3, 0.4, 0.0))  # yaw 90 deg about z, 0.5 m away
    v = evaluate_view(cur, g[None], np.array([True]))
    assert v.rotation_deg == pytest.approx(90.0, abs=1e-6)
    assert v.translation == pytest.approx(0.5)
    np.testing.assert_allclose(np.abs(v.euler_deg), [0, 0, 90], atol=1e-6)


def test_roll_twin_is_the_same_grasp() -> None:
    cur = np.eye(4)
    g = pose((180, 0, 0))  # 180 deg roll about the approach axis x
    v = evaluate_view(cur, g[None], np.array([True]))
    assert v.rotation_deg == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(folded_euler_deg(g[:3, :3]), 0.0, atol=1e-6)


def test_chosen_is_the_valid_grasp_of_least_rotation() -> None:
    cur = np.eye(4)
    grasps = np.stack(
        [
            pose((0, 0, 5), (2, 0, 0)),  # least rotation but invalid
            pose((0, 0, 40), (0.1, 0, 0)),
            pose((0, 0, 20), (1.0, 0, 0)),
        ]
    )
    v = evaluate_view(cur, grasps, np.array([False, True, True]))
    assert v.chosen == 2 and v.n_valid == 2
    assert v.rotation_deg == pytest.approx(20.0, abs=1e-6)
    assert v.translation == pytest.approx(1.0)


def test_no_valid_grasp() -> None:
    v = evaluate_view(np.eye(4), np.stack([np.eye(4)] * 3), np.zeros(3, bool))
    assert v.n_valid == 0 and v.chosen is None and np.isnan(v.translation)


def test_summary_counts_failed_views_in_mnum_and_not_in_means() -> None:
    views = [
        ViewResult(50, 10, 0, 1.0, 30.0, np.array([0.0, 0.0, 30.0])),
        ViewResult(50, 20, 0, 2.0, 30.0, np.array([0.0, 0.0, -30.0])),
        ViewResult(50, 0),
    ]
    s = summarise(views)
    assert s.mNum == pytest.approx(10.0)  # (10 + 20 + 0) / 3
    assert s.views == 3 and s.views_ok == 2
    assert s.mTD == pytest.approx(1.5)
    assert s.mRD == pytest.approx(30.0)
    assert s.mRD_euler == pytest.approx(10.0)  # mean over 2 views x 3 components of |angle|
    # The reference's signed average: +30 and -30 cancel.
    assert s.mRD_ref_signed == pytest.approx(0.0)


def test_summary_with_no_successful_view_is_nan_not_an_error() -> None:
    s = summarise([ViewResult(50, 0), ViewResult(0, 0)])
    assert s.mNum == 0.0 and s.views_ok == 0 and np.isnan(s.mTD) and np.isnan(s.mRD)
