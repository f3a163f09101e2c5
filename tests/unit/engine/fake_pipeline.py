"""A small, deterministic stand-in for ``sqgrasp.core.pipeline`` with call counters.

It has the pipeline's API and real data types (SDFGrid, Superquadric, GraspSet) but
trivial geometry (the mesh's bounding box), so Engine tests check caching, keys, jobs and
errors in milliseconds; the real pipeline is exercised by the integration tests.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from sqgrasp.core.coverage import coverage
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_query import NearestAnswer, NearestGrasp
from sqgrasp.core.grasp_set import GraspSet
from sqgrasp.core.sdf_grid import SDFGrid
from sqgrasp.core.superquadric import Superquadric, superquadrics_inside


@dataclass(frozen=True)
class MPParams:
    iterations: int = 3


@dataclass(frozen=True)
class RefineParams:
    rounds: int = 1


@dataclass(frozen=True)
class ThinParams:
    enabled: bool = True


@dataclass(frozen=True)
class DecomposeParams:
    resolution: int = 100
    mp: MPParams = field(default_factory=MPParams)
    refine: RefineParams = field(default_factory=RefineParams)
    thin: ThinParams = field(default_factory=ThinParams)

    def __post_init__(self) -> None:
        if not 8 <= self.resolution <= 512:
            raise InvalidInput(
                f"resolution must be an integer in [8, 512], got {self.resolution!r}"
            )


@dataclass(frozen=True)
class PlanParams:
    per_sq: int = 4


class Index:
    """Nearest valid grasps by translation only; every SQ counts as tried (the real index's
    answer type, so the Engine reads the same fields it reads from the real one)."""

    def __init__(self, gs: GraspSet, n_sqs: int) -> None:
        self.gs = gs
        self.n_sqs = n_sqs

    def query(self, object_from_gripper, k, rotation_weight=None, ranking=None, pose_checked=False):
        ok = np.flatnonzero(self.gs.valid)
        d = np.linalg.norm(
            self.gs.object_from_grasp[ok, :3, 3] - object_from_gripper[:3, 3], axis=1
        )
        order = np.argsort(d, kind="stable")[:k]
        grasps = [
            NearestGrasp(
                self.gs.object_from_grasp[ok[j]],
                int(self.gs.superquadric_index[ok[j]]),
                float(d[j]),
                0.0,
                float(d[j]),
                "ok",
            )
            for j in order
        ]
        return NearestAnswer(grasps, list(range(self.n_sqs)))


class FakePipeline:
    ALGORITHM_VERSIONS = {"sdf": "1", "mp": "1", "grasps": "1"}
    DecomposeParams = DecomposeParams
    PlanParams = PlanParams

    def __init__(self) -> None:
        self.calls: Counter[str] = Counter()

    def build_sdf(self, mesh, params):
        self.calls["build_sdf"] += 1
        lo, hi = mesh.bounds
        n = params.resolution
        spacing = float((hi - lo).max() * 1.2 / (n - 1))
        origin = (lo + hi) / 2 - spacing * (n - 1) / 2
        sdf = SDFGrid(values=np.zeros((n, n, n)), origin=origin, spacing=spacing, truncation=0.1)
        p = sdf.points()
        c, h = (lo + hi) / 2, (hi - lo) / 2
        q = np.abs(p - c) - h
        d = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
        return SDFGrid(
            values=np.clip(d, -0.1, 0.1).reshape(n, n, n),
            origin=origin,
            spacing=spacing,
            truncation=0.1,
        )

    def decompose_sdf(self, sdf, params, progress=None, mesh=None):
        self.calls["decompose_sdf"] += 1
        for i in range(params.mp.iterations):
            if progress:
                progress((i + 1) / params.mp.iterations, f"iteration {i + 1}")
        inside = sdf.points()[sdf.values.ravel() < 0]
        lo, hi = inside.min(axis=0), inside.max(axis=0)
        t = np.eye(4)
        t[:3, 3] = (lo + hi) / 2
        return [Superquadric((0.1, 0.1), tuple((hi - lo) / 2 + sdf.spacing / 2), t)]

    def decompose_coverage(self, sqs, mesh, sdf):
        return coverage(sqs, mesh, sdf, samples=2000)  # the real measure, few samples

    def volume_iou(self, sqs, sdf):
        occ = sdf.values.ravel() < 0
        sq = superquadrics_inside(sqs, sdf.points())
        return float(np.count_nonzero(occ & sq) / max(1, np.count_nonzero(occ | sq)))

    def plan_grasps(self, mesh, sdf, sqs, gripper, params, progress=None):
        self.calls["plan_grasps"] += 1
        poses, idx = [], []
        for i, sq in enumerate(sqs):
            for j in range(params.per_sq):
                t = np.eye(4)
                t[:3, 3] = sq.position + [0.1 * j, 0.0, 0.0]
                poses.append(t)
                idx.append(i)
        valid = np.arange(len(poses)) % 2 == 0
        if progress:
            progress(1.0, "planned")
        return GraspSet(
            np.array(poses), np.array(idx), valid, np.where(valid, "ok", "collision"), gripper.name
        )

    def make_query_index(self, grasp_set, sqs):
        self.calls["make_query_index"] += 1
        return Index(grasp_set, len(sqs))
