"""Camera poses from images alone, with pycolmap (SIFT, exhaustive matching, incremental SfM).

COLMAP's reconstruction has an arbitrary frame and scale: the caller gives the metric scale
(``metres_per_unit``) from something it knows (a camera baseline, an object size).
"""

from __future__ import annotations

import logging
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from ..core.errors import FailedPrecondition, InvalidInput
from .camera import Intrinsics

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PoseEstimate:
    """world_from_camera (4, 4) per input image, None where SfM did not register it; the
    sparse points (m, 3) in the same frame; seconds per stage (extract, match, map)."""

    world_from_camera: list[NDArray[np.float64] | None]
    points: NDArray[np.float64]
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def registered(self) -> int:
        return sum(p is not None for p in self.world_from_camera)


@contextmanager
def quiet_colmap() -> Iterator[None]:
    """COLMAP logs every step at INFO through glog; keep warnings and errors only."""
    import pycolmap

    level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 1
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = level


def estimate_poses(
    images: list[NDArray[np.uint8]], intr: Intrinsics, seed: int = 0, max_seconds: int = 300
) -> PoseEstimate:
    """Camera poses of (h, w, 3) uint8 views taken with the pinhole camera ``intr``.

    SIFT on the CPU, exhaustive matching, incremental mapping with the intrinsics held
    fixed; the largest reconstruction is kept. Its frame and scale are COLMAP's (arbitrary).
    The views need texture that SIFT can match across views (a textured scene, not a
    plain-background object alone) and overlap between neighbours.

    Repeatable: the same images and seed give the same poses, bit for bit (one thread in
    every stage, the two-view RANSAC seeded), unless mapping runs into ``max_seconds``. With
    two threads in extraction and mapping and the RANSAC unseeded, a 60-view room capture's
    cameras moved by up to 3 mm between runs and the build after them changed with them; one
    thread costs nothing measurable here (27-28 s for that capture either way, 2 cores).

    Raises InvalidInput for fewer than 3 images or images of the wrong size, and
    FailedPrecondition when fewer than 3 images register.
    """
    import pycolmap  # heavy import, only when poses must be estimated

    if len(images) < 3:
        raise InvalidInput(f"pose estimation needs at least 3 images, got {len(images)}")
    for i, im in enumerate(images):
        if im.shape != (intr.height, intr.width, 3) or im.dtype != np.uint8:
            raise InvalidInput(
                f"image {i} is {im.shape} {im.dtype}; the intrinsics say "
                f"({intr.height}, {intr.width}, 3) uint8"
            )
    seconds: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="sqgrasp-sfm-") as tmp, quiet_colmap():
        pycolmap.set_random_seed(seed)
        root = Path(tmp)
        img_dir = root / "images"
        img_dir.mkdir()
        names = []
        for i, im in enumerate(images):
            name = f"{i:04d}.png"
            Image.fromarray(im).save(img_dir / name)
            names.append(name)
        db = root / "database.db"
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "PINHOLE"
        reader.camera_params = f"{intr.fx},{intr.fy},{intr.cx},{intr.cy}"
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.use_gpu = False
        extraction.num_threads = 1
        t0 = time.perf_counter()
        pycolmap.extract_features(
            db,
            img_dir,
            camera_mode=pycolmap.CameraMode.SINGLE,
            reader_options=reader,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
        t1 = time.perf_counter()
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = 1
        verification = pycolmap.TwoViewGeometryOptions()
        verification.ransac.random_seed = seed
        pycolmap.match_exhaustive(
            db,
            matching_options=matching,
            verification_options=verification,
            device=pycolmap.Device.cpu,
        )
        t2 = time.perf_counter()
        opts = pycolmap.IncrementalPipelineOptions()
        opts.random_seed = seed
        opts.num_threads = 1
        opts.max_runtime_seconds = max(1, int(max_seconds))
        opts.ba_refine_focal_length = False
        opts.ba_refine_principal_point = False
        opts.ba_refine_extra_params = False
        out = root / "sparse"
        out.mkdir()
        maps = pycolmap.incremental_mapping(db, img_dir, out, options=opts)
        seconds = {"extract": t1 - t0, "match": t2 - t1, "map": time.perf_counter() - t2}
        if not maps:
            raise FailedPrecondition(
                f"pose estimation failed: 0 of {len(images)} images registered "
                "(too little texture for SIFT or too little overlap between views)"
            )
        rec = max(maps.values(), key=lambda r: r.num_reg_images())
        poses: list[NDArray[np.float64] | None] = [None] * len(images)
        for image in rec.images.values():
            if not image.has_pose:
                continue
            m = np.eye(4)
            m[:3, :4] = image.cam_from_world().inverse().matrix()
            poses[names.index(image.name)] = m
        n_reg = sum(p is not None for p in poses)
        if n_reg < 3:
            raise FailedPrecondition(
                f"pose estimation failed: only {n_reg} of {len(images)} images registered "
                "(too little texture for SIFT or too little overlap between views)"
            )
        points = np.array([p.xyz for p in rec.points3D.values()], dtype=np.float64).reshape(-1, 3)
        log.info(
            "pycolmap registered %d/%d images, %d points in %s",
            n_reg,
            len(images),
            len(points),
            seconds,
        )
        return PoseEstimate(poses, points, seconds)


def similarity_transform(
    src: NDArray[np.float64],
    dst: NDArray[np.float64],
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares similarity (Umeyama 1991): scale s, rotation R (3, 3), translation t (3,)
    minimising sum |s R src_i + t - dst_i|^2 over (n, 3) point pairs, n >= 3 not collinear.
    """
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise InvalidInput(
            f"similarity_transform needs two (n>=3, 3) arrays, got {src.shape} and {dst.shape}"
        )
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float((xs**2).sum()) / len(src)
    if not var_s > 1e-18:
        raise InvalidInput("similarity_transform: the source points all coincide")
    u, sv, vt = np.linalg.svd(xd.T @ xs / len(src))
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:  # a reflection would fit better: forbid it
        sign[2, 2] = -1.0
    rot = u @ sign @ vt
    scale = float(np.trace(np.diag(sv) @ sign)) / var_s
    return scale, rot, mu_d - scale * rot @ mu_s


@dataclass(frozen=True)
class CameraAlignment:
    """The transform that takes recovered cameras onto known ones (``align_cameras``).

    to_known : (4, 4) known_from_recovered: rotation and translation, times ``scale`` when
        the alignment was asked to fit it (else the recovered frame's own scale is kept).
    scale : the least-squares similarity's scale factor (1 when the recovered frame's metric
        scale is right), reported either way. rms_m, max_m : camera-centre residuals after
        ``to_known`` [known units]. pairs : the views compared (registered in both).
    """

    to_known: NDArray[np.float64]
    scale: float
    rms_m: float
    max_m: float
    pairs: int


def align_cameras(
    recovered: list[NDArray[np.float64] | None],
    known: list[NDArray[np.float64] | None],
    fit_scale: bool = True,
) -> CameraAlignment:
    """The similarity (``fit_scale``) or the rigid motion (the recovered scale kept) that best
    maps the centres of the ``recovered`` world_from_camera (4, 4) poses onto those of the
    ``known`` ones, view by view (None: not registered; skipped). Umeyama's rotation either
    way. InvalidInput when fewer than 3 views have both."""
    both = [
        i for i, (p, q) in enumerate(zip(recovered, known, strict=True))
        if p is not None and q is not None
    ]  # fmt: skip
    if len(both) < 3:
        raise InvalidInput(f"align_cameras needs >= 3 views posed in both, got {len(both)}")
    src = np.array([recovered[i][:3, 3] for i in both])  # type: ignore[index]
    dst = np.array([known[i][:3, 3] for i in both])  # type: ignore[index]
    scale, rot, t = similarity_transform(src, dst)
    applied = scale if fit_scale else 1.0
    if not fit_scale:  # the rotation does not depend on the scale; the translation does
        t = dst.mean(axis=0) - rot @ src.mean(axis=0)
    residual = np.linalg.norm(applied * src @ rot.T + t - dst, axis=1)
    to_known = np.eye(4)
    to_known[:3, :3], to_known[:3, 3] = applied * rot, t
    return CameraAlignment(
        to_known, scale, float(np.sqrt(np.mean(residual**2))), float(residual.max()), len(both)
    )


def ransac_plane(
    points: NDArray[np.float64],
    tol: float,
    rng: np.random.Generator,
    tries: int,
    allowed: Callable[[NDArray[np.float64], NDArray[np.float64]], bool],
) -> NDArray[np.bool_] | None:
    """Inliers (m,) of the plane through three of the (m, 3) ``points`` (drawn ``tries``
    times from ``rng``) with the most points within ``tol`` of it, among the planes that
    ``allowed(unit normal (3,), a point on it (3,))``; None when none is."""
    best: NDArray[np.bool_] | None = None
    for _ in range(tries):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        if not allowed(n, a):
            continue
        inliers = np.abs((points - a) @ n) < tol
        if best is None or inliers.sum() > best.sum():
            best = inliers
    return best


def ground_plane(
    points: NDArray[np.float64], poses: list[NDArray[np.float64]], seed: int = 0
) -> tuple[NDArray[np.float64], float] | None:
    """The floor under the object, from the SfM points: unit normal n (3,) and offset d such
    that ``points @ n + d`` is the height above it (SfM units), the cameras above it.

    RANSAC (seeded) for the plane with the most points within 1 % of the points' spread,
    among the planes facing up (normal within 35 deg of the cameras' mean image-up, -y);
    refined by least squares on its inliers. None when no such plane holds a fifth of the
    points or some camera is below it.
    """
    if len(points) < 50 or not poses:
        return None
    rng = np.random.default_rng(seed)
    up = -np.mean([p[:3, 1] for p in poses], axis=0)
    up /= np.linalg.norm(up)
    spread = float(np.median(np.linalg.norm(points - np.median(points, axis=0), axis=1)))
    tol = 0.01 * spread
    best = ransac_plane(
        points, tol, rng, 400, lambda n, _a: abs(n @ up) >= np.cos(np.radians(35.0))
    )
    if best is None or best.sum() < 0.2 * len(points):
        return None
    on = points[best]
    centre = on.mean(axis=0)
    normal = np.linalg.svd(on - centre)[2][2]
    if normal @ up < 0:
        normal = -normal
    offset = -float(normal @ centre)
    cameras = np.array([p[:3, 3] for p in poses])
    if np.any(cameras @ normal + offset <= 0):
        return None
    return normal, offset
