"""Nearest valid grasps to the robot's current gripper pose (paper §IV-C, last paragraph).

The paper orders the superquadrics by their distance to the gripper and takes SQs in that
order until valid grasps are found. We order by the distance to each SQ's *surface*
(``SuperquadricDistance``; the reference code used centre distances),
keep taking SQs until at least ``k`` valid grasps are in hand, and rank those by the pose
distance ``translation + rotation_weight * angle``, with the angle the minimum over a grasp
and its 180° roll twin (a parallel-jaw grasp rolled about its approach axis is the same grasp).

Everything expensive (the valid grasps grouped by SQ, their roll twins, the SQ surface
samples) is built once in :class:`NearestGraspIndex`; a query is two compiled passes
(``_query_kernel``): the nearest SQs in surface order until k valid grasps are in hand, and
the ranking of their grasps (ties by grasp order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._query_kernel import rank_rows
from .errors import InvalidInput
from .grasp_set import GraspSet
from .sq_distance import SuperquadricDistance
from .superquadric import Superquadric
from .transforms import ROLL_180_ABOUT_X, check_transform, invert_transform

FloatArray = NDArray[np.float64]

#: Metres of translation one radian of rotation is worth in the ranking: 0.1 m/rad makes a
#: 90° turn of the wrist cost as much as moving the hand 16 cm.
DEFAULT_ROTATION_WEIGHT_M_PER_RAD = 0.1


@dataclass(frozen=True)
class NearestGrasp:
    """One answer of a nearest-grasp query.

    object_from_grasp : (4, 4) float, metres; translation_distance [m] from the gripper
    origin to the grasp origin; rotation_distance [rad] (roll-twin minimum); score
    = translation_distance + rotation_weight * rotation_distance [m]; reason: why it was
    chosen (the SQ it came from, that SQ's surface distance and the rank).
    """

    object_from_grasp: FloatArray
    superquadric_index: int
    translation_distance: float
    rotation_distance: float
    score: float
    reason: str


@dataclass(frozen=True)
class NearestAnswer:
    """grasps: nearest first; superquadrics_tried: SQ indices in the order they were visited."""

    grasps: list[NearestGrasp]
    superquadrics_tried: list[int]


class NearestGraspIndex:
    """Answers nearest-valid-grasp queries on one validated grasp set.

    Parameters
    ----------
    grasp_set : GraspSet
        Candidates with validity; only the valid ones are indexed.
    sqs : list of Superquadric
        The SQs the set was sampled on (``grasp_set.superquadric_index`` indexes this list).
    """

    def __init__(self, grasp_set: GraspSet, sqs: list[Superquadric]) -> None:
        if len(grasp_set) and int(grasp_set.superquadric_index.max()) >= len(sqs):
            raise InvalidInput(
                f"grasp set refers to SQ {int(grasp_set.superquadric_index.max())} "
                f"but only {len(sqs)} superquadrics were given"
            )
        valid = np.flatnonzero(grasp_set.valid)
        poses = grasp_set.object_from_grasp[valid]
        owner = grasp_set.superquadric_index[valid]
        order = np.argsort(owner, kind="stable")  # group by SQ, keeping the sampling order
        self.poses = np.ascontiguousarray(poses[order])
        self.owner = owner[order]
        self.positions = np.ascontiguousarray(self.poses[:, :3, 3])
        self.rotations = np.ascontiguousarray(self.poses[:, :3, :3])
        # Row-flattened (n, 9) rotations and those of their roll twins (precomputed, so a query
        # ranks both without a matrix product per grasp): trace(A^T B) is a 9-term dot product.
        self._rot_flat = self.rotations.reshape(-1, 9)
        self._twin_flat = (self.rotations @ ROLL_180_ABOUT_X).reshape(-1, 9)
        counts = np.bincount(self.owner, minlength=len(sqs)).astype(np.int64)
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.has_valid = counts > 0
        # Only SQs with valid grasps are ever visited, so only they are indexed by distance;
        # ``_sq_ids`` maps the distance index's SQ numbers back to the caller's.
        self._sq_ids = np.flatnonzero(self.has_valid)
        self._counts = counts[self._sq_ids]  # valid grasps per indexed SQ
        self.distance = (
            SuperquadricDistance([sqs[i] for i in self._sq_ids]) if len(self._sq_ids) else None
        )

    @property
    def n_valid(self) -> int:
        return len(self.owner)

    def query(
        self, object_from_gripper: FloatArray, k: int = 5, rotation_weight: float | None = None
    ) -> NearestAnswer:
        """The k nearest valid grasps to a gripper pose.

        Parameters
        ----------
        object_from_gripper : (4, 4) float
            Current gripper pose in the object frame [m], in the grasp frame (``core.gripper``).
        k : int
            Number of grasps wanted (fewer come back when the object has fewer valid grasps).
        rotation_weight : float, optional
            Metres per radian in the ranking; default ``DEFAULT_ROTATION_WEIGHT_M_PER_RAD``.
        """
        pose = check_transform(object_from_gripper, name="object_from_gripper")
        if pose.shape != (4, 4):
            raise InvalidInput(f"object_from_gripper: expected one (4, 4) pose, got {pose.shape}")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise InvalidInput(f"k must be a positive integer, got {k!r}")
        w = DEFAULT_ROTATION_WEIGHT_M_PER_RAD if rotation_weight is None else float(rotation_weight)
        if not np.isfinite(w) or w < 0:
            raise InvalidInput(f"rotation_weight must be finite and >= 0, got {rotation_weight!r}")
        if self.distance is None or self.n_valid == 0:
            return NearestAnswer([], [])

        position = np.ascontiguousarray(pose[:3, 3])
        order, surface_m = self.distance.order(position, self._counts, k)
        tried = self._sq_ids[order]
        chosen, t_best, r_best, s_best = rank_rows(
            tried,
            self.start,
            self.positions,
            self._rot_flat,
            self._twin_flat,
            position,
            np.ascontiguousarray(pose[:3, :3]).reshape(9),
            w,
            k,
        )
        surface = dict(zip(tried.tolist(), surface_m.tolist(), strict=True))
        poses = self.poses[chosen]  # a copy: answers never alias the index
        owners = self.owner[chosen].tolist()
        t_best, r_best, s_best = t_best.tolist(), r_best.tolist(), s_best.tolist()
        out = [
            NearestGrasp(
                object_from_grasp=poses[rank],
                superquadric_index=sq,
                translation_distance=t_best[rank],
                rotation_distance=r_best[rank],
                score=s_best[rank],
                reason=(
                    f"rank {rank + 1}: valid grasp on SQ {sq}, "
                    f"{surface[sq]:.3f} m from the gripper to its surface"
                ),
            )
            for rank, sq in enumerate(owners)
        ]
        return NearestAnswer(out, tried.tolist())

    def query_in_world(
        self,
        world_from_gripper: FloatArray,
        world_from_object: FloatArray,
        k: int = 5,
        rotation_weight: float | None = None,
    ) -> NearestAnswer:
        """:meth:`query` for a gripper pose in the world and the object's pose there.

        The answers stay in the object frame (``object_from_grasp``); compose them with
        ``world_from_object`` to command the robot.
        """
        gripper = check_transform(world_from_gripper, name="world_from_gripper")
        obj = check_transform(world_from_object, name="world_from_object")
        return self.query(invert_transform(obj) @ gripper, k, rotation_weight)
