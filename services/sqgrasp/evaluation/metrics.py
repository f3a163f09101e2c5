"""The paper's Table I metrics: mNum, mTD, mRD, from the valid grasps of each view.

Per view: among the valid grasps, the *chosen* grasp is the one of least rotation from the
current gripper pose (as the paper and the reference pick it); its translation distance
``|t_g - t_cur|`` [m] and rotation distance are that view's TD and RD. A parallel-jaw grasp
and its 180-degree roll about the approach axis are the same grasp, so rotations are the
minimum over both.

- **mNum**: valid grasps per view, averaged over *all* views (views with none count 0).
- **mTD**: mean TD over the views that have a valid grasp (``views_ok``).
- **mRD**: mean absolute geodesic angle [deg] over those views (our headline figure).
- **mRD_euler**: the paper's Euler-component variant: relative rotation
  ``R_cur^T R_g`` as extrinsic 'xyz' Euler angles with the roll folded into [-90, 90] deg,
  the mean over views and the 3 components of the absolute angles.
- **mRD_ref_signed**: what the reference code printed: ``mean_k |sum_views r_k / n_ok|`` —
  the views' *signed* Euler angles are averaged first, so rotations of opposite sign cancel
  and the figure comes out smaller than any view's rotation (on one object's 8 views:
  14.0 deg from the reference code's formula against a mean |angle| of 35.2 deg).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.transforms import ROLL_180_ABOUT_X, grasp_rotation_distance


@dataclass(frozen=True)
class ViewResult:
    """One view of one method: how many grasps it returned, how many were valid, the choice."""

    n_returned: int
    n_valid: int
    chosen: int | None = None  # index into the returned grasps
    translation: float = float("nan")  # m
    rotation_deg: float = float("nan")  # geodesic, min over the roll twin
    euler_deg: np.ndarray = field(
        default_factory=lambda: np.full(3, np.nan)
    )  # (3,) signed, roll folded


def folded_euler_deg(rel_rotation: np.ndarray) -> np.ndarray:
    """(3,) extrinsic 'xyz' Euler angles [deg] of a relative rotation with the roll folded into
    [-90, 90] by the 180-degree twin (the reference's ranking fold)."""
    e = Rotation.from_matrix(rel_rotation).as_euler("xyz", degrees=True)
    if abs(e[0]) > 90.0:
        e = Rotation.from_matrix(rel_rotation @ ROLL_180_ABOUT_X).as_euler("xyz", degrees=True)
    return e


def evaluate_view(
    object_from_gripper: np.ndarray, object_from_grasp: np.ndarray, valid: np.ndarray
) -> ViewResult:
    """Choose the valid grasp of least rotation and measure it.

    Parameters
    ----------
    object_from_gripper : (4, 4) the current gripper pose.
    object_from_grasp : (n, 4, 4) the grasps the method returned.
    valid : (n,) bool, the shared validity check's verdicts.
    """
    grasps = np.asarray(object_from_grasp, dtype=float).reshape(-1, 4, 4)
    ok = np.asarray(valid, dtype=bool).reshape(-1)
    n_valid = int(np.count_nonzero(ok))
    if n_valid == 0:
        return ViewResult(len(grasps), 0)
    idx = np.flatnonzero(ok)
    rot = grasp_rotation_distance(object_from_gripper[:3, :3], grasps[idx, :3, :3])
    best = int(idx[int(np.argmin(rot))])
    rel = object_from_gripper[:3, :3].T @ grasps[best, :3, :3]
    return ViewResult(
        n_returned=len(grasps),
        n_valid=n_valid,
        chosen=best,
        translation=float(np.linalg.norm(grasps[best, :3, 3] - object_from_gripper[:3, 3])),
        rotation_deg=float(np.degrees(rot.min())),
        euler_deg=folded_euler_deg(rel),
    )


@dataclass(frozen=True)
class Summary:
    mNum: float
    mTD: float  # m, nan when no view succeeded
    mRD: float  # deg
    mRD_euler: float  # deg
    mRD_ref_signed: float  # deg
    views: int
    views_ok: int


def summarise(views: list[ViewResult]) -> Summary:
    """The per-object figures over its views (no division by zero when no view succeeds)."""
    n = len(views)
    ok = [v for v in views if v.n_valid > 0]
    m_num = float(np.mean([v.n_valid for v in views])) if n else float("nan")
    if not ok:
        nan = float("nan")
        return Summary(m_num, nan, nan, nan, nan, n, 0)
    eul = np.stack([v.euler_deg for v in ok])
    return Summary(
        mNum=m_num,
        mTD=float(np.mean([v.translation for v in ok])),
        mRD=float(np.mean([v.rotation_deg for v in ok])),
        mRD_euler=float(np.mean(np.abs(eul))),
        mRD_ref_signed=float(np.mean(np.abs(eul.sum(axis=0) / len(ok)))),
        views=n,
        views_ok=len(ok),
    )
