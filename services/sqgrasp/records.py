"""Plain records the Engine returns; the API layer converts them to proto / JSON."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .core.ranking import DEFAULT_RANKING, DEFAULT_ROTATION_WEIGHT_M_PER_RAD
from .core.superquadric import Superquadric
from .jobs.records import JobRecord
from .store.base import ArtifactRef

if TYPE_CHECKING:
    from .core.grasp_query import NearestGrasp
    from .core.grasp_set import GraspSet

__all__ = [
    "ArtifactRef",
    "BuildOptions",
    "GraspPlanRecord",
    "ImageInput",
    "JobRecord",
    "LocateInput",
    "LocateRecord",
    "MeshRecord",
    "NearestResult",
    "SQSetRecord",
]


@dataclass(frozen=True)
class MeshRecord:
    """An uploaded mesh. stats: counts, bounds [m], watertight, components (MeshStats.to_dict)."""

    mesh_id: str
    stats: dict[str, Any]
    artifact: ArtifactRef


@dataclass(frozen=True)
class SQSetRecord:
    """The superquadrics of a mesh. seconds: compute time recorded when it was made."""

    mesh_id: str
    superquadrics: list[Superquadric]
    seconds: float
    iou: float
    artifact: ArtifactRef
    # core.coverage.Coverage.to_dict(): surface, volume, tolerance_m, uncovered_parts
    coverage: dict[str, Any] | None = None


@dataclass(frozen=True)
class GraspPlanRecord:
    """A validated grasp set. rejected: invalid candidates per reason."""

    object_id: str
    grasp_set_id: str
    candidates: int
    valid: int
    rejected: dict[str, int]
    superquadrics: int
    seconds: float
    artifact: ArtifactRef
    grasp_set: GraspSet = field(repr=False)


@dataclass(frozen=True)
class NearestResult:
    """grasps: nearest first; superquadrics_tried: SQ indices in the order they were tried."""

    grasps: list[NearestGrasp]
    superquadrics_tried: list[int]
    seconds: float
    rotation_weight: float = DEFAULT_ROTATION_WEIGHT_M_PER_RAD  # [m/rad] the scores used
    ranking: str = DEFAULT_RANKING  # the angle the scores used (core.ranking.RANKINGS)


@dataclass(frozen=True)
class ImageInput:
    """One image for model building. world_from_camera: (4, 4) OpenCV camera pose, optional."""

    name: str
    data: bytes = field(repr=False)
    world_from_camera: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class ModelViews:
    """The images a model was built from: names, encoded bytes, ``object_from_camera`` (4, 4)
    [m] in the model mesh's frame (None where a pose could not be recovered), and the camera
    (width, height, fx, fy, cx, cy)."""

    names: list[str]
    data: list[bytes] = field(repr=False)
    object_from_camera: list[NDArray[np.float64] | None]
    intrinsics: dict[str, float]


@dataclass(frozen=True)
class BuildOptions:
    """Model-building options (proto BuildOptions). intrinsics: width, height, fx, fy, cx, cy."""

    name: str = ""
    intrinsics: dict[str, float] | None = None
    metres_per_unit: float = 1.0
    iterations: int = 0  # training steps; 0 = the builder's default
    seed: int = 0
    field_resolution: int = 0  # radiance-field voxels per axis; 0 = the builder's default


@dataclass(frozen=True)
class LocateInput:
    """One camera frame to locate an object in: encoded image (PNG/JPEG), intrinsics (fx, fy,
    cx, cy [px]; width, height 0 or the image's), world_from_camera (4, 4, OpenCV axes),
    optional depth PNG in ``depth_scale`` metres per unit and mask PNG (non-zero: object)."""

    image: bytes = field(repr=False)
    intrinsics: dict[str, float]
    world_from_camera: NDArray[np.float64]
    depth: bytes = field(default=b"", repr=False)
    depth_scale: float = 0.001
    mask: bytes = field(default=b"", repr=False)


@dataclass(frozen=True)
class LocateRecord:
    """The located object: ``located`` (perception.locate.Located) and the references used."""

    object_id: str
    located: Any
    references: ArtifactRef
