"""Nearest valid grasps to the robot's current gripper pose (paper §IV-C, last paragraph).

The paper orders the superquadrics by their distance to the gripper and takes SQs in that
order until valid grasps are found, then picks among those. Here the answer is exactly the
``k`` valid grasps of least *score* over every SQ,

    score = translation + rotation_weight * angle        [m]

so a level grasp a few centimetres further on the next SQ beats one on the nearest SQ that
needs a large wrist turn. The translation [m] is from the gripper origin to the grasp origin;
the angle [rad] depends on the ranking:

- ``"pose"`` (default): the geodesic angle between the two orientations
  (``rotation_distance``);
- ``"arm"``: the turn of the Spot wrist (``wrist_rotation``), the tilt of the approach axis
  plus the roll about it: the arm turns the hand by pitching its approach axis (wrist pitch,
  with the elbow and shoulder) and rolling about it (the wrist's last joint), and this sum
  of the two is what those joints travel, at least the geodesic angle (equal for a pure tilt
  or a pure roll).

Both angles are the minimum over a grasp and its 180° roll twin (a parallel-jaw grasp rolled
about its approach axis is the same grasp). ``rotation_weight`` defaults to
``core.ranking.DEFAULT_ROTATION_WEIGHT_M_PER_RAD``, chosen on the evaluation (README,
"Ranking").

Everything expensive (the valid grasps grouped by SQ, the box of each SQ's grasp positions)
is built once in :class:`NearestGraspIndex`; a query is one compiled pass
(``_query_kernel.rank_nearest``) that scores the SQs' grasps in the order of their boxes'
distance and stops once no further SQ can beat the k-th best score.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._query_kernel import ARM_MOTION, POSE_DISTANCE, rank_nearest
from .errors import InvalidInput
from .grasp_set import GraspSet
from .ranking import DEFAULT_RANKING, DEFAULT_ROTATION_WEIGHT_M_PER_RAD, check_ranking
from .superquadric import Superquadric
from .transforms import check_transform

FloatArray = NDArray[np.float64]

# np.degrees' factor (x * (180 / pi)), for the degrees in an answer's reason.
_DEG_PER_RAD = 180.0 / np.pi

#: The score's angle per ranking name (``core.ranking``).
_MODES: dict[str, int] = {"pose": POSE_DISTANCE, "arm": ARM_MOTION}


@dataclass(frozen=True)
class NearestGrasp:
    """One answer of a nearest-grasp query.

    object_from_grasp : (4, 4) float, metres; translation_distance [m] from the gripper
    origin to the grasp origin; rotation_distance [rad], the geodesic angle (roll-twin
    minimum); wrist_rotation [rad], the Spot wrist's turn (approach tilt + roll, roll-twin
    minimum); score = translation_distance + rotation_weight * (rotation_distance, or
    wrist_rotation for the "arm" ranking) [m]; reason: why it was chosen.
    """

    object_from_grasp: FloatArray
    superquadric_index: int
    translation_distance: float
    rotation_distance: float
    score: float
    reason: str
    wrist_rotation: float = 0.0


@dataclass(frozen=True)
class NearestAnswer:
    """grasps: nearest first; superquadrics_tried: SQ indices in the order they were scored;
    rotation_weight [m/rad] and ranking: what the scores used."""

    grasps: list[NearestGrasp]
    superquadrics_tried: list[int]
    rotation_weight: float = DEFAULT_ROTATION_WEIGHT_M_PER_RAD
    ranking: str = DEFAULT_RANKING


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
        self._owner_list: list[int] = self.owner.tolist()  # the answers' SQ indices, as ints
        self.positions = np.ascontiguousarray(self.poses[:, :3, 3])
        self.rotations = np.ascontiguousarray(self.poses[:, :3, :3])
        # Row-flattened (n, 9) rotations: trace(A^T B) is a 9-term dot product, and the roll
        # twin's terms are sign flips of the same ones (``_query_kernel._relative``).
        self._rot_flat = self.rotations.reshape(-1, 9)
        counts = np.bincount(self.owner, minlength=len(sqs)).astype(np.int64)
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.has_valid = counts > 0
        # The box of each SQ's grasp positions: its distance is the query's lower bound of
        # the translation to any of them (empty SQs get an empty box at 0, never visited).
        self._lo = np.zeros((len(sqs), 3))
        self._hi = np.zeros((len(sqs), 3))
        for i in np.flatnonzero(self.has_valid):
            p = self.positions[self.start[i] : self.start[i + 1]]
            self._lo[i], self._hi[i] = p.min(axis=0), p.max(axis=0)

    @property
    def n_valid(self) -> int:
        return len(self.owner)

    def query(
        self,
        object_from_gripper: FloatArray,
        k: int = 5,
        rotation_weight: float | None = None,
        ranking: str | None = None,
        *,
        pose_checked: bool = False,
    ) -> NearestAnswer:
        """The k valid grasps of least score for a gripper pose (see the module docstring).

        Parameters
        ----------
        object_from_gripper : (4, 4) float
            Current gripper pose in the object frame [m], in the grasp frame (``core.gripper``).
        k : int
            Number of grasps wanted (fewer come back when the object has fewer valid grasps).
        rotation_weight : float, optional
            Metres per radian in the score; default ``DEFAULT_ROTATION_WEIGHT_M_PER_RAD``.
        ranking : str, optional
            "pose" (default: the geodesic angle) or "arm" (the Spot wrist's turn).
        pose_checked : bool
            The caller already checked ``object_from_gripper`` as one rigid (4, 4) float64
            transform (the engine does, for every query): the check is not repeated (it cost
            a third of a query on an index in memory).
        """
        if pose_checked:
            pose = object_from_gripper
        else:
            pose = check_transform(object_from_gripper, name="object_from_gripper")
            if pose.shape != (4, 4):
                raise InvalidInput(
                    f"object_from_gripper: expected one (4, 4) pose, got {pose.shape}"
                )
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise InvalidInput(f"k must be a positive integer, got {k!r}")
        w, name = check_ranking(rotation_weight, ranking)
        if self.n_valid == 0:
            return NearestAnswer([], [], w, name)

        chosen, t_best, r_best, u_best, s_best, tried = rank_nearest(
            self._lo,
            self._hi,
            self.start,
            self.positions,
            self._rot_flat,
            np.ascontiguousarray(pose[:3, 3]),
            np.ascontiguousarray(pose[:3, :3]).reshape(9),
            w,
            int(k),
            _MODES[name],
        )
        poses = self.poses[chosen]  # a copy: answers never alias the index
        # Plain floats (and degrees) once for all answers, then one loop over Python lists:
        # per-grasp numpy scalars, or numpy calls on these k-element arrays, would cost more
        # than the ranking itself (the reason's degrees are x * 180 / pi, as np.degrees).
        owner = self._owner_list
        out = []
        for rank, (row, t, r, u, s) in enumerate(
            zip(
                chosen.tolist(),
                t_best.tolist(),
                r_best.tolist(),
                u_best.tolist(),
                s_best.tolist(),
                strict=True,
            )
        ):
            sq = owner[row]
            out.append(
                NearestGrasp(
                    object_from_grasp=poses[rank],
                    superquadric_index=sq,
                    translation_distance=t,
                    rotation_distance=r,
                    score=s,
                    reason=(
                        f"rank {rank + 1}: valid grasp on SQ {sq}, {t:.3f} m and "
                        f"{r * _DEG_PER_RAD:.1f} deg from the gripper (wrist turn "
                        f"{u * _DEG_PER_RAD:.1f} deg)"
                    ),
                    wrist_rotation=u,
                )
            )
        return NearestAnswer(out, tried.tolist(), w, name)
