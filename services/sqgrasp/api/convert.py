"""Proto messages <-> engine records and numpy poses, in one place.

Poses on the wire are ``Pose {position, orientation {w, x, y, z}}``; in Python they are (4, 4)
``a_from_b`` matrices, converted by :mod:`sqgrasp.wire_pose` (:func:`matrix_from_pose`,
:func:`fill_pose`, re-exported here) with the core's checks and single-pose arithmetic.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from google.protobuf import json_format
from google.protobuf.message import Message
from numpy.typing import NDArray
from typing_extensions import TypeIs

from superq.v1 import common_pb2, decomposer_pb2, grasp_planner_pb2

from ..core.constants import DEFAULT_RESOLUTION, MAX_K, MAX_RESOLUTION, MIN_RESOLUTION
from ..core.errors import InvalidInput
from ..core.gripper import (
    MAX_DIMENSION_M,
    MIN_DIMENSION_M,
    SPOT,
    GripperSpec,
    gripper_from_name,
)
from ..core.transforms import invert_transform, quat_wxyz_from_matrix
from ..wire_pose import fill_pose as fill_pose  # re-exported: the wire poses
from ..wire_pose import matrix_from_pose as matrix_from_pose
from . import proto_json

if TYPE_CHECKING:
    from google.protobuf.internal.containers import RepeatedCompositeFieldContainer

    from ..core.grasp_query import NearestGraspIndex
    from ..core.grasp_set import GraspSet
    from ..core.superquadric import Superquadric
    from ..jobs.records import JobRecord
    from ..records import (
        GraspPlanRecord,
        LocateInput,
        LocateRecord,
        MeshRecord,
        NearestResult,
        SQSetRecord,
    )
    from ..store.base import ArtifactRef
    from .engine_port import EngineAPI

FloatArray = NDArray[np.float64]
M = TypeVar("M", bound=Message)  # a protobuf message class

DEFAULT_K = 5

_JOB_STATES = {
    "queued": common_pb2.Job.QUEUED,
    "running": common_pb2.Job.RUNNING,
    "succeeded": common_pb2.Job.SUCCEEDED,
    "failed": common_pb2.Job.FAILED,
}
GRIPPER_DIMENSIONS = (
    "opening",
    "finger_length",
    "finger_thickness",
    "finger_width",
    "palm_depth",
    "palm_thickness",
    "wrist_length",
    "wrist_radius",
)


# --- proto3 JSON -----------------------------------------------------------------------------
def to_json(msg: Message) -> dict[str, Any]:
    """The proto3 JSON mapping of a message (camelCase; zero values printed, so every
    field a client reads is there). Types :mod:`sqgrasp.api.proto_json` can print (the
    nearest answers among them) are printed by it, the same dict faster; others by
    ``json_format``."""
    plan = proto_json.plan_for(msg.DESCRIPTOR)
    if plan is not None:
        return plan.print(msg)
    data: dict[str, Any] = json_format.MessageToDict(msg, always_print_fields_with_no_presence=True)
    return data


def from_json(data: Mapping[str, Any], msg: M, *, what: str) -> M:
    """Parse proto3 JSON (camelCase or snake_case names) into ``msg``; unknown fields fail.

    Raises
    ------
    InvalidInput
        naming the offending field, as json_format reports it.
    """
    try:
        json_format.ParseDict(data, msg, ignore_unknown_fields=False)  # fills msg, returns it
    except json_format.ParseError as err:
        raise InvalidInput(f"{what}: {err}") from None
    return msg


# --- gripper --------------------------------------------------------------------------------
def gripper_from_proto(msg: common_pb2.GripperSpec) -> GripperSpec:
    """A wire ``GripperSpec`` -> core ``GripperSpec``: the preset (``spot`` when empty) with
    every non-zero dimension overriding it. Cached: a stream repeats the same spec."""
    return _gripper_from_bytes(msg.SerializeToString(deterministic=True))


@functools.lru_cache(maxsize=256)
def _gripper_from_bytes(data: bytes) -> GripperSpec:
    msg = common_pb2.GripperSpec.FromString(data)
    base = gripper_from_name(msg.preset) if msg.preset else SPOT
    overrides = {k: getattr(msg, k) for k in GRIPPER_DIMENSIONS if getattr(msg, k) != 0.0}
    for k, v in overrides.items():
        if not (math.isfinite(v) and MIN_DIMENSION_M <= v <= MAX_DIMENSION_M):
            raise InvalidInput(
                f"gripper.{k} must be 0 (the preset's) or in [{MIN_DIMENSION_M}, "
                f"{MAX_DIMENSION_M}] m, got {v!r}"
            )
    overrides = {k: v for k, v in overrides.items() if v != getattr(base, k)}
    if not overrides:
        return base
    fields = base.to_dict()
    fields.update(overrides)
    # A modified preset is a different gripper: its name must not alias the preset's.
    fields["name"] = f"{base.name}-custom"
    return GripperSpec(**fields)


def gripper_to_proto(g: GripperSpec) -> common_pb2.GripperSpec:
    msg = common_pb2.GripperSpec(preset=g.name)
    for k in GRIPPER_DIMENSIONS:
        setattr(msg, k, float(getattr(g, k)))
    return msg


# --- request fields -------------------------------------------------------------------------
def k_from_request(k: int) -> int:
    if k == 0:
        return DEFAULT_K
    if k > MAX_K:
        raise InvalidInput(f"k must be in [1, {MAX_K}] (0 means {DEFAULT_K}), got {k}")
    return int(k)


def rotation_weight_from_request(w: float) -> float | None:
    if w == 0.0:
        return None
    if not math.isfinite(w) or w < 0.0:
        raise InvalidInput(
            f"rotation_weight must be a positive number of metres per radian, got {w!r}"
        )
    return float(w)


#: superq.v1.Ranking values -> core.ranking names (unspecified: the default).
_RANKING_NAMES: dict[int, str | None] = {
    grasp_planner_pb2.RANKING_UNSPECIFIED: None,
    grasp_planner_pb2.RANKING_POSE_DISTANCE: "pose",
    grasp_planner_pb2.RANKING_ARM_MOTION: "arm",
}
_RANKING_VALUES = {
    "pose": grasp_planner_pb2.RANKING_POSE_DISTANCE,
    "arm": grasp_planner_pb2.RANKING_ARM_MOTION,
}


def ranking_from_request(value: int) -> str | None:
    """A Ranking enum value -> "pose", "arm" or None (the default)."""
    if value not in _RANKING_NAMES:
        raise InvalidInput(
            f"ranking must be one of {sorted(grasp_planner_pb2.Ranking.keys())}, got {value!r}"
        )
    return _RANKING_NAMES[value]


def resolution_from_request(params: decomposer_pb2.DecomposeParameters) -> int:
    """The SDF resolution asked for: 0 means the default; else within the core's bounds."""
    r = int(params.resolution)
    if r == 0:
        return DEFAULT_RESOLUTION
    if not MIN_RESOLUTION <= r <= MAX_RESOLUTION:
        raise InvalidInput(
            f"resolution must be 0 (the default, {DEFAULT_RESOLUTION}) or in "
            f"[{MIN_RESOLUTION}, {MAX_RESOLUTION}], got {r}"
        )
    return r


