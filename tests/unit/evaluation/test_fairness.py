"""evaluation.fairness: grasps valid on the ground truth, mTD on shared views and its floor."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.grasp_validation import GraspValidator
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.pipeline import make_query_index, plan_grasps
from sqgrasp.core.superquadric import Superquadric
from sqgrasp.evaluation.fairness import (
    gt_validity_rows,
    mtd_floor,
    paired_mtd_best,
    reach,
    shared_view_rows,
)
from sqgrasp.evaluation.harness import METHODS, Fidelity, MethodResult, MethodView, ObjectResult
from sqgrasp.evaluation.metrics import ViewResult, summarise
from sqgrasp.evaluation.viewpoints import viewpoints

CUBE = 0.06


def _object(views, per_method: dict[str, list[MethodView]]) -> ObjectResult:
    methods = {
        m: MethodResult(m, mv, summarise([v.result for v in mv])) for m, mv in per_method.items()
    }
    gt = trimesh.creation.box(extents=(CUBE,) * 3)
    return ObjectResult("cube", "box", "procedural", "original", 12, 0.1, views, methods,
                        Fidelity(), {}, gt)  # fmt: skip


def _view(valid: list[bool], reasons: list[str], td: float) -> MethodView:
    ok = np.array(valid, bool)
    n_valid = int(ok.sum())
    result = ViewResult(len(ok), n_valid, 0 if n_valid else None, td if n_valid else np.nan)
    return MethodView(np.zeros((len(ok), 4, 4)), ok, np.array(reasons), result)


def test_reach_is_the_closing_regions_far_corner() -> None:
    length, t, o = SPOT.finger_length, SPOT.finger_thickness, SPOT.opening
    assert reach(SPOT) == pytest.approx(np.sqrt(length**2 + (t / 2) ** 2 + (o / 2) ** 2))


def test_no_valid_grasp_is_nearer_than_the_floor() -> None:
    # Every valid grasp on a small cube, from 8 views: each view's nearest valid grasp is at
    # least the gripper's distance to the surface minus the reach (the floor's premise).
    mesh = trimesh.creation.box(extents=(CUBE,) * 3)
    sq = Superquadric((0.1, 0.1), (CUBE / 2,) * 3, np.eye(4))
    gs = plan_grasps(mesh, None, [sq], SPOT, validator=GraspValidator(mesh, SPOT))
    assert gs.valid.sum() > 0
    index = make_query_index(gs, [sq])
    views = viewpoints(np.zeros(3), n_views=8, radius=0.5, seed=3)
    nearest = []
    for v in views:
        got = index.query(v.object_from_gripper, k=1, rotation_weight=0.0).grasps[0]
        nearest.append(got.translation_distance)
    r = _object(views, {m: [] for m in METHODS})
    floor = mtd_floor(r, SPOT)
    assert 0.0 < floor <= np.mean(nearest)
    _, dist, _ = trimesh.proximity.closest_point(
        mesh, [v.object_from_gripper[:3, 3] for v in views]
    )
    assert np.all(np.array(nearest) >= dist - reach(SPOT) - 1e-9)


def test_shared_views_and_validity_counts() -> None:
    views = viewpoints(np.zeros(3), n_views=4, radius=0.5, seed=0)
    ours = [_view([True, False], ["ok", "antipodal"], td) for td in (1.0, 1.2, 2.0, 2.2)]
    mesh_ = [_view([True], ["ok"], td) for td in (1.1, 1.1, 2.1, 2.1)]
    # The depth baseline has a grasp from the near views only: its mTD (1.05) is below ours
    # (1.6), yet on the views both have a grasp ours are nearer.
    depth = [_view([True], ["ok"], 1.05), _view([True], ["ok"], 1.25)]
    depth += [_view([False, False], ["collision", "width"], np.nan) for _ in range(2)]
    r = _object(views, dict(zip(METHODS, [ours, mesh_, depth], strict=True)))
    rows = {x["baseline"]: x for x in shared_view_rows([r], SPOT)}
    d = rows[METHODS[2]]
    assert d["shared_views"] == 2 and d["baseline_views_ok"] == 2
    assert d["superq_TD"] == pytest.approx(1.1) and d["baseline_TD"] == pytest.approx(1.15)
    assert d["baseline_mTD"] == pytest.approx(1.15) and d["superq_mTD"] == pytest.approx(1.6)
    assert rows[METHODS[1]]["shared_views"] == 4
    gt = {x["method"]: x for x in gt_validity_rows([r])}
    assert (gt[METHODS[0]]["returned"], gt[METHODS[0]]["valid_gt"]) == (8, 4)
    assert gt[METHODS[0]]["antipodal"] == 4 and gt[METHODS[0]]["fraction"] == 0.5
    assert (gt[METHODS[2]]["collision"], gt[METHODS[2]]["width"]) == (2, 2)


def _paired(ours_td, mesh_td, depth_td) -> list[str]:
    """paired_mtd_best of one object whose methods have these per-view TDs (nan: no grasp)."""
    views = viewpoints(np.zeros(3), n_views=len(ours_td), radius=0.5, seed=0)
    per = {
        m: [
            _view([bool(np.isfinite(t))], ["ok" if np.isfinite(t) else "collision"], t) for t in tds
        ]
        for m, tds in zip(METHODS, (ours_td, mesh_td, depth_td), strict=True)
    }
    return paired_mtd_best(shared_view_rows([_object(views, per)], SPOT))


def test_paired_mtd_best_compares_view_by_view() -> None:
    nan = np.nan
    # Depth's own mTD (1.0) beats ours (1.5), but on its one view ours is nearer: ours wins.
    assert _paired([0.9, 2.1], [1.0, 2.2], [1.0, nan]) == ["cube"]
    # Nearer than depth, farther than mesh on the shared views: not best.
    assert _paired([0.9, 2.1], [0.8, 2.1], [1.0, nan]) == []
    # A baseline with no grasp from any view is beaten by one that has a grasp.
    assert _paired([0.9, 2.1], [1.0, 2.2], [nan, nan]) == ["cube"]
    # Disjoint views (nothing to compare) and ours without a grasp are not wins.
    assert _paired([0.9, nan], [1.0, 2.2], [nan, 0.5]) == []
    assert _paired([nan, nan], [nan, nan], [nan, nan]) == []
