"""What the per-object means do not show: grasps valid on the ground truth, and mTD per view.

Two tables beside the paper's figures (which stay as they are, ``metrics``):

- **Valid on the ground truth**: of the grasps each method returned (all views), the share
  the ground-truth judge accepts, and why the others fail (the judge's reasons). SuperQ-GRASP
  and Sampler+Mesh validate on the mesh they see; a reconstruction's errors show up here.
- **mTD on shared views and its floor**: a method's mTD is the mean over *its* views with a
  valid grasp, so a method that finds grasps only from the near (inner, r = 1.6 m) views
  averages shorter distances than one that finds them from every view. Per object: each
  baseline's mTD beside SuperQ-GRASP's over the views where both have a valid grasp, and the
  *floor* of an mTD over all views: a valid grasp needs true surface inside its closing
  region, whose points lie within ``reach = |(L, t/2, opening/2)|`` of the grasp origin, so a
  view's TD is at least the distance from the gripper to the true surface minus ``reach``.
  When a baseline's mTD (over fewer views) is below that floor, no method with a valid grasp
  from every view can be best on that object's mTD.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import trimesh

from ..core.gripper import GripperSpec
from .harness import METHODS, ObjectResult

#: Why a returned grasp is not valid on the ground truth (the judge's reasons).
FAIL_REASONS = ("collision", "antipodal", "width")


def gt_validity_rows(results: list[ObjectResult]) -> list[dict[str, object]]:
    """Per (object, method): grasps returned over all views, valid on the GT, and the
    judge's reasons for the rest."""
    rows = []
    for r in results:
        for m in METHODS:
            views = r.methods[m].views
            returned = sum(v.result.n_returned for v in views)
            valid = sum(v.result.n_valid for v in views)
            why = Counter(str(x) for v in views for x in v.reason[~v.valid])
            rows.append(
                {
                    "object": r.name,
                    "method": m,
                    "returned": returned,
                    "valid_gt": valid,
                    "fraction": valid / returned if returned else float("nan"),
                    **{k: why.get(k, 0) for k in FAIL_REASONS},
                }
            )
    return rows


def reach(gripper: GripperSpec) -> float:
    """Farthest point of the closing region from the grasp origin [m]."""
    lo, hi = gripper.closing_region()
    return float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))))


def mtd_floor(r: ObjectResult, gripper: GripperSpec) -> float:
    """The least mTD [m] a method with a valid grasp from every view of ``r`` can have."""
    origins = np.stack([v.object_from_gripper[:3, 3] for v in r.views])
    _, dist, _ = trimesh.proximity.closest_point(r.gt, origins)
    return float(np.mean(np.maximum(np.asarray(dist) - reach(gripper), 0.0)))


def shared_view_rows(results: list[ObjectResult], gripper: GripperSpec) -> list[dict[str, object]]:
    """Per (object, baseline): both methods' mean TD over the views where both have a valid
    grasp, the baseline's own mTD and views_ok, and the object's mTD floor."""
    ours = METHODS[0]
    rows = []
    for r in results:
        floor = mtd_floor(r, gripper)
        mine = r.methods[ours].views
        for m in METHODS[1:]:
            theirs = r.methods[m].views
            both = [
                (a.result.translation, b.result.translation)
                for a, b in zip(mine, theirs, strict=True)
                if a.result.n_valid and b.result.n_valid
            ]
            td = np.array(both).reshape(-1, 2)
            rows.append(
                {
                    "object": r.name,
                    "baseline": m,
                    "shared_views": len(both),
                    "superq_TD": float(td[:, 0].mean()) if len(td) else float("nan"),
                    "baseline_TD": float(td[:, 1].mean()) if len(td) else float("nan"),
                    "baseline_mTD": r.methods[m].summary.mTD,
                    "baseline_views_ok": r.methods[m].summary.views_ok,
                    "superq_mTD": r.methods[ours].summary.mTD,
                    "mTD_floor": floor,
                }
            )
    return rows


def paired_mtd_best(rows: list[dict[str, object]]) -> list[str]:
    """Objects on which SuperQ-GRASP is nearest against every baseline, view by view.

    ``rows`` are ``shared_view_rows``. Against a baseline, SuperQ-GRASP wins an object when
    its mean TD over the views both have a valid grasp is at most the baseline's, or when the
    baseline has no valid grasp from any view and SuperQ-GRASP has one. Disjoint valid views
    (no shared view, both with some) count as a loss: there is nothing to compare.
    """

    def beats(r: dict[str, object]) -> bool:
        if int(str(r["shared_views"])):
            return float(str(r["superq_TD"])) <= float(str(r["baseline_TD"]))
        ours_ok = np.isfinite(float(str(r["superq_mTD"])))
        return ours_ok and int(str(r["baseline_views_ok"])) == 0

    objects = list(dict.fromkeys(str(r["object"]) for r in rows))
    return [o for o in objects if all(beats(r) for r in rows if r["object"] == o)]