def client_of_peer(peer: str) -> str:
    """The client's address without its port, from a gRPC peer (``ipv4:1.2.3.4:5678``,
    ``ipv6:[::1]:5678``) or an HTTP client host: what the heavy-job limit counts by."""
    host = peer.split(":", 1)[1] if peer.startswith(("ipv4:", "ipv6:")) else peer
    if host.startswith("["):
        return host[1 : host.find("]")]
    return host.rsplit(":", 1)[0] if peer.startswith("ipv4:") else host


def require_id(value: str, name: str) -> str:
    if not value:
        raise InvalidInput(f"{name}: required")
    return value


# --- records -> messages --------------------------------------------------------------------
def artifact_to_proto(
    ref: ArtifactRef, msg: common_pb2.ArtifactRef | None = None
) -> common_pb2.ArtifactRef:
    out = msg if msg is not None else common_pb2.ArtifactRef()
    out.id = ref.id
    out.kind = ref.kind
    out.size_bytes = int(ref.size_bytes)
    return out


def mesh_to_proto(rec: MeshRecord) -> decomposer_pb2.UploadMeshResponse:
    """MeshRecord(mesh_id, stats: dict, artifact) -> UploadMeshResponse."""
    msg = decomposer_pb2.UploadMeshResponse(mesh_id=rec.mesh_id)
    s = rec.stats
    st = msg.stats
    st.vertices = int(s["vertices"])
    st.faces = int(s["faces"])
    st.bounds_min.x, st.bounds_min.y, st.bounds_min.z = (float(v) for v in s["bounds_min"])
    st.bounds_max.x, st.bounds_max.y, st.bounds_max.z = (float(v) for v in s["bounds_max"])
    st.watertight = bool(s["watertight"])
    st.components = int(s["components"])
    artifact_to_proto(rec.artifact, msg.artifact)
    return msg


