"""Nearest valid grasps to the robot's current gripper pose (paper §IV-C, last paragraph).

The paper orders the superquadrics by their distance to the gripper and takes SQs in that
order until valid grasps are found. We order by the distance to each SQ's *surface*
(``SuperquadricDistance``; the reference used centre distances, reference-notes §9.1 item 8),
keep taking SQs until at least ``k`` valid grasps are in hand, and rank those by the pose
distance ``translation + rotation_weight * angle``, with the angle the minimum over a grasp
and its 180° roll twin (a parallel-jaw grasp rolled about its approach axis is the same grasp).

Everything expensive (per-SQ arrays of valid grasps, the SQ surface samples and their
KD-trees) is built once in :class:`NearestGraspIndex`; a query is a best-first walk over a
few SQs and one vectorised ranking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInput
from .grasp_set import GraspSet
from .sq_distance import SuperquadricDistance
from .superquadric import Superquadric
from .transforms import ROLL_180_ABOUT_X, check_transform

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
        # Rotations of the roll twins, so a query ranks both without a matrix product per grasp.
        self.twin_rotations = np.ascontiguousarray(self.rotations @ ROLL_180_ABOUT_X)
        counts = np.bincount(self.owner, minlength=len(sqs)) if len(self.owner) else np.zeros(len(sqs), int)
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.has_valid = counts > 0
        self.n_superquadrics = len(sqs)
        self.distance = SuperquadricDistance(sqs) if sqs else None

    @property
    def n_valid(self) -> int:
        return len(self.owner)

    def query(self, object_from_gripper: FloatArray, k: int = 5,
              rotation_weight: float | None = None) -> NearestAnswer:
        """The k nearest valid grasps to a gripper pose.

        Parameters
        ----------
        object_from_gripper : (4, 4) float
            Current gripper pose in the object frame [m], grasp frame convention of DESIGN.md.
        k : int
            Number of grasps wanted (fewer come back when the object has fewer valid grasps).
        rotation_weight : float, optional
            Metres per radian in the ranking; default ``DEFAULT_ROTATION_WEIGHT_M_PER_RAD``.
        """
        pose = check_transform(object_from_gripper, name="object_from_gripper")
        if isinstance(k, bool) or int(k) != k or k < 1:
            raise InvalidInput(f"k must be a positive integer, got {k!r}")
        w = DEFAULT_ROTATION_WEIGHT_M_PER_RAD if rotation_weight is None else float(rotation_weight)
        if not np.isfinite(w) or w < 0:
            raise InvalidInput(f"rotation_weight must be finite and >= 0, got {rotation_weight!r}")
        if self.distance is None or self.n_valid == 0:
            return NearestAnswer([], [])

        position = pose[:3, 3]
        tried: list[int] = []
        surface: dict[int, float] = {}
        taken = 0
        for sq, d in self.distance.nearest_first(position, self.has_valid):
            tried.append(sq)
            surface[sq] = d
            taken += int(self.start[sq + 1] - self.start[sq])
            if taken >= k:
                break
        rows = np.concatenate([np.arange(self.start[i], self.start[i + 1]) for i in tried])

        translation = np.linalg.norm(self.positions[rows] - position, axis=1)
        rotation = _angle_to(pose[:3, :3], self.rotations[rows], self.twin_rotations[rows])
        score = translation + w * rotation
        best = np.lexsort((rows, score))[:k]  # ties broken by grasp order: deterministic
        out = []
        for rank, j in enumerate(best):
            row, sq = int(rows[j]), int(self.owner[rows[j]])
            out.append(NearestGrasp(
                object_from_grasp=self.poses[row].copy(),
                superquadric_index=sq,
                translation_distance=float(translation[j]),
                rotation_distance=float(rotation[j]),
                score=float(score[j]),
                reason=(f"rank {rank + 1}: valid grasp on SQ {sq}, "
                        f"{surface[sq]:.3f} m from the gripper to its surface"),
            ))
        return NearestAnswer(out, tried)


def _angle_to(rotation: FloatArray, rotations: FloatArray, twins: FloatArray) -> FloatArray:
    """Geodesic angle [rad] from one (3, 3) rotation to each of (n, 3, 3), twin minimum.

    trace(A^T B) = sum(A * B), so the angle needs no matrix product per grasp.
    """
    cos_a = (np.einsum("ij,nij->n", rotation, rotations) - 1.0) * 0.5
    cos_b = (np.einsum("ij,nij->n", rotation, twins) - 1.0) * 0.5
    return np.arccos(np.clip(np.maximum(cos_a, cos_b), -1.0, 1.0))
