"""What the API layer needs of the Engine: the boundary both gRPC and REST call, as a Protocol.

The servicers and routes are typed against :class:`EngineAPI` rather than the concrete
``engine.Engine``, so this file lists everything the wire layer may ask of the domain layer
(and the type checker holds the Engine to it where ``serve`` hands one over).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from .. import records
from ..core.gripper import GripperSpec
from ..jobs.records import JobRecord

if TYPE_CHECKING:
    import trimesh

    from ..core.grasp_query import NearestGraspIndex


class EngineAPI(Protocol):
    """The Engine's operations the services expose (see ``engine.Engine`` for each)."""

    #: query indexes built, by cause ("query", "preload", "recent")
    index_loads: dict[str, int]

    def ready(self) -> bool: ...

    def close(self) -> None: ...

    def upload_mesh(
        self,
        data: bytes,
        file_type: str,
        scale: float = ...,
        up_axis: str | None = ...,
        object_from_mesh: NDArray[np.float64] | None = ...,
    ) -> records.MeshRecord: ...

    def get_mesh(self, mesh_id: str) -> records.MeshRecord: ...

    def load_mesh(self, mesh_id: str) -> trimesh.Trimesh: ...

    def decompose(
        self,
        mesh_id: str,
        resolution: int = ...,
        as_job: bool = ...,
        client: str | None = ...,
    ) -> records.SQSetRecord | JobRecord: ...

    def get_superquadrics(self, mesh_id: str, resolution: int = ...) -> records.SQSetRecord: ...

    def plan_grasps(
        self,
        mesh_id: str,
        gripper: GripperSpec = ...,
        as_job: bool = ...,
        resolution: int = ...,
        client: str | None = ...,
    ) -> records.GraspPlanRecord | JobRecord: ...

    def nearest_grasps(
        self,
        mesh_id: str,
        object_from_gripper: NDArray[np.float64],
        k: int = ...,
        gripper: GripperSpec = ...,
        rotation_weight: float | None = ...,
        resolution: int = ...,
        pose_checked: bool = ...,
        index: NearestGraspIndex | None = ...,
        ranking: str | None = ...,
    ) -> records.NearestResult: ...

    def loaded_index(
        self, mesh_id: str, gripper: GripperSpec = ..., resolution: int = ...
    ) -> NearestGraspIndex | None: ...

    def warm_index(self, mesh_id: str, gripper: GripperSpec = ...) -> None: ...

    def warm_recent(self, n: int) -> list[str]: ...

    def locate(self, mesh_id: str, request: records.LocateInput) -> records.LocateRecord: ...

    def build_model(
        self, images: list[records.ImageInput], options: records.BuildOptions | None = ...
    ) -> JobRecord: ...

    def get_job(self, job_id: str) -> JobRecord: ...