def superquadric_to_proto(
    sq: Superquadric, msg: common_pb2.Superquadric
) -> common_pb2.Superquadric:
    msg.epsilon1, msg.epsilon2 = (float(v) for v in sq.epsilon)
    msg.scale.x, msg.scale.y, msg.scale.z = (float(v) for v in sq.scale)
    fill_pose(msg.pose, sq.object_from_sq)
    return msg


def sqset_to_proto(
    rec: SQSetRecord, msg: decomposer_pb2.SuperquadricSet | None = None
) -> decomposer_pb2.SuperquadricSet:
    """SQSetRecord(mesh_id, superquadrics, seconds, iou, artifact) -> SuperquadricSet."""
    out = msg if msg is not None else decomposer_pb2.SuperquadricSet()
    out.mesh_id = rec.mesh_id
    for sq in rec.superquadrics:
        superquadric_to_proto(sq, out.superquadrics.add())
    out.seconds = float(rec.seconds)
    out.iou = float(rec.iou)
    if rec.artifact is not None:
        artifact_to_proto(rec.artifact, out.artifact)
    cov = getattr(rec, "coverage", None)
    if cov:
        out.coverage.surface = float(cov["surface"])
        out.coverage.volume = float(cov["volume"])
        out.coverage.tolerance_m = float(cov["tolerance_m"])
        for part in cov["uncovered_parts"]:
            p = out.coverage.uncovered_parts.add()
            p.lower.x, p.lower.y, p.lower.z = (float(v) for v in part["lower"])
            p.upper.x, p.upper.y, p.upper.z = (float(v) for v in part["upper"])
            p.area_fraction = float(part["area_fraction"])
    return out


def job_to_proto(rec: JobRecord, msg: common_pb2.Job | None = None) -> common_pb2.Job:
    """JobRecord(id, kind, state, progress, message, result) -> Job."""
    out = msg if msg is not None else common_pb2.Job()
    out.id = rec.id
    out.kind = rec.kind
    out.state = _JOB_STATES.get(rec.state, common_pb2.Job.STATE_UNSPECIFIED)
    out.progress = float(rec.progress)
    out.message = rec.message or ""
    if rec.result is not None:
        artifact_to_proto(rec.result, out.result)
    return out


def is_job(rec: object) -> TypeIs[JobRecord]:
    """True for a JobRecord (what the engine returns when work went to the queue)."""
    return hasattr(rec, "state") and hasattr(rec, "progress")


def decompose_to_proto(rec: SQSetRecord | JobRecord) -> decomposer_pb2.DecomposeResponse:
    msg = decomposer_pb2.DecomposeResponse()
    if is_job(rec):
        job_to_proto(rec, msg.job)
    else:
        sqset_to_proto(rec, msg.superquadrics)
    return msg


