"""The Table I protocol: every method on every object from every viewpoint, judged alike.

Per object (the paper's section V, as its evaluation code runs it):

1. the ground-truth mesh ``gt`` and the mesh the methods see, ``model``: the NeRF-like
   reconstruction of ``gt`` (``degrade.reconstruct_like_nerf``, variant "reconstructed"),
   the model builder's mesh of rendered views of ``gt`` (``built.build_from_views``, variant
   "built": known poses on a plain background, or pose-free in a textured room with
   ``BuildParams.capture == "room"``) or ``gt`` itself (variant "original");
2. ``n_views`` viewpoints on two hemispheres about the bounding-box centre, and the gripper
   pose of each (same origin as the camera, approach along the optical axis);
3. each method returns up to ``top_k`` grasps for that gripper pose:

   - **SuperQ-GRASP**: ``decompose(model)`` -> ``plan_grasps`` (validated on ``model``, the
     only mesh the robot has, with ``superq_validation``: on a model that is not the ground
     truth, ``RECONSTRUCTION_VALIDATION``'s averaged normals, narrower cone, wider
     clearance, doubled contact area and 3 mm shifted copies by default, and no finger
     below the floor the object stands on, ``superq_floor``) ->
     ``make_query_index`` -> the ``top_k`` nearest valid grasps;
   - **Sampler+Mesh**: the GPD-style sampler on a cloud sampled from all of ``model``, best
     ``top_k`` by its score. It does not depend on the viewpoint, so it runs once per object
     and every view judges the same grasps (only the chosen grasp differs);
   - **Sampler+Depth**: the sampler on the single-view cloud ray-cast from ``gt`` (a sensor
     sees the real object) at the Spot hand camera's intrinsics, hands approaching from the
     camera's side (within 90 degrees of the optical axis);

4. every returned grasp is judged by one ``GraspValidator`` on ``gt`` (with an SDF of ``gt``,
   so normals of polygon soups point outward); ``metrics.evaluate_view`` picks the valid
   grasp of least rotation and ``metrics.summarise`` gives mNum, mTD and mRD.

Everything is seeded from ``EvalConfig.seed`` and the object's name, so a run repeats.
"""

from __future__ import annotations

import logging
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..core.constants import DEFAULT_RESOLUTION
from ..core.errors import FailedPrecondition, SQGraspError
from ..core.grasp_validation import (
    RECONSTRUCTION_VALIDATION,
    GraspValidator,
    ValidationParams,
    level_floor,
)
from ..core.gripper import SPOT, GripperSpec
from ..core.metrics import chamfer_distance, sampled_volume_iou, volume_iou
from ..core.pipeline import (
    DecomposeParams,
    PlanParams,
    build_sdf,
    decompose,
    make_query_index,
    plan_grasps,
)
from ..core.sdf_grid import SDFGrid
from ..core.superquadric import Superquadric
from ..model_builder.quality import mesh_volume_iou
from .built import BuildParams, build_from_views
from .clouds import DEPTH_RANGE_M, depth_cloud, mesh_cloud
from .dataset import QUICK_OBJECTS, EvalObject, dataset_names, load_object
from .degrade import DegradeParams, reconstruct_like_nerf
from .metrics import Summary, ViewResult, evaluate_view, summarise
from .sampler import SamplerParams, sample_grasps
from .viewpoints import DEFAULT_RADIUS_M, Viewpoint, viewpoints

log = logging.getLogger(__name__)

METHODS: tuple[str, ...] = ("SuperQ-GRASP", "Sampler+Mesh", "Sampler+Depth")
VARIANTS: tuple[str, ...] = ("reconstructed", "built", "original")

