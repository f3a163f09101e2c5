"""The domain service layer both gRPC and REST call: artifacts in, artifacts out.

Every product is an artifact keyed by its inputs' ids, its parameters and
``ALGORITHM_VERSIONS``: mesh -> sdf -> superquadrics -> grasp set. The Engine looks an
artifact up before computing it and stores what it computes, so the same request never
computes twice, in this process or in any other process on the same store. Long work can
run as a job (``as_job=True``); the job runs this same code through ``execute``.

The geometry core is called only through ``sqgrasp.core.pipeline``. Errors are the core's
typed errors (InvalidInput, NotFound, FailedPrecondition, ResourceExhausted).
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import ModuleType
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from .concurrency import LRU, KeyLocks, Slots
from .core.constants import DEFAULT_RESOLUTION, MAX_K
from .core.errors import FailedPrecondition, InvalidInput, NotFound, Overloaded, Unavailable
from .core.gripper import SPOT, GripperSpec, gripper_from_dict
from .core.mesh_frame import is_identity, object_from_mesh_transform
from .core.mesh_io import load_mesh_bytes, mesh_stats, own_colours
from .core.ranking import check_ranking
from .core.transforms import check_pose
from .jobs.base import InProcessJobQueue, JobQueue
from .jobs.records import JobRecord, Progress, job_id_for, scaled_progress
from .model_builder.service import ModelBuilderFn, ModelBuilding
from .perception.service import Locating
from .records import (
    BuildOptions,
    GraspPlanRecord,
    ImageInput,
    LocateInput,
    LocateRecord,
    MeshRecord,
    ModelViews,
    NearestResult,
    SQSetRecord,
)
from .settings import Settings
from .store import codecs, keys
from .store.base import ArtifactRef, ArtifactStore, CorruptArtifact, cached, provenance
from .store.factory import open_store
from .viewer.live import LiveFeed

log = logging.getLogger(__name__)
R = TypeVar("R")

# A cached query index is re-checked against the store at most this often: a store that lost
# its grasp set or mesh (a Redis restarted without persistence, an eviction, a corrupt record)
# stops being answered from memory within this time, so queries and reads agree.
INDEX_REVALIDATE_S = 1.0
# A due re-check is claimed by one query (it goes to a thread and checks the store); the rest
# go on being answered from memory meanwhile. A claim not followed by a check within this
# long (the store hangs, the claimant was refused) lets the next query claim it again.
INDEX_RECHECK_CLAIM_S = 1.0

__all__ = [
    "BuildOptions",
    "Engine",
    "GraspPlanRecord",
    "ImageInput",
    "JobRecord",
    "MeshRecord",
    "NearestResult",
    "SQSetRecord",
    "create_engine",
]


@dataclass
class _CachedIndex:
    """A query index in memory and when it was last found to match the store (monotonic s)."""

    index: Any
    checked_at: float
    # When a query last claimed the due re-check (monotonic s; -inf: never).
    claimed_at: float = -math.inf


class Engine:
    """See the module docstring. ``pipeline`` defaults to ``sqgrasp.core.pipeline``."""

    def __init__(
        self,
        store: ArtifactStore,
        jobs: JobQueue,
        settings: Settings,
        pipeline: ModuleType | Any | None = None,
        model_builder: ModelBuilderFn | None = None,
    ) -> None:
        self.store = store
        self.jobs = jobs
        self.settings = settings
        self._pipeline = pipeline
        self._models = ModelBuilding(store, jobs, self._store_mesh, model_builder)
        self._locating = Locating(store, settings, self.load_mesh, self.model_views)
        self._locks = KeyLocks()
        self._indexes = LRU(settings.nearest_cache_size)
        # Query indexes built, by cause ("query": a request found none in memory; "preload",
        # "recent": warmed by ``warm_index`` / ``warm_recent``): what /metrics reports and
        # the tests check a warm replica by.
        self.index_loads: dict[str, int] = {}
        self._loads_lock = threading.Lock()
        # Heavy jobs per client (decompose.client): job ids, pruned when they finish.
        self._heavy_jobs: dict[str, list[str]] = {}
        self._heavy_lock = threading.Lock()
        self._grasp_ids: dict[tuple[str, GripperSpec, int], str] = {}
        # Every answered nearest-grasps query, for the viewer's live view (viewer.live).
        self.live = LiveFeed()
        # Inline heavy work (jobs are bounded by their workers instead): beyond the limit a
        # request is refused at once (Overloaded -> RESOURCE_EXHAUSTED / 429), not queued.
        self.heavy = Slots(
            settings.max_heavy_jobs,
            "heavy requests (uploads, decompositions, plans computed inline)",
            "SQ_MAX_HEAVY_JOBS",
        )
        jobs.bind(self.execute)

    @property
    def pipeline(self) -> Any:
        if self._pipeline is None:
            from .core import pipeline

            self._pipeline = pipeline
        return self._pipeline

    def ready(self) -> bool:
        """True when the store (and the job broker, if any) answers."""
        return self.store.ping() and self.jobs.ping()

    def close(self) -> None:
        self.store.flush_uses(timeout=2.0)  # the last uses reach the store (next replica's warm)
        self.jobs.close()

    # --- keys ------------------------------------------------------------------------
    def _version(self, step: str) -> str:
        return f"{step}-{self.pipeline.ALGORITHM_VERSIONS[step]}"

    def _decompose_params(self, resolution: int) -> Any:
        if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
            raise InvalidInput(f"resolution must be an integer, got {resolution!r}")
        return self.pipeline.DecomposeParams(resolution=int(resolution))

    def sdf_id(self, mesh_id: str, resolution: int = DEFAULT_RESOLUTION) -> str:
        self._decompose_params(resolution)
        return keys.artifact_id(
            "sdf", [mesh_id], {"resolution": int(resolution)}, self._version("sdf")
        )

    def superquadrics_id(self, mesh_id: str, resolution: int = DEFAULT_RESOLUTION) -> str:
        params = self._decompose_params(resolution)
        return keys.artifact_id(
            "superquadrics",
            [self.sdf_id(mesh_id, resolution)],
            {"mp": params.mp, "refine": params.refine},
            self._version("mp"),
        )

    def grasp_set_id(
        self, mesh_id: str, gripper: GripperSpec, resolution: int = DEFAULT_RESOLUTION
    ) -> str:
        memo = (mesh_id, gripper, int(resolution))
        gid = self._grasp_ids.get(memo)
        if gid is None:
            inputs = [
                mesh_id,
                self.sdf_id(mesh_id, resolution),
                self.superquadrics_id(mesh_id, resolution),
            ]
            params = {"gripper": gripper.to_dict(), "plan": self.pipeline.PlanParams()}
            gid = keys.artifact_id("grasps", inputs, params, self._version("grasps"))
            if len(self._grasp_ids) > 4096:  # bounded memo; recomputing an id is cheap
                self._grasp_ids.clear()
            self._grasp_ids[memo] = gid
        return gid

    # --- meshes ----------------------------------------------------------------------
    def upload_mesh(
        self,
        data: bytes,
        file_type: str,
        scale: float = 1.0,
        up_axis: str | None = None,
        object_from_mesh: NDArray[np.float64] | None = None,
    ) -> MeshRecord:
        """Parse, scale to metres, turn into the object frame, store under the id of the
        normalised content.

        up_axis : the file's up axis (x, y, z, -x, -y, -z; default z), turned to +z.
        object_from_mesh : (4, 4) rigid transform [m] applied after that turn.
        Both are recorded in the mesh's metadata (``params.up_axis``, ``params.object_from_mesh``:
        the combined transform). Bad bytes or a bad frame raise InvalidInput (ResourceExhausted
        if too large) and store nothing.
        """
        to_object = object_from_mesh_transform(up_axis, object_from_mesh)
        with self.heavy.take():
            t0 = time.perf_counter()
            mesh = load_mesh_bytes(data, file_type, scale)
            if not is_identity(to_object):
                mesh.apply_transform(to_object)
        params = {
            "file_type": str(file_type).lower(),
            "scale": float(scale),
            "file_bytes": len(data),
            "up_axis": (up_axis or "z").strip().lower(),
            "object_from_mesh": to_object.tolist(),
        }
        return self._store_mesh(mesh, params, time.perf_counter() - t0)

    def _store_mesh(self, mesh: Any, params: dict[str, Any], seconds: float = 0.0) -> MeshRecord:
        mid = keys.mesh_id(mesh.vertices, mesh.faces, own_colours(mesh))
        try:
            self.store.get(mid)  # verifies the hash; a corrupt copy is dropped and rewritten
            return self.get_mesh(mid)
        except NotFound:
            pass
        stats = mesh_stats(mesh).to_dict()
        ref = self.store.put_if_absent(
            mid,
            codecs.encode_mesh(mesh),
            provenance([], params, {"mesh_key": keys.MESH_KEY_VERSION}, seconds, stats=stats),
        )
        log.info("stored mesh %s (%d faces, %d bytes)", mid, stats["faces"], ref.size_bytes)
        return MeshRecord(mid, stats, ref)

    def _check_mesh_id(self, mesh_id: str) -> None:
        kind, _ = keys.parse_id(mesh_id)
        if kind != "mesh":
            raise InvalidInput(f"not a mesh id (kind {kind!r}): {mesh_id!r}")

    def get_mesh(self, mesh_id: str) -> MeshRecord:
        self._check_mesh_id(mesh_id)
        try:
            meta = self.store.metadata(mesh_id)
        except NotFound:
            raise NotFound(f"mesh {mesh_id} not found; upload it first") from None
        return MeshRecord(
            mesh_id, dict(meta.get("stats", {})), ArtifactRef(mesh_id, "mesh", int(meta["size"]))
        )

    def load_mesh(self, mesh_id: str) -> Any:
        """The stored mesh (trimesh, metres) of ``mesh_id``; NotFound if absent or corrupt."""
        self._check_mesh_id(mesh_id)
        try:
            return codecs.decode_mesh(self.store.get(mesh_id))
        except CorruptArtifact:
            raise NotFound(
                f"mesh {mesh_id} was corrupt in the store and has been removed; upload it again"
            ) from None
        except NotFound:
            raise NotFound(f"mesh {mesh_id} not found; upload it first") from None

    def _require_mesh(self, mesh_id: str) -> None:
        self._check_mesh_id(mesh_id)
        if not self.store.exists(mesh_id):
            raise NotFound(f"mesh {mesh_id} not found; upload it first")

    # --- superquadrics ---------------------------------------------------------------
    def decompose(
        self,
        mesh_id: str,
        resolution: int = DEFAULT_RESOLUTION,
        as_job: bool = False,
        client: str | None = None,
    ) -> SQSetRecord | JobRecord:
        """The mesh's superquadrics: stored, computed now, or (as_job, or too heavy to
        compute inline) a job computing them. ``client`` names the caller for the limit on
        heavy jobs (None: not limited, e.g. the CLI)."""
        sq_id = self.superquadrics_id(mesh_id, resolution)
        stored = self._sq_record(mesh_id, sq_id)
        args = {"mesh_id": mesh_id, "resolution": int(resolution)}
        compute = functools.partial(self._compute_superquadrics, mesh_id, int(resolution))
        return self._stored_inline_or_job(
            stored, ("decompose", sq_id, args), as_job, client, compute
        )

    def _stored_inline_or_job(
        self,
        stored: R | None,
        job: tuple[str, str, dict[str, Any]],
        as_job: bool,
        client: str | None,
        compute: Callable[[], R],
    ) -> R | JobRecord:
        """The stored record if there is one. Else the mesh (``job``'s arguments: mesh_id,
        resolution) must exist, and the work is a job (``job``: kind, work key, arguments)
        when the caller asks for one or it is too heavy to compute inline (then limited per
        ``client``), else computed now (``compute``) under the heavy-work slots."""
        if stored is not None:
            return stored
        mesh_id, resolution = job[2]["mesh_id"], job[2]["resolution"]
        self._require_mesh(mesh_id)
        heavy = self._too_heavy_inline(mesh_id, resolution)
        if as_job or heavy:
            return self._submit(*job, client if heavy else None)
        with self.heavy.take():
            return compute()

    def _too_heavy_inline(self, mesh_id: str, resolution: int) -> bool:
        """Meshes over ``settings.inline_face_limit`` faces and resolutions over
        ``settings.inline_resolution_limit`` are computed as jobs even when the caller asked
        for an inline answer: a request would time out first, holding a request thread."""
        if int(resolution) > self.settings.inline_resolution_limit:
            return True
        faces = int(self.store.metadata(mesh_id).get("stats", {}).get("faces", 0))
        return faces > self.settings.inline_face_limit

    def _submit(
        self, kind: str, work_key: str, args: dict[str, Any], client: str | None
    ) -> JobRecord:
        """Submit a job; a heavy one (``client`` given) only while that client has fewer
        than ``settings.heavy_jobs_per_client`` heavy jobs queued or running here."""
        if client is None:
            return self.jobs.submit(kind, work_key, args)
        with self._heavy_lock:
            mine = []
            for job_id in self._heavy_jobs.get(client, ()):
                try:
                    if not self.jobs.get(job_id).done:
                        mine.append(job_id)
                except NotFound:
                    pass
            new_id = job_id_for(kind, work_key)
            limit = self.settings.heavy_jobs_per_client
            if new_id not in mine and len(mine) >= limit:
                raise Overloaded(
                    f"{len(mine)} heavy jobs of this client are queued or running "
                    f"({', '.join(mine)}); the limit is {limit}: wait for one to finish"
                )
            rec = self.jobs.submit(kind, work_key, args)
            self._heavy_jobs[client] = [*(j for j in mine if j != rec.id), rec.id]
            return rec

    def get_superquadrics(self, mesh_id: str, resolution: int = DEFAULT_RESOLUTION) -> SQSetRecord:
        """NotFound unless they were computed already."""
        rec = self._sq_record(mesh_id, self.superquadrics_id(mesh_id, resolution))
        if rec is None:
            self._require_mesh(mesh_id)
            raise NotFound(
                f"superquadrics of mesh {mesh_id} at resolution {resolution} not computed yet"
            )
        return rec

    def _sq_record(self, mesh_id: str, sq_id: str) -> SQSetRecord | None:
        found = cached(self.store, sq_id, codecs.decode_superquadrics)
        if found is None:
            return None
        sqs, meta = found
        return SQSetRecord(
            mesh_id,
            sqs,
            float(meta.get("seconds", 0.0)),
            float(meta.get("iou", 0.0)),
            ArtifactRef(sq_id, "superquadrics", int(meta["size"])),
            meta.get("coverage"),
        )

    def _sdf(self, mesh_id: str, mesh: Any, resolution: int) -> tuple[Any, float]:
        """(SDFGrid, seconds it took when computed), stored or computed now."""
        sdf_id = self.sdf_id(mesh_id, resolution)
        with self._locks.hold(sdf_id):
            found = cached(self.store, sdf_id, codecs.decode_sdf)
            if found is not None:
                return found[0], 0.0
            t0 = time.perf_counter()
            sdf = self.pipeline.build_sdf(mesh, self._decompose_params(resolution))
            dt = time.perf_counter() - t0
            self.store.put_if_absent(
                sdf_id,
                codecs.encode_sdf(sdf),
                provenance(
                    [mesh_id],
                    {"resolution": resolution},
                    dict(self.pipeline.ALGORITHM_VERSIONS),
                    dt,
                    shape=list(sdf.shape),
                ),
            )
            return sdf, dt

    def _compute_superquadrics(
        self, mesh_id: str, resolution: int, progress: Progress | None = None
    ) -> SQSetRecord:
        sq_id = self.superquadrics_id(mesh_id, resolution)
        with self._locks.hold(sq_id):
            rec = self._sq_record(mesh_id, sq_id)
            if rec is not None:
                return rec
            params = self._decompose_params(resolution)
            mesh = self.load_mesh(mesh_id)
            if progress:
                progress(0.0, "computing signed distance field")
            sdf, sdf_seconds = self._sdf(mesh_id, mesh, resolution)
            t0 = time.perf_counter()
            sqs = self.pipeline.decompose_sdf(
                sdf, params, progress=scaled_progress(progress, 0.1, 0.95), mesh=mesh
            )
            mp_seconds = time.perf_counter() - t0
            iou = self._iou(sqs, sdf)
            coverage = self.pipeline.decompose_coverage(sqs, mesh, sdf).to_dict()
            seconds = sdf_seconds + mp_seconds
            ref = self.store.put_if_absent(
                sq_id,
                codecs.encode_superquadrics(sqs),
                provenance(
                    [self.sdf_id(mesh_id, resolution)],
                    {
                        "mp": params.mp,
                        "refine": params.refine,
                        "thin": params.thin,
                        "resolution": resolution,
                    },
                    dict(self.pipeline.ALGORITHM_VERSIONS),
                    seconds,
                    seconds_by_step={"sdf": sdf_seconds, "mp": mp_seconds},
                    iou=iou,
                    coverage=coverage,
                    count=len(sqs),
                    mesh_id=mesh_id,
                ),
            )
            if progress:
                progress(1.0, f"{len(sqs)} superquadrics")
            log.info(
                "decomposed %s into %d SQs (IoU %.3f) in %.2f s", mesh_id, len(sqs), iou, seconds
            )
            return SQSetRecord(mesh_id, sqs, seconds, iou, ref, coverage)

    def _iou(self, sqs: list[Any], sdf: Any) -> float:
        # The pipeline reports IoU only from its all-in-one decompose(), which would rebuild a
        # stored SDF; so the Engine runs the steps itself and calls the same metric.
        return float(self.pipeline.volume_iou(sqs, sdf))

    # --- grasps ----------------------------------------------------------------------
    def plan_grasps(
        self,
        mesh_id: str,
        gripper: GripperSpec = SPOT,
        as_job: bool = False,
        resolution: int = DEFAULT_RESOLUTION,
        client: str | None = None,
    ) -> GraspPlanRecord | JobRecord:
        """The validated grasp set of the mesh for ``gripper``: stored, computed now, or a job."""
        if not isinstance(gripper, GripperSpec):
            raise InvalidInput(f"gripper must be a GripperSpec, got {type(gripper).__name__}")
        gs_id = self.grasp_set_id(mesh_id, gripper, resolution)
        stored = self._plan_record(mesh_id, gs_id)
        args = {"mesh_id": mesh_id, "gripper": gripper.to_dict(), "resolution": int(resolution)}
        compute = functools.partial(self._compute_plan, mesh_id, gripper, int(resolution))
        rec = self._stored_inline_or_job(stored, ("plan", gs_id, args), as_job, client, compute)
        if isinstance(rec, GraspPlanRecord):
            self.store.record_use(gs_id)  # a new replica warms what was used last
        return rec

    def _plan_record(self, mesh_id: str, gs_id: str) -> GraspPlanRecord | None:
        found = cached(self.store, gs_id, codecs.decode_grasp_set)
        if found is None:
            return None
        gs, meta = found
        counts = gs.reason_counts()
        return GraspPlanRecord(
            object_id=mesh_id,
            grasp_set_id=gs_id,
            candidates=len(gs),
            valid=gs.n_valid,
            rejected={k: v for k, v in counts.items() if k != "ok"},
            superquadrics=int(meta.get("superquadrics", 0)),
            seconds=float(meta.get("seconds", 0.0)),
            artifact=ArtifactRef(gs_id, "grasps", int(meta["size"])),
            grasp_set=gs,
        )

    def _compute_plan(
        self, mesh_id: str, gripper: GripperSpec, resolution: int, progress: Progress | None = None
    ) -> GraspPlanRecord:
        gs_id = self.grasp_set_id(mesh_id, gripper, resolution)
        with self._locks.hold(gs_id):
            rec = self._plan_record(mesh_id, gs_id)
            if rec is not None:
                return rec
            sq_rec = self._compute_superquadrics(
                mesh_id, resolution, scaled_progress(progress, 0.0, 0.5)
            )
            mesh = self.load_mesh(mesh_id)
            sdf, _ = self._sdf(mesh_id, mesh, resolution)
            t0 = time.perf_counter()
            gs = self.pipeline.plan_grasps(
                mesh,
                sdf,
                sq_rec.superquadrics,
                gripper,
                self.pipeline.PlanParams(),
                progress=scaled_progress(progress, 0.5, 1.0),
            )
            dt = time.perf_counter() - t0
            self.store.put_if_absent(
                gs_id,
                codecs.encode_grasp_set(gs),
                provenance(
                    [mesh_id, self.sdf_id(mesh_id, resolution), sq_rec.artifact.id],
                    {"gripper": gripper.to_dict(), "plan": self.pipeline.PlanParams()},
                    dict(self.pipeline.ALGORITHM_VERSIONS),
                    dt,
                    superquadrics=len(sq_rec.superquadrics),
                    valid=gs.n_valid,
                    candidates=len(gs),
                    mesh_id=mesh_id,
                ),
            )
            log.info(
                "planned %d grasps (%d valid) on %s in %.2f s", len(gs), gs.n_valid, mesh_id, dt
            )
            rec = self._plan_record(mesh_id, gs_id)
            if rec is None:
                raise RuntimeError(f"grasp set {gs_id} vanished right after it was stored")
            return rec

    def nearest_grasps(
        self,
        mesh_id: str,
        object_from_gripper: NDArray[np.float64],
        k: int = 5,
        gripper: GripperSpec = SPOT,
        rotation_weight: float | None = None,
        resolution: int = DEFAULT_RESOLUTION,
        pose_checked: bool = False,
        index: Any = None,
        ranking: str | None = None,
    ) -> NearestResult:
        """The k nearest valid grasps to a gripper pose in the object frame.

        The query index of each grasp set is cached in memory (LRU); the first query on an
        object plans its grasps if no stored set exists. ``pose_checked``: the caller built
        ``object_from_gripper`` from validated wire poses (a unit quaternion is a rotation by
        construction), so the rigid-transform check is skipped on the streaming path.
        ``index``: the object's index from :meth:`loaded_index`, which makes the call one
        that never blocks (no store access, no lock).
        ``rotation_weight`` [m/rad] and ``ranking`` ("pose" or "arm"): the score of
        ``core.grasp_query`` (None: its defaults).
        """
        t0 = time.perf_counter()
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= MAX_K:
            raise InvalidInput(f"k must be an integer in [1, {MAX_K}], got {k!r}")
        check_ranking(rotation_weight, ranking)  # before any planning the index may need
        pose = (
            object_from_gripper
            if pose_checked
            else check_pose(object_from_gripper, name="object_from_gripper")
        )
        if index is None:
            index = self._query_index(mesh_id, gripper, resolution)
        found = index.query(pose, int(k), rotation_weight, ranking, pose_checked=True)
        result = NearestResult(
            list(found.grasps),
            [int(i) for i in found.superquadrics_tried],
            time.perf_counter() - t0,
            found.rotation_weight,
            found.ranking,
        )
        self.live.publish(mesh_id, pose, result)
        # Throttled (store.base): a dict look-up per query, a write per object every few s.
        self.store.record_use(self.grasp_set_id(mesh_id, gripper, resolution))
        return result

    def loaded_index(
        self, mesh_id: str, gripper: GripperSpec = SPOT, resolution: int = DEFAULT_RESOLUTION
    ) -> Any | None:
        """The object's query index if it is in memory and was checked against the store
        less than INDEX_REVALIDATE_S ago, else None. Never touches the store: the event loop
        asks it before it sends a query (and so the re-check) to a thread.

        When the re-check is due, only the first caller gets None (it claims the re-check:
        its query goes to a thread, which checks the store); every other caller still gets
        the index until that check is done, or INDEX_RECHECK_CLAIM_S after the claim. Without
        the claim, every query arriving in the meantime went to the blocking pool at once,
        each with its own store round trip: a herd of up to one query per open stream, once
        a second, that the pool's bounded queue refused (RESOURCE_EXHAUSTED) under load.
        """
        cached = self._indexes.get(self.grasp_set_id(mesh_id, gripper, resolution))
        if cached is None:
            return None
        now = time.monotonic()
        if now - cached.checked_at < INDEX_REVALIDATE_S:
            return cached.index
        if cached.claimed_at > cached.checked_at and now - cached.claimed_at < (
            INDEX_RECHECK_CLAIM_S
        ):
            return cached.index  # another query is re-checking it
        cached.claimed_at = now
        return None

    def warm_index(self, mesh_id: str, gripper: GripperSpec = SPOT) -> None:
        """Load the object's query index into memory now (planning its grasps if none are
        stored), so its first query answers at once."""
        self._query_index(mesh_id, gripper, cause="preload")

    def warm_recent(self, n: int) -> list[str]:
        """Load the query indexes of the ``n`` most recently used grasp sets in the store
        (``ArtifactStore.recently_used``); returns the mesh ids warmed, newest first.

        Only stored grasp sets are loaded, never planned. One that cannot be (gone since,
        its superquadrics or mesh missing, made by another algorithm version, unreadable)
        is skipped with a log line, so a replica starts on any store, empty included.
        """
        warmed: list[str] = []
        n = min(int(n), self.settings.nearest_cache_size)  # more would evict the first ones
        for gs_id in self.store.recently_used(n, kind="grasps"):
            try:
                mesh_id, gripper, resolution = self._grasp_set_key(gs_id)
                self._query_index(mesh_id, gripper, resolution, cause="recent", plan=False)
            except (NotFound, KeyError, TypeError, ValueError) as err:  # InvalidInput too
                log.info("not warming grasp set %s: %s", gs_id, err)
                continue
            warmed.append(mesh_id)
        return warmed

    def _grasp_set_key(self, gs_id: str) -> tuple[str, GripperSpec, int]:
        """(mesh id, gripper, resolution) that name ``gs_id`` under this engine's algorithm
        versions, from its provenance; NotFound when they name another id (another
        version made it: this engine would never query it)."""
        meta = self.store.metadata(gs_id)
        mesh_id = str(meta["mesh_id"])
        gripper = gripper_from_dict(dict(meta["params"]["gripper"]))
        sdf_id = str(meta["inputs"][1])
        resolution = int(self.store.metadata(sdf_id)["params"]["resolution"])
        if self.grasp_set_id(mesh_id, gripper, resolution) != gs_id:
            raise NotFound(f"grasp set {gs_id} is not this version's")
        return mesh_id, gripper, resolution

    def _query_index(
        self,
        mesh_id: str,
        gripper: GripperSpec,
        resolution: int = DEFAULT_RESOLUTION,
        cause: str = "query",
        plan: bool = True,
    ) -> Any:
        """The object's query index: from memory, else built from the stored grasp set (and
        superquadrics); ``plan``: plan the grasps first when none are stored (else NotFound).
        ``cause`` counts the build in ``index_loads``."""
        gs_id = self.grasp_set_id(mesh_id, gripper, resolution)
        index = self._still_stored(mesh_id, gs_id)
        if index is not None:
            return index
        with self._locks.hold(f"index:{gs_id}"):
            index = self._still_stored(mesh_id, gs_id)
            if index is None:
                plan_rec: GraspPlanRecord | JobRecord | None = (
                    self.plan_grasps(mesh_id, gripper, resolution=resolution)
                    if plan
                    else self._plan_record(mesh_id, gs_id)
                )
                if plan_rec is None:
                    raise NotFound(f"grasp set {gs_id} is not stored")
                if not isinstance(plan_rec, GraspPlanRecord):
                    raise FailedPrecondition(
                        f"the grasps of {mesh_id} are being planned as job {plan_rec.id} (a big "
                        f"mesh); query again when GetJob says SUCCEEDED"
                    )
                sqs = self.get_superquadrics(mesh_id, resolution).superquadrics
                index = self.pipeline.make_query_index(plan_rec.grasp_set, sqs)
                self._indexes.put(gs_id, _CachedIndex(index, time.monotonic()))
                with self._loads_lock:
                    self.index_loads[cause] = self.index_loads.get(cause, 0) + 1
        return index

    def _still_stored(self, mesh_id: str, gs_id: str) -> Any | None:
        """The cached index of ``gs_id`` while the store still holds it and its mesh.

        Checked at most every INDEX_REVALIDATE_S. An unreachable store keeps the index
        (an outage is not a loss: streams go on answering); a store that no longer has the
        grasp set or the mesh drops it, and the query then sees what the store says.
        """
        cached = self._indexes.get(gs_id)
        if cached is None:
            return None
        now = time.monotonic()
        if now - cached.checked_at < INDEX_REVALIDATE_S:
            return cached.index
        try:
            lost = [i for i in (gs_id, mesh_id) if not self.store.exists(i)]
        except Unavailable:
            lost = []
        if lost:
            log.warning(
                "the store no longer has %s: dropping the cached query index of %s",
                ", ".join(lost),
                gs_id,
            )
            self._indexes.pop(gs_id)
            return None
        cached.checked_at = now
        return cached.index

    # --- locate (perception.service) -------------------------------------------------
    def references(self, mesh_id: str) -> tuple[Any, ArtifactRef]:
        """The pose-estimation references of ``mesh_id`` (made on first use) and their
        artifact: a built model's own views, else views rendered from the mesh."""
        self._require_mesh(mesh_id)
        return self._locating.references(mesh_id)

    def locate(self, mesh_id: str, request: LocateInput) -> LocateRecord:
        """``world_from_object`` of ``mesh_id`` from one camera frame, with its confidence;
        FailedPrecondition "no reliable pose: ..." when not found (``perception.service``)."""
        self._require_mesh(mesh_id)
        return self._locating.locate(mesh_id, request)

    # --- model building (model_builder.service) --------------------------------------
    def build_model(
        self, images: list[ImageInput], options: BuildOptions | None = None
    ) -> JobRecord:
        """Check the images, store them and submit the model-building job (InvalidInput,
        before anything is stored, for anything a client can get wrong)."""
        return self._models.build_model(images, options)

    def model_views(self, mesh_id: str) -> ModelViews:
        """The images a built model's mesh was made from, with their poses in the mesh's
        frame. NotFound for an unknown mesh; FailedPrecondition for an uploaded one."""
        self._require_mesh(mesh_id)
        return self._models.model_views(mesh_id)

    # --- jobs ------------------------------------------------------------------------
    def execute(self, kind: str, args: dict[str, Any], progress: Progress) -> ArtifactRef:
        """Run one job's work now (called by the job runners); returns the result artifact."""
        if kind == "decompose":
            return self._compute_superquadrics(
                str(args["mesh_id"]), int(args["resolution"]), progress
            ).artifact
        if kind == "plan":
            gripper = gripper_from_dict(dict(args["gripper"]))
            return self._compute_plan(
                str(args["mesh_id"]), gripper, int(args["resolution"]), progress
            ).artifact
        if kind == "build_model":
            return self._models.run(
                str(args["images_id"]), dict(args["options"]), str(args["model_id"]), progress
            )
        raise InvalidInput(f"unknown job kind {kind!r}")

    def get_job(self, job_id: str) -> JobRecord:
        return self.jobs.get(job_id)

    def watch_job(self, job_id: str, timeout: float) -> Iterator[JobRecord]:
        return self.jobs.watch(job_id, timeout)


def create_engine(settings: Settings, inline_jobs: bool = False) -> Engine:
    """The Engine for ``settings``: its store, and RQ jobs when ``redis_url`` is set.

    inline_jobs : force the in-process queue (what a worker process uses for itself).
    """
    store = open_store(settings.store, settings.max_artifact_bytes, settings.artifact_ttl_s)
    jobs: JobQueue
    if settings.redis_url and not inline_jobs:
        from .jobs.rq_queue import RQJobQueue

        jobs = RQJobQueue(
            settings.redis_url,
            job_timeout_s=settings.job_timeout_s,
            dead_after_s=settings.job_dead_after_s,
            max_attempts=settings.job_max_attempts,
        )
    else:
        jobs = InProcessJobQueue()
    return Engine(store, jobs, settings)