def _candidates_to_proto(
    grasp_set: GraspSet, out: RepeatedCompositeFieldContainer[common_pb2.Grasp]
) -> None:
    """Every candidate of a GraspSet (n of them), vectorised quaternion conversion."""
    t = np.asarray(grasp_set.object_from_grasp, dtype=np.float64)
    if len(t) == 0:
        return
    quats = quat_wxyz_from_matrix(t[:, :3, :3])
    add = out.add
    for i in range(len(t)):
        g = add()
        p = g.pose.position
        p.x, p.y, p.z = (float(v) for v in t[i, :3, 3])
        o = g.pose.orientation
        o.w, o.x, o.y, o.z = (float(v) for v in quats[i])
        g.superquadric_index = int(grasp_set.superquadric_index[i])
        g.valid = bool(grasp_set.valid[i])
        g.reason = str(grasp_set.reason[i])


def plan_to_proto(
    rec: GraspPlanRecord | JobRecord, *, include_candidates: bool = False
) -> grasp_planner_pb2.PlanGraspsResponse:
    """GraspPlanRecord or JobRecord -> PlanGraspsResponse (summary, or job)."""
    msg = grasp_planner_pb2.PlanGraspsResponse()
    if is_job(rec):
        job_to_proto(rec, msg.job)
        return msg
    s = msg.summary
    s.object_id = rec.object_id
    s.grasp_set_id = rec.grasp_set_id
    s.candidates = int(rec.candidates)
    s.valid = int(rec.valid)
    for reason, count in rec.rejected.items():
        s.rejected[str(reason)] = int(count)
    s.superquadrics = int(rec.superquadrics)
    s.seconds = float(rec.seconds)
    if rec.artifact is not None:
        artifact_to_proto(rec.artifact, s.artifact)
    if include_candidates:
        _candidates_to_proto(rec.grasp_set, msg.candidates)
    return msg


# Object-frame answers repeat the same few hundred validated grasps: their wire pose is
# memoised by the pose's bytes, as a Pose message copied into each answer (one C call, not
# seven field writes). Bounded; cleared when full. Never mutated once stored.
_WIRE_POSES: dict[bytes, common_pb2.Pose] = {}
_WIRE_POSES_MAX = 100_000


def _cached_wire_pose(a_from_b: FloatArray) -> common_pb2.Pose:
    """The Pose of a (4, 4) transform, as :func:`fill_pose` writes it (shared: copy it)."""
    key = a_from_b.tobytes()
    hit = _WIRE_POSES.get(key)
    if hit is None:
        hit = common_pb2.Pose()
        fill_pose(hit, a_from_b)
        if len(_WIRE_POSES) >= _WIRE_POSES_MAX:
            _WIRE_POSES.clear()
        _WIRE_POSES[key] = hit
    return hit


def fill_nearest(
    msg: grasp_planner_pb2.NearestGraspsResponse,
    result: NearestResult,
    world_from_object: FloatArray | None,
) -> grasp_planner_pb2.NearestGraspsResponse:
    """Write a NearestResult into a response: poses are world_from_grasp when
    ``world_from_object`` is given, else object_from_grasp."""
    add = msg.grasps.add
    for ng in result.grasps:
        # Field by field: about a fifth cheaper than add(**fields), which parses keywords.
        g = add()
        if world_from_object is None:
            g.pose.CopyFrom(_cached_wire_pose(ng.object_from_grasp))
        else:
            fill_pose(g.pose, world_from_object @ ng.object_from_grasp)
        g.superquadric_index = int(ng.superquadric_index)
        g.translation_distance = float(ng.translation_distance)
        g.rotation_distance = float(ng.rotation_distance)
        g.valid = True  # the index only holds validated grasps
        g.reason = str(ng.reason)
        g.score = float(ng.score)
        g.wrist_rotation = float(ng.wrist_rotation)
    msg.superquadrics_tried.extend(int(i) for i in result.superquadrics_tried)
    msg.rotation_weight = float(result.rotation_weight)
    msg.ranking = _RANKING_VALUES[result.ranking]
    return msg


