"""The core pipeline in four calls: mesh -> SDF -> superquadrics -> validated grasps -> nearest.

This is the one entry point the services, the CLI and the evaluation harness use; each step
is also usable alone. ``ALGORITHM_VERSIONS`` goes into every artifact key, so bump a
version when a step's output changes for the same input.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray

from .constants import DEFAULT_RESOLUTION, MAX_RESOLUTION, MIN_RESOLUTION
from .coverage import Coverage, coverage
from .errors import InvalidInput
from .finer_grid import FinerGridParams, finer_fit
from .floaters import FloaterParams, find_pieces
from .grasp_query import NearestGraspIndex
from .grasp_sampling import SamplingParams, sample_candidates, turned_candidates
from .grasp_set import GraspSet
from .grasp_validation import GraspValidator, ValidationParams, ValidationResult
from .grid_frame import GridFrameParams, grid_frame
from .gripper import GripperSpec
from .marching_primitives import MPParams, marching_primitives
from .metrics import volume_iou
from .sdf import compute_sdf
from .sdf_grid import SDFGrid
from .sq_refinement import RefineParams, refine_superquadrics
from .superquadric import Superquadric
from .thin_parts import ThinPartParams, thin_part_superquadrics

log = logging.getLogger(__name__)

# Bump when a step's output changes for the same input (artifact keys include these).
ALGORITHM_VERSIONS: dict[str, str] = {"sdf": "4", "mp": "15", "grasps": "11"}

Progress = Callable[[float, str], None]

# A turned object's fit on a grid along its own axes is kept unless its IoU against the
# object's SDF is this much below the fit on that SDF (see ``decompose_sdf``).
GRID_FRAME_IOU_SLACK = 0.02


def _noop(_fraction: float, _message: str) -> None:
    return None


@dataclass(frozen=True)
class DecomposeParams:
    """resolution: SDF samples per axis (``constants.DEFAULT_RESOLUTION``); mp: Marching Primitives
    settings; refine: the union refinement after it (``core.sq_refinement``;
    ``RefineParams(rounds=0)`` returns Marching Primitives' SQs unchanged); thin: the pass
    that adds SQs for the thin parts left uncovered (``core.thin_parts``; it needs the mesh);
    finer: the fit again on a finer grid where this one resolves too little
    (``core.finer_grid``; it needs the mesh; ``FinerGridParams(below=0)``: never); frame:
    when the grid is laid along a turned object's own box axes for the fit
    (``core.grid_frame``; it needs the mesh)."""

    resolution: int = DEFAULT_RESOLUTION
    mp: MPParams = field(default_factory=MPParams)
    refine: RefineParams = field(default_factory=RefineParams)
    thin: ThinPartParams = field(default_factory=ThinPartParams)
    finer: FinerGridParams = field(default_factory=FinerGridParams)
    frame: GridFrameParams = field(default_factory=GridFrameParams)

    def __post_init__(self) -> None:
        if (
            not isinstance(self.resolution, int)
            or not MIN_RESOLUTION <= self.resolution <= MAX_RESOLUTION
        ):
            raise InvalidInput(
                f"resolution must be an integer in [{MIN_RESOLUTION}, {MAX_RESOLUTION}], "
                f"got {self.resolution!r}"
            )


@dataclass(frozen=True)
class Decomposition:
    sdf: SDFGrid
    superquadrics: list[Superquadric]
    iou: float  # voxel IoU of the SQ union against the SDF occupancy
    seconds: dict[str, float]
    coverage: Coverage


@dataclass(frozen=True)
class PlanParams:
    """sampling, validation: the candidates and their check; shallow_standoff_ratio: the
    palm standoff (fraction of the finger length) of the fingertip copies tried for the
    candidates that collide (0: none; see :func:`plan_grasps`); floaters: the small detached
    pieces of the mesh whose candidates are not validated (``core.floaters``;
    ``FloaterParams(area_fraction=0)``: none)."""

    sampling: SamplingParams = field(default_factory=SamplingParams)
    validation: ValidationParams = field(default_factory=ValidationParams)
    shallow_standoff_ratio: float = 0.75
    floaters: FloaterParams = field(default_factory=FloaterParams)

    def __post_init__(self) -> None:
        r = self.shallow_standoff_ratio
        if not (isinstance(r, int | float) and np.isfinite(r) and 0.0 <= r < 1.0):
            raise InvalidInput(f"PlanParams.shallow_standoff_ratio must be in [0, 1), got {r!r}")


def build_sdf(mesh: trimesh.Trimesh, params: DecomposeParams = DecomposeParams()) -> SDFGrid:
    """Truncated SDF of the mesh on a grid fitted to it (see ``core.sdf``)."""
    return compute_sdf(mesh, resolution=params.resolution)


def decompose_sdf(
    sdf: SDFGrid,
    params: DecomposeParams = DecomposeParams(),
    progress: Progress | None = None,
    mesh: trimesh.Trimesh | None = None,
) -> list[Superquadric]:
    """Marching Primitives on an SDF grid, the union refinement, then (given the mesh) the
    thin-part pass and, where the grid resolves too little, the same on a finer grid; SQs
    in the object frame [m].

    Given the mesh of an object turned against the grid's axes (``core.grid_frame``), the
    whole fit is run on an SDF of the same resolution laid along the object's own box axes,
    and its SQs are turned back. Unless that frame's alignment score is ``frame.sure`` or
    more, the fit on ``sdf`` is run too, and the turned one is kept unless its IoU against
    ``sdf`` is more than ``GRID_FRAME_IOU_SLACK`` below it. Both are compared after their
    finer grids: where the turned grid falls between a slatted chair's slats (own IoU 0.87,
    the first fit 0.94), its finer grid gives 0.97. (The slack: a board turned against
    ``sdf``'s axes is a staircase there, which the turned fit does not follow.) ``sdf``
    stays the object's (the stored artifact, what IoU and coverage are measured against).

    Progress: Marching Primitives reports up to 0.8, the refinement to 0.9, the thin parts
    to 0.95, a finer grid the rest (for a turned object checked against the first fit, the
    two fits each half of that).
    """
    report = progress or _noop
    frame = None if mesh is None else grid_frame(mesh, params.frame)
    if mesh is None or frame is None:
        return _fit_with_finer(sdf, params, mesh, report)
    # Below ``sure`` the fit on the object's own grid is the check (first half of progress).
    first = None
    share = 0.0
    if frame.alignment < params.frame.sure:
        share = 0.5
        first = _fit_with_finer(sdf, params, mesh, lambda f, m: report(share * f, m))
    report(share, "fitting on a grid along the object's own axes")
    grid_mesh = mesh.copy()
    grid_mesh.apply_transform(np.linalg.inv(frame.object_from_grid))
    grid_sdf = compute_sdf(grid_mesh, resolution=sdf.shape[0])
    turned = _moved(
        _fit_with_finer(
            grid_sdf, params, grid_mesh, lambda f, m: report(share + (1 - share) * f, m)
        ),
        frame.object_from_grid,
    )
    if first is not None:
        iou_turned, iou_first = volume_iou(turned, sdf), volume_iou(first, sdf)
        log.info(
            "grid turned to the object's axes (alignment %.3f): IoU %.3f with %d SQs, "
            "on its own grid %.3f with %d",
            frame.alignment, iou_turned, len(turned), iou_first, len(first),
        )  # fmt: skip
        if iou_turned < iou_first - GRID_FRAME_IOU_SLACK:
            return first
    return turned


def _fit_with_finer(
    sdf: SDFGrid, params: DecomposeParams, mesh: trimesh.Trimesh | None, report: Progress
) -> list[Superquadric]:
    """:func:`_fit_on` (progress to 0.95), then the finer grid where it resolves too little."""
    sqs = _fit_on(sdf, params, mesh, lambda f, m: report(0.95 * f, m))
    if mesh is not None and params.finer.below > 0:

        def fit(fine: SDFGrid) -> list[Superquadric]:
            report(0.95, f"fitting again on a finer {fine.shape[0]}^3 grid")
            return _fit_on(fine, params, mesh, lambda f, m: report(0.95 + 0.04 * f, m))

        sqs = finer_fit(sqs, sdf, mesh, fit, params.finer)
    return sqs


def _moved(sqs: list[Superquadric], a_from_b: NDArray[np.float64]) -> list[Superquadric]:
    """SQs posed in frame b, posed in frame a instead (``a_from_b`` (4, 4), rigid)."""
    return [Superquadric(sq.epsilon, sq.scale, a_from_b @ sq.object_from_sq) for sq in sqs]


def _fit_on(
    sdf: SDFGrid, params: DecomposeParams, mesh: trimesh.Trimesh | None, report: Progress
) -> list[Superquadric]:
    """Marching Primitives (progress to 0.8), refinement (to 0.9) and thin parts on ``sdf``."""
    sqs = marching_primitives(sdf, params.mp, progress=lambda f, m: report(0.8 * f, m))
    report(0.8, f"refining {len(sqs)} superquadrics")
    sqs = refine_superquadrics(sqs, sdf, params.refine)
    if mesh is not None and params.thin.enabled:
        report(0.9, "fitting thin parts left uncovered")
        sqs = thin_part_superquadrics(sqs, mesh, sdf, params.thin)
    return sqs


def decompose_coverage(sqs: list[Superquadric], mesh: trimesh.Trimesh, sdf: SDFGrid) -> Coverage:
    """How much of the mesh the SQs cover, and the uncovered parts (``core.coverage``)."""
    return coverage(sqs, mesh, sdf)


def decompose(
    mesh: trimesh.Trimesh,
    params: DecomposeParams = DecomposeParams(),
    progress: Progress | None = None,
) -> Decomposition:
    """SDF, Marching Primitives, refinement and thin parts, with timings, IoU and coverage."""
    report = progress or _noop
    t0 = time.perf_counter()
    report(0.0, "computing signed distance field")
    sdf = build_sdf(mesh, params)
    t1 = time.perf_counter()

    def mp_progress(fraction: float, message: str) -> None:
        report(0.1 + 0.85 * fraction, message)

    sqs = decompose_sdf(sdf, params, progress=mp_progress, mesh=mesh)
    t2 = time.perf_counter()
    iou = volume_iou(sqs, sdf)
    cov = decompose_coverage(sqs, mesh, sdf)
    report(1.0, f"{len(sqs)} superquadrics")
    seconds = {"sdf": t1 - t0, "mp": t2 - t1, "iou": time.perf_counter() - t2}
    log.info(
        "decomposed %d faces into %d SQs (IoU %.3f, surface coverage %.3f) in %.2f s",
        len(mesh.faces),
        len(sqs),
        iou,
        cov.surface,
        t2 - t0,
    )
    return Decomposition(sdf=sdf, superquadrics=sqs, iou=iou, seconds=seconds, coverage=cov)


def plan_grasps(
    mesh: trimesh.Trimesh,
    sdf: SDFGrid | None,
    sqs: list[Superquadric],
    gripper: GripperSpec,
    params: PlanParams = PlanParams(),
    progress: Progress | None = None,
    validator: GraspValidator | None = None,
) -> GraspSet:
    """Sample candidates on every SQ and validate them against the original mesh.

    Rounds: the cross-section candidates (``sample_candidates``), fingertip copies of the
    colliding ones (the valid copies kept), then turned copies of all the valid ones
    (``turned_candidates``); the set lists them in that order. Candidates whose closing
    region's centre is nearest a floater of the mesh (``core.floaters``: a small piece that
    touches nothing else, as reconstructions leave in free space) are not validated and
    carry the reason "floater".

    ``validator`` may be passed to reuse one built for the same mesh/gripper (its BVH and
    surface samples are the expensive part).
    """
    if not sqs:
        raise InvalidInput("no superquadrics to sample grasps on")
    report = progress or _noop
    report(0.0, "sampling grasp candidates")
    plane_poses, plane_index = sample_candidates(sqs, gripper, params.sampling)
    report(0.1, f"validating {len(plane_index)} candidates")
    v = validator or GraspValidator(mesh, gripper, sdf=sdf, params=params.validation)
    object_from_grasp, sq_index = plane_poses, plane_index
    result = _validate_off_floaters(v, mesh, gripper, object_from_grasp, params.floaters)
    # Fingertip copies of the candidates that collide: the palm stands off the surface by
    # l_t = 0.3 L, so 6.3 cm of a Spot finger reaches past it; a handle 1.4 cm from a wall
    # or a lid's 1.5 cm overhang can only be held near the fingertips (a storage box got
    # 0 of 1,440 candidates, 1,430 of them collisions). Only the valid copies are kept.
    shift = (
        params.shallow_standoff_ratio - params.sampling.tolerance_ratio
    ) * gripper.finger_length
    collided = np.flatnonzero(result.reason == "collision")
    standoff = np.full(
        len(object_from_grasp), params.sampling.tolerance_ratio * gripper.finger_length
    )
    if params.shallow_standoff_ratio > 0 and shift > 0 and len(collided):
        report(0.4, f"trying fingertip copies of {len(collided)} colliding candidates")
        back = object_from_grasp[collided].copy()
        back[:, :3, 3] -= shift * back[:, :3, 0]  # palm moved back along the approach (+x)
        shallow = v.validate(back)
        ok = shallow.valid
        object_from_grasp = np.concatenate([object_from_grasp, back[ok]])
        sq_index = np.concatenate([sq_index, sq_index[collided][ok]])
        valid = np.concatenate([result.valid, shallow.valid[ok]])
        reason = np.concatenate([result.reason, shallow.reason[ok]])
        shallow_standoff = params.shallow_standoff_ratio * gripper.finger_length
        standoff = np.concatenate([standoff, np.full(int(np.count_nonzero(ok)), shallow_standoff)])
    else:
        valid, reason = result.valid, result.reason
    # Turned copies of the valid grasps only: a pose the jaws cannot take square on (a
    # collision, no antipodal contact) rarely works a few degrees off, and validating copies
    # of every candidate would take several times as long.
    turned_poses, turned_index = turned_candidates(
        object_from_grasp[valid], sq_index[valid], gripper, params.sampling, standoff[valid]
    )
    report(0.7, f"validating {len(turned_index)} turned copies of the valid candidates")
    turned = v.validate(turned_poses)
    valid = np.concatenate([valid, turned.valid])
    report(1.0, f"{int(np.count_nonzero(valid))} valid of {len(valid)}")
    return GraspSet(
        object_from_grasp=np.concatenate([object_from_grasp, turned_poses]),
        superquadric_index=np.concatenate([sq_index, turned_index]),
        valid=valid,
        reason=np.concatenate([reason, turned.reason]),
        gripper=gripper.name,
    )


def _validate_off_floaters(
    v: GraspValidator,
    mesh: trimesh.Trimesh,
    gripper: GripperSpec,
    object_from_grasp: np.ndarray,
    params: FloaterParams,
) -> ValidationResult:
    """``v.validate`` of the (n, 4, 4) candidates not on a floater; the others invalid with the
    reason "floater" (0 contacts, nan width), in input order."""
    n = len(object_from_grasp)
    if params.area_fraction == 0 or n == 0:
        return v.validate(object_from_grasp)
    lo, hi = gripper.closing_region()
    centre = object_from_grasp[:, :3, :3] @ (0.5 * (lo + hi)) + object_from_grasp[:, :3, 3]
    off = ~find_pieces(mesh, params).on_floater(centre)
    if off.all():
        return v.validate(object_from_grasp)
    checked = v.validate(object_from_grasp[off])
    valid = np.zeros(n, dtype=bool)
    reason = np.full(n, "floater", dtype="<U16")
    contacts = np.zeros((n, 2), dtype=np.int64)
    width = np.full(n, np.nan)
    valid[off], reason[off], contacts[off], width[off] = (
        checked.valid,
        checked.reason,
        checked.contacts,
        checked.width,
    )
    return ValidationResult(valid, reason, contacts, width, checked.timings)


def make_query_index(grasp_set: GraspSet, sqs: list[Superquadric]) -> NearestGraspIndex:
    """The in-memory structure that answers nearest-grasp queries (built once per grasp set)."""
    return NearestGraspIndex(grasp_set, sqs)