Progress = Callable[[str], None]


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run.

    objects : dataset names or mesh files; ``scale`` [m per file unit] applies to files.
    n_views : viewpoints per object, half per hemisphere (the paper's 8).
    radius : inner hemisphere radius [m] (the reference's 1.6 m; outer 1.5x). Raised to
        ``0.5 * diagonal + 0.5`` for objects so large the camera would be inside them.
    resolution : SDF samples per axis for the decomposition and the judge's SDF.
    variant : "reconstructed" (NeRF-like degradation of gt, as the paper's NeRF meshes),
        "built" (the model builder run on rendered views of gt, ``build``) or "original"
        (the methods see gt).
    top_k : grasps each method returns per view (the paper's 50).
    cloud_points : surface samples of the Sampler+Mesh cloud before thinning (the reference's
        100k mesh points).
    weight_sweep : rotation weights [m/rad] SuperQ-GRASP's query is also run and judged with,
        view by view (how the default weight was chosen; ``full_config`` sets
        ``WEIGHT_SWEEP``).
    superq_validation : how SuperQ-GRASP validates on a reconstructed or built model (on the
        original it validates with the paper's ``ValidationParams()``, as the judge does):
        by default ``RECONSTRUCTION_VALIDATION`` (README, "Evaluation": what each of its
        settings changes); ``ValidationParams()`` validates a model as if it were exact.
    superq_floor : on a reconstructed or built model SuperQ-GRASP also refuses a gripper
        reaching below the floor the object stands on (``ValidationParams.floor_plane``): the
        floor the model builder found in a room capture, moved into the object's frame by the
        cameras' alignment, else a level floor at the ground truth's lowest z (a robot knows
        its ground plane, not the object's underside). Off on the original, where
        SuperQ-GRASP validates exactly as the judge does.
    """

    objects: tuple[str, ...]
    scale: float = 1.0
    n_views: int = 8
    radius: float = DEFAULT_RADIUS_M
    resolution: int = DEFAULT_RESOLUTION
    variant: str = "reconstructed"
    top_k: int = 50
    seed: int = 0
    gripper: GripperSpec = SPOT
    degrade: DegradeParams = field(default_factory=DegradeParams)
    build: BuildParams = field(default_factory=BuildParams)
    sampler: SamplerParams = field(default_factory=lambda: SamplerParams(n_samples=600))
    cloud_points: int = 100_000
    chamfer_samples: int = 20_000
    pictures: bool = True
    weight_sweep: tuple[float, ...] = ()
    superq_validation: ValidationParams = RECONSTRUCTION_VALIDATION
    superq_floor: bool = True

    def __post_init__(self) -> None:
        from ..core.errors import InvalidInput

        if not self.objects:
            raise InvalidInput("no objects to evaluate")
        if self.variant not in VARIANTS:
            raise InvalidInput(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InvalidInput(f"scale must be > 0 m per unit, got {self.scale}")
        if self.n_views < 2 or self.n_views % 2 or self.n_views > 192:
            raise InvalidInput(f"n_views must be even and in [2, 192], got {self.n_views}")
        if self.top_k < 1:
            raise InvalidInput(f"top_k must be >= 1, got {self.top_k}")
        if not all(np.isfinite(w) and w >= 0 for w in self.weight_sweep):
            raise InvalidInput(f"weight_sweep must be finite weights >= 0, got {self.weight_sweep}")
        if not isinstance(self.superq_validation, ValidationParams):
            raise InvalidInput(
                "superq_validation must be a ValidationParams, "
                f"got {type(self.superq_validation).__name__}"
            )
        if not isinstance(self.superq_floor, bool):
            raise InvalidInput(f"superq_floor must be True or False, got {self.superq_floor!r}")
        DecomposeParams(resolution=self.resolution)  # validates the resolution


#: Random points of the true volume IoU (standard error ~0.002 on a chair).
TRUE_IOU_POINTS = 300_000

#: Rotation weights [m/rad] of the full run's sweep (README, "Ranking").
WEIGHT_SWEEP: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0)

#: The built variant's settings in ``quick_config``: a coarse, short build (seconds per object).
QUICK_BUILD = BuildParams(n_views=12, width=64, resolution=32, iterations=60)


def full_config(objects: tuple[str, ...] | None = None, **overrides: object) -> EvalConfig:
    """The documented full run: every dataset object (or ``objects``), the paper's protocol."""
    overrides.setdefault("weight_sweep", WEIGHT_SWEEP)
    return EvalConfig(objects=tuple(objects or dataset_names()), **overrides)  # type: ignore[arg-type]


def quick_config(objects: tuple[str, ...] | None = None, **overrides: object) -> EvalConfig:
    """A small run for the test suite: 3 objects, 2 views, coarse grids, fewer samples."""
    base: dict[str, object] = {
        "n_views": 2,
        "resolution": 56,
        "degrade": DegradeParams(resolution=64),
        "build": QUICK_BUILD,
        "sampler": SamplerParams(n_samples=120),
        "cloud_points": 20_000,
        "chamfer_samples": 4_000,
    }
    base.update(overrides)
    return EvalConfig(objects=tuple(objects or QUICK_OBJECTS), **base)  # type: ignore[arg-type]


@dataclass
class MethodView:
    """What one method returned at one view, judged on the ground truth.

    object_from_grasp : (n, 4, 4) [m]; valid : (n,) bool; reason : (n,) str (the judge's).
    """

    object_from_grasp: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    result: ViewResult


@dataclass
class MethodResult:
    method: str
    views: list[MethodView]
    summary: Summary
    error: str = ""  # why the method produced nothing on this object, if it failed
    sweep: dict[float, Summary] = field(default_factory=dict)  # rotation weight -> summary

    @property
    def returned_mean(self) -> float:
        return float(np.mean([v.result.n_returned for v in self.views])) if self.views else 0.0


@dataclass
class Fidelity:
    """How well the SQs explain the object (the decomposition of ``model``).

    iou_model : volume IoU of the SQ union against the occupancy of the mesh it decomposed.
    iou_gt : the same against the ground truth's occupancy (both voxel IoUs on the SDF grid).
    true_iou_gt : volume IoU against the ground truth at random points (an SDF of it twice as
        fine, ``metrics.sampled_volume_iou``): independent of where the grid planes fall.
    chamfer_m : symmetric Chamfer distance [m] between the SQ union's surface and ``gt``.
    model_chamfer_m : the same between ``model`` and ``gt`` (0 for the original variant):
        how far the reconstruction (or the built model) itself is off.
    model_iou_gt : volume IoU of ``model`` against ``gt`` (``model_builder.quality``, 64^3;
        1 for the original variant).
    error : why there is no model (the build failed), else "".
    """

    n_sq: int = 0
    iou_model: float = float("nan")
    iou_gt: float = float("nan")
    true_iou_gt: float = float("nan")
    chamfer_m: float = float("nan")
    chamfer_pct: float = float("nan")  # of the gt bounding-box diagonal
    model_chamfer_m: float = float("nan")
    model_iou_gt: float = float("nan")
    # The built variant's capture (``built.BuildRecord``; empty / NaN for the others):
    # "plain" or "room", views captured and registered, how the object was isolated, where
    # the metric scale came from, the recovered cameras' RMS residual [m] after the alignment
    # and the similarity's scale factor.
    build_capture: str = ""
    build_views: int = 0
    registered: int = 0
    isolation: str = ""
    scale_source: str = ""
    align_rms_m: float = float("nan")
    align_scale: float = float("nan")
    # The floor SuperQ-GRASP's validation gets (``superq_floor``): from the build's own
    # isolation ("build", a room capture), else level at the ground truth's lowest z ("ground
    # truth"); "" on the original. floor_error_m : its height [m] above the true floor under
    # the object's centre; floor_tilt_deg : its normal's angle to z.
    floor_source: str = ""
    floor_error_m: float = float("nan")
    floor_tilt_deg: float = float("nan")
    floor_plane: tuple[float, float, float, float] | None = None
    candidates: int = 0
    candidates_valid: int = 0  # valid on ``model`` (SuperQ-GRASP's own check)
    error: str = ""


@dataclass
class ObjectResult:
    name: str
    category: str
    source: str
    variant: str
    faces: int  # ground-truth faces
    diagonal: float  # gt bounding-box diagonal [m]
    views: list[Viewpoint]
    methods: dict[str, MethodResult]
    fidelity: Fidelity
    seconds: dict[str, float]
    gt: trimesh.Trimesh = field(repr=False)
    superquadrics: list[Superquadric] = field(repr=False, default_factory=list)


def object_seed(seed: int, name: str) -> int:
    """A stable per-object seed (crc32 of the name, not Python's salted ``hash``)."""
    return int((seed * 1_000_003 + zlib.crc32(name.encode())) % (2**31 - 1))


def mesh_chamfer(a: trimesh.Trimesh, b: trimesh.Trimesh, n: int, seed: int) -> float:
    """Symmetric Chamfer distance [m] between two mesh surfaces (``n`` samples on each)."""
    rng = np.random.default_rng(seed)
    pa, _ = trimesh.sample.sample_surface(a, n, seed=rng)
    pb, _ = trimesh.sample.sample_surface(b, n, seed=rng)
    return float(0.5 * (cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean()))


class _Timer:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, stage: str, t0: float) -> float:
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - t0
        return now


def _no_grasps() -> MethodView:
    return MethodView(np.zeros((0, 4, 4)), np.zeros(0, bool), np.zeros(0, "<U9"), ViewResult(0, 0))


def _judge(judge: GraspValidator, view: Viewpoint, grasps: np.ndarray) -> MethodView:
    grasps = np.asarray(grasps, dtype=float).reshape(-1, 4, 4)
    if len(grasps) == 0:
        return _no_grasps()
    res = judge.validate(grasps)
    return MethodView(
        grasps, res.valid, res.reason, evaluate_view(view.object_from_gripper, grasps, res.valid)
    )


def _summarised(
    method: str, out: list[MethodView], error: str = "", sweep: dict[float, Summary] | None = None
) -> MethodResult:
    """The method's result from its per-view answers (error, sweep: as in MethodResult)."""
    return MethodResult(method, out, summarise([v.result for v in out]), error, sweep or {})


def _failed(method: str, views: list[Viewpoint], err: Exception) -> MethodResult:
    log.warning("%s failed: %s", method, err)
    empty = [_no_grasps() for _ in views]
    return _summarised(method, empty, error=f"{type(err).__name__}: {err}")


@dataclass(frozen=True)
class _Trial:
    """What every method's run on one object shares: the settings, the ground-truth judge,
    the viewpoints, the stage timer and the object's seed."""

    cfg: EvalConfig
    judge: GraspValidator
    views: list[Viewpoint]
    timer: _Timer
    seed: int


def _superq(
    trial: _Trial, model: trimesh.Trimesh, gt: trimesh.Trimesh, gt_sdf: SDFGrid, fid: Fidelity
) -> tuple[MethodResult, list[Superquadric]]:
    cfg, judge, views, timer, seed = trial.cfg, trial.judge, trial.views, trial.timer, trial.seed
    t = time.perf_counter()
    dec = decompose(model, DecomposeParams(resolution=cfg.resolution))
    for k, v in dec.seconds.items():
        timer.seconds[f"superq_{k}"] = v
    t = timer.add("superq_decompose_total", t)
    sqs = dec.superquadrics
    fid.n_sq, fid.iou_model = len(sqs), float(dec.iou)
    if sqs:
        fid.iou_gt = volume_iou(sqs, gt_sdf)
        fine = build_sdf(gt, DecomposeParams(resolution=min(2 * cfg.resolution, 512)))
        fid.true_iou_gt = sampled_volume_iou(sqs, fine, n=TRUE_IOU_POINTS, seed=seed)
        fid.chamfer_m = chamfer_distance(sqs, gt, n=cfg.chamfer_samples, seed=seed)
        t = timer.add("fidelity", t)
    plan = PlanParams(validation=superq_validation(cfg, floor_plane=fid.floor_plane))
    gs = plan_grasps(model, dec.sdf, sqs, cfg.gripper, plan)
    fid.candidates, fid.candidates_valid = len(gs.valid), int(np.count_nonzero(gs.valid))
    t = timer.add("superq_plan", t)
    index = make_query_index(gs, sqs)
    t = timer.add("superq_index", t)
    out = []
    for view in views:
        ans = index.query(view.object_from_gripper, k=cfg.top_k)
        t = timer.add("superq_query", t)
        out.append(_judge(judge, view, answer_poses(ans.grasps)))
        t = timer.add("judge", t)
    sweep = {}
    for w in cfg.weight_sweep:
        found = [index.query(v.object_from_gripper, k=cfg.top_k, rotation_weight=w) for v in views]
        sweep[w] = summarise(
            [
                _judge(judge, v, answer_poses(a.grasps)).result
                for v, a in zip(views, found, strict=True)
            ]
        )
    timer.add("weight_sweep", t)
    return _summarised(METHODS[0], out, sweep=sweep), sqs


def superq_validation(
    cfg: EvalConfig, floor_plane: tuple[float, float, float, float] | None = None
) -> ValidationParams:
    """SuperQ-GRASP's validation settings: ``cfg.superq_validation``, with ``floor_plane``
    (``ValidationParams.floor_plane``, object frame) when ``cfg.superq_floor`` and it is
    given, unless the methods see the ground truth itself (then the paper's, the judge's own)."""
    if cfg.variant == "original":
        return ValidationParams()
    if cfg.superq_floor and floor_plane is not None:
        return replace(cfg.superq_validation, floor_plane=floor_plane)
    return cfg.superq_validation


def answer_poses(grasps: list) -> np.ndarray:
    """(n, 4, 4) object_from_grasp of a query's answers."""
    return np.stack([g.object_from_grasp for g in grasps]) if grasps else np.zeros((0, 4, 4))


def _sampler_mesh(trial: _Trial, model: trimesh.Trimesh) -> MethodResult:
    cfg, timer, seed = trial.cfg, trial.timer, trial.seed
    t = time.perf_counter()
    cloud = mesh_cloud(model, n_points=cfg.cloud_points, seed=seed)
    t = timer.add("sampler_mesh_cloud", t)
    g = sample_grasps(cloud, cfg.gripper, cfg.sampler, seed=seed, top_k=cfg.top_k)
    t = timer.add("sampler_mesh_sample", t)
    out = []
    for view in trial.views:
        out.append(_judge(trial.judge, view, g.object_from_grasp))
        t = timer.add("judge", t)
    return _summarised(METHODS[1], out)


def _sampler_depth(trial: _Trial, gt: trimesh.Trimesh) -> MethodResult:
    cfg, timer = trial.cfg, trial.timer
    t = time.perf_counter()
    out = []
    for view in trial.views:
        cloud = depth_cloud(gt, view.object_from_camera, depth_range=DEPTH_RANGE_M)
        t = timer.add("sampler_depth_render", t)
        g = sample_grasps(
            cloud,
            cfg.gripper,
            cfg.sampler,
            seed=trial.seed + view.index,
            approach_towards=view.object_from_camera[:3, 2],
            max_approach_angle=np.pi / 2,
            top_k=cfg.top_k,
        )
        t = timer.add("sampler_depth_sample", t)
        out.append(_judge(trial.judge, view, g.object_from_grasp))
        t = timer.add("judge", t)
    return _summarised(METHODS[2], out)


def _model(
    cfg: EvalConfig, obj: EvalObject, seed: int, fid: Fidelity, timer: _Timer, say: Progress
) -> trimesh.Trimesh | None:
    """The mesh the methods see, with its fidelity against gt; None when the build failed."""
    gt = obj.mesh
    t = time.perf_counter()
    if cfg.variant == "original":
        fid.model_chamfer_m, fid.model_iou_gt = 0.0, 1.0
        return gt
    if cfg.variant == "reconstructed":
        model = reconstruct_like_nerf(gt, seed=seed, params=cfg.degrade)
        t = timer.add("degrade", t)
    else:
        say(
            f"{obj.name}: building a model from {cfg.build.n_views} rendered views "
            f"({cfg.build.capture} capture)"
        )
        fid.build_capture, fid.build_views = cfg.build.capture, cfg.build.n_views
        try:
            model, stages, record = build_from_views(gt, seed, cfg.build, name=obj.name)
        except SQGraspError as err:
            log.warning("%s: the model build failed: %s", obj.name, err)
            fid.error = f"build: {type(err).__name__}: {err}"
            timer.add("build", t)
            return None
        for k, v in stages.items():
            timer.seconds[f"build_{k}"] = v
        fid.registered, fid.isolation = record.registered, record.isolation
        fid.scale_source = record.scale_source
        fid.align_rms_m, fid.align_scale = record.align_rms_m, record.align_scale
        if record.floor_plane is not None:
            fid.floor_source, fid.floor_plane = "build", record.floor_plane
        t = timer.add("build", t)
    if fid.floor_plane is None:
        fid.floor_source, fid.floor_plane = "ground truth", level_floor(float(gt.bounds[0, 2]))
    normal, offset = np.asarray(fid.floor_plane[:3]), fid.floor_plane[3]
    centre = np.array([*gt.bounds.mean(axis=0)[:2], gt.bounds[0, 2]])
    # The floor plane's height along z above the true floor's point under the centre.
    fid.floor_error_m = -float(centre @ normal + offset) / float(normal[2])
    fid.floor_tilt_deg = float(np.degrees(np.arccos(np.clip(normal[2], -1.0, 1.0))))
    fid.model_chamfer_m = mesh_chamfer(model, gt, cfg.chamfer_samples, seed)
    fid.model_iou_gt = mesh_volume_iou(model, gt)
    timer.add("model_fidelity", t)
    return model


def object_views(cfg: EvalConfig, gt: trimesh.Trimesh, seed: int) -> list[Viewpoint]:
    """The object's seeded viewpoints: ``cfg.n_views`` around its bounding-box centre, the
    inner radius raised so that a large object's views stay outside it."""
    radius = max(cfg.radius, 0.5 * float(np.linalg.norm(gt.extents)) + 0.5)
    return viewpoints(gt.bounds.mean(axis=0), n_views=cfg.n_views, radius=radius, seed=seed)


def run_object(obj: EvalObject, cfg: EvalConfig, progress: Progress | None = None) -> ObjectResult:
    """Every method on one object from every viewpoint (see the module docstring)."""
    say = progress or (lambda _m: None)
    seed = object_seed(cfg.seed, obj.name)
    timer = _Timer()
    gt = obj.mesh
    fid = Fidelity()
    model = _model(cfg, obj, seed, fid, timer, say)
    t = time.perf_counter()
    diagonal = float(np.linalg.norm(gt.extents))
    views = object_views(cfg, gt, seed)
    t = timer.add("setup", t)
    gt_sdf = build_sdf(gt, DecomposeParams(resolution=cfg.resolution))
    judge = GraspValidator(gt, cfg.gripper, sdf=gt_sdf)
    timer.add("judge_setup", t)

    sqs: list[Superquadric] = []

    def need_model(what: str) -> trimesh.Trimesh:
        if model is None:
            raise FailedPrecondition(f"no model to {what} ({fid.error})")
        return model

    trial = _Trial(cfg, judge, views, timer, seed)

    def superq() -> MethodResult:
        result, found = _superq(trial, need_model("plan on"), gt, gt_sdf, fid)
        sqs.extend(found)
        return result

    runs: dict[str, Callable[[], MethodResult]] = {
        METHODS[0]: superq,
        METHODS[1]: lambda: _sampler_mesh(trial, need_model("sample")),
        METHODS[2]: lambda: _sampler_depth(trial, gt),
    }
    methods: dict[str, MethodResult] = {}
    for name, run_method in runs.items():
        say(f"{obj.name}: {name}")
        try:
            methods[name] = run_method()
        except SQGraspError as err:  # the method fails on every view, the others still run
            methods[name] = _failed(name, views, err)
    if np.isfinite(fid.chamfer_m):  # set by the SuperQ-GRASP run on the model
        fid.chamfer_pct = 100.0 * fid.chamfer_m / diagonal
    return ObjectResult(
        obj.name,
        obj.category,
        obj.source,
        cfg.variant,
        len(gt.faces),
        diagonal,
        views,
        methods,
        fid,
        timer.seconds,
        gt,
        sqs,
    )


def run(cfg: EvalConfig, progress: Progress | None = None) -> list[ObjectResult]:
    """Every object of ``cfg`` in order.

    All objects are loaded first (they are small), so a misspelt name or a missing file is
    refused before minutes of work rather than after.
    """
    objects = [load_object(name, scale=cfg.scale, seed=cfg.seed) for name in cfg.objects]
    results = []
    for name, obj in zip(cfg.objects, objects, strict=True):
        t0 = time.perf_counter()
        res = run_object(obj, cfg, progress)
        res.seconds["object_total"] = time.perf_counter() - t0
        log.info(
            "%s: %s",
            name,
            ", ".join(f"{m} mNum {r.summary.mNum:.1f}" for m, r in res.methods.items()),
        )
        results.append(res)
    return results