class NearestQuery:
    """A NearestGraspsRequest checked and converted for ``Engine.nearest_grasps``.

    Attributes
    ----------
    object_id : str
    object_from_gripper : (4, 4) float
    world_from_object : (4, 4) float or None (request poses are in the object frame)
    k : int
    gripper : GripperSpec
    rotation_weight : float or None (the engine's default)
    ranking : str or None ("pose", "arm"; None: the engine's default)
    """

    __slots__ = (
        "object_id",
        "object_from_gripper",
        "world_from_object",
        "k",
        "gripper",
        "rotation_weight",
        "ranking",
    )

    def __init__(
        self, req: grasp_planner_pb2.NearestGraspsRequest, object_id: str | None = None
    ) -> None:
        self.object_id = require_id(
            object_id if object_id is not None else req.object_id, "object_id"
        )
        if not req.HasField("gripper_pose"):
            raise InvalidInput("gripper_pose: required")
        gripper_pose = matrix_from_pose(req.gripper_pose, name="gripper_pose")
        if req.HasField("world_from_object"):
            self.world_from_object: FloatArray | None = matrix_from_pose(
                req.world_from_object, name="world_from_object"
            )
            # gripper_pose is world_from_gripper: object_from_gripper = object_from_world @ it.
            self.object_from_gripper = invert_transform(self.world_from_object) @ gripper_pose
        else:
            self.world_from_object = None
            self.object_from_gripper = gripper_pose
        self.k = k_from_request(req.k)
        self.gripper = gripper_from_proto(req.gripper) if req.HasField("gripper") else SPOT
        self.rotation_weight = rotation_weight_from_request(req.rotation_weight)
        self.ranking = ranking_from_request(req.ranking)

    def ask(self, engine: EngineAPI, index: NearestGraspIndex | None = None) -> NearestResult:
        """``engine.nearest_grasps`` for this query (its pose already checked here); ``index``
        as there (the object's index from ``engine.loaded_index``, or None)."""
        return engine.nearest_grasps(
            self.object_id,
            self.object_from_gripper,
            k=self.k,
            gripper=self.gripper,
            rotation_weight=self.rotation_weight,
            ranking=self.ranking,
            pose_checked=True,
            index=index,
        )


# --- locate ---------------------------------------------------------------------------
def locate_input_from_proto(req: grasp_planner_pb2.LocateRequest) -> tuple[str, LocateInput]:
    """(object id, LocateInput) of a Locate request; InvalidInput naming a missing field."""
    from ..records import LocateInput

    object_id = require_id(req.object_id, "object_id")
    if not req.image:
        raise InvalidInput("image: required (the camera frame, PNG or JPEG)")
    if not req.HasField("intrinsics"):
        raise InvalidInput("intrinsics: required (fx, fy, cx, cy of the image [px])")
    if not req.HasField("world_from_camera"):
        raise InvalidInput("world_from_camera: required (the camera's pose, OpenCV axes)")
    k = req.intrinsics
    return object_id, LocateInput(
        image=bytes(req.image),
        intrinsics={
            "width": int(k.width),
            "height": int(k.height),
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
        },
        world_from_camera=matrix_from_pose(req.world_from_camera, name="world_from_camera"),
        depth=bytes(req.depth),
        depth_scale=req.depth_scale or 0.001,
        mask=bytes(req.mask),
    )


# Located's figures that LocateResponse carries under the same names: always, and only when
# the pose was refined with depth (without depth they are NaN, and the message leaves them 0).
_LOCATE_FIGURES = ("matches", "inliers", "reprojection_error_px", "depth_refined", "seconds")
_LOCATE_DEPTH_FIGURES = ("depth_inlier_fraction", "explained_fraction", "depth_rms_m")


def locate_to_proto(rec: LocateRecord) -> grasp_planner_pb2.LocateResponse:
    """A LocateRecord -> LocateResponse (NaN depth figures, without depth, are left at 0)."""
    found = rec.located
    msg = grasp_planner_pb2.LocateResponse(object_id=rec.object_id)
    for name in _LOCATE_FIGURES:
        setattr(msg, name, getattr(found, name))
    if found.depth_refined:
        for name in _LOCATE_DEPTH_FIGURES:
            setattr(msg, name, getattr(found, name))
    fill_pose(msg.world_from_object, found.world_from_object)
    fill_pose(msg.object_from_camera, found.object_from_camera)
    artifact_to_proto(rec.references, msg.references)
    return msg
