"""Object pose from one camera image: SIFT matches to reference views of the model, then PnP.

The paper's step 4: the robot's camera image is registered against views of
the object model with known poses; matched reference pixels are lifted to 3-D points on the
model by the reference's depth, and a perspective-n-point solve gives the camera's pose in
the object frame. With the camera's pose in the world (from the robot's kinematics) that
places the object: ``world_from_object = world_from_camera @ camera_from_object``.

Departures from the reference code: SIFT (pycolmap, CPU) instead
of LoFTR (CUDA-only there), on the log of the grey level (``LOG_EPS``: a light from another
side than the references' scales a face's levels, which the log makes an offset), and, where
the grey level gives too few matches, on two log-opponent colour channels as well
(``colour_features``: a shading factor cancels out of them); matches are mutual nearest
neighbours with Lowe's ratio test, within one channel;
the matches of the best few references by match count go into one PnP (their 3-D points
are all in the object frame); PnP is pycolmap's LO-RANSAC with a non-linear refinement, and
its failure is reported (the reference ignores ``solvePnPRansac``'s flag); the 3-D points
come from each reference's depth (rendered, or ray-cast on the model once when the
reference is made), not from a ray cast per call.

Frames: every pose is ``a_from_b`` (4, 4), metres; cameras in the OpenCV convention
(x right, y down, z forward), pixel centres at +0.5 as in COLMAP and ``camera_rays``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..core.errors import FailedPrecondition, InvalidInput
from ..core.transforms import check_transform, rotation_angle
from ..model_builder.camera import Intrinsics, orbit_poses
from ..model_builder.poses import quiet_colmap
from ..model_builder.render import render

FloatArray = NDArray[np.float64]

RATIO = 0.8  # Lowe's ratio test on descriptor distances
MIN_INLIERS = 15  # fewer PnP inliers than this: the object is not considered found
MAX_ERROR_PX = 4.0  # RANSAC inlier threshold [px]
CANDIDATE_REFERENCES = 3  # the references with the most matches, pooled into one PnP
MAX_VIEW_TURN_DEG = 45.0  # a match's reference sees its point within this of the camera
# Fewer inliers than this from the best references: the pose is checked for ambiguity
# (a low view of a table gave 16 inliers on its 180-deg turn).
AMBIGUITY_BELOW = 40
# The grey level SIFT sees is log(grey + LOG_EPS) (grey in [0, 1]): a shading factor on a
# face then shifts its levels by a constant, which SIFT's gradients do not see, so a face
# turned from the light matches its reference lit from another side. LOG_EPS bounds the
# gain of the darkest levels (noise, 8-bit steps): 1 / LOG_EPS against the linear image's 1.
LOG_EPS = 0.02
# Without depth, a pose whose rotation is less certain than this is refused (pose_std); the
# noise taken is the inliers' RMS error, at least MIN_SIGMA_PX.
MAX_ROTATION_STD_DEG = 2.5
MIN_SIGMA_PX = 0.5
MAX_FEATURES = 2048  # SIFT keypoints per image (the largest-scale ones)
_MARGIN_PX = 24  # around a mask's box: beyond SIFT's descriptor windows at the scales that matter
NEAR_MARGIN_PX = 48  # around the grey keypoints' box (colour_features' near): the outline's
# keypoints may sit a scale inside the outline, and the descriptors need their window
_MAX_DEPTH_STEP = 0.02  # [m] a keypoint whose 3x3 depth neighbourhood spans more is on an edge


# Image channels SIFT runs on: a keypoint matches only keypoints of its own channel.
GREY = 0  # log grey level (_grey)
OPPONENT = (1, 2)  # log-opponent colours (log R - log G, log R + log G - 2 log B: _opponent)
# The opponent channels' range mapped to SIFT's [0, 1] (the texture's colours span about
# +-1 in log R - log G; a white or grey surface is 0.5).
OPPONENT_RANGE = 2.0


def _channels_of(channel: NDArray[np.int8], n: int, what: str) -> NDArray[np.int8]:
    """``channel`` (n,) int8, or GREY for all n keypoints when it is empty."""
    c = np.asarray(channel, dtype=np.int8)
    if c.size == 0:
        return np.full(n, GREY, dtype=np.int8)
    if c.shape != (n,):
        raise InvalidInput(f"{what} channel must be ({n},), got {c.shape}")
    return c


def _no_channel() -> NDArray[np.int8]:
    return np.zeros(0, dtype=np.int8)


@dataclass(frozen=True)
class Features:
    """SIFT keypoints (n, 2) [px] and unit descriptors (n, 128) float32 of one image, and
    each one's image channel (n,) int8 (``GREY``, ``OPPONENT``; default all grey)."""

    xy: NDArray[np.float64]
    descriptors: NDArray[np.float32]
    channel: NDArray[np.int8] = field(default_factory=_no_channel)

    def __post_init__(self) -> None:
        object.__setattr__(self, "channel", _channels_of(self.channel, len(self.xy), "feature"))

    def join(self, other: Features) -> Features:
        """These keypoints, then ``other``'s (another channel of the same image)."""
        return Features(
            np.concatenate([self.xy, other.xy]),
            np.concatenate([self.descriptors, other.descriptors]),
            np.concatenate([self.channel, other.channel]),
        )


@dataclass(frozen=True)
class LiftedView:
    """What matching and PnP use of a reference view: its keypoints that lie on the model,
    as object-frame points (n, 3) [m] with unit SIFT descriptors (n, 128) float32 and their
    image channel (n,) int8 (default all ``GREY``), and the view's ``object_from_camera``
    (4, 4)."""

    points: FloatArray
    descriptors: NDArray[np.float32]
    object_from_camera: FloatArray
    channel: NDArray[np.int8] = field(default_factory=_no_channel)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "channel", _channels_of(self.channel, len(self.points), "reference")
        )


@dataclass(frozen=True)
class ReferenceView:
    """A view of the object with its pose: image (h, w, 3) uint8, z-depth (h, w) [m] (0 where
    the object is not seen), ``object_from_camera`` (4, 4) and the camera."""

    rgb: NDArray[np.uint8]
    depth: FloatArray
    object_from_camera: FloatArray
    intrinsics: Intrinsics
    upsample: bool | None = None  # sift_features' choice; True: finer features, 4x the time
    features: Features = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _check_image(self.rgb, self.intrinsics, "reference image")
        if self.depth.shape != self.rgb.shape[:2] or not np.all(np.isfinite(self.depth)):
            raise InvalidInput(
                f"reference depth must be a finite {self.rgb.shape[:2]} array, got {self.depth.shape}"
            )
        object.__setattr__(
            self,
            "object_from_camera",
            check_transform(self.object_from_camera, name="reference object_from_camera"),
        )
        object.__setattr__(self, "features", _features_on_the_object(self))


@dataclass(frozen=True)
class ObjectPose:
    """The estimate: poses (4, 4) [m], the references whose matches were used (best first),
    the matches with a point on the model, the PnP inliers among them and their RMS
    reprojection error [px]."""

    world_from_object: FloatArray
    object_from_camera: FloatArray
    references: tuple[int, ...]
    matches: int
    inliers: int
    rms_error_px: float


def _check_image(rgb: NDArray[np.uint8], intr: Intrinsics, what: str) -> None:
    if not (
        isinstance(rgb, np.ndarray)
        and rgb.dtype == np.uint8
        and rgb.shape == (intr.height, intr.width, 3)
    ):
        shape = getattr(rgb, "shape", None)
        raise InvalidInput(
            f"{what} must be ({intr.height}, {intr.width}, 3) uint8 as its intrinsics say, "
            f"got {shape} {getattr(rgb, 'dtype', type(rgb).__name__)}"
        )


def sift_features(
    rgb: NDArray[np.uint8],
    max_features: int = MAX_FEATURES,
    mask: NDArray[np.bool_] | None = None,
    upsample: bool | None = None,
) -> Features:
    """SIFT (pycolmap, CPU) on the log grey image of (h, w, 3) uint8 ``rgb`` (``_grey``);
    with a (h, w) bool ``mask``, on the mask's box only, keeping the keypoints on the mask.

    From 640 px wide up, the first octave is the image itself, not its 2x upsampling
    (COLMAP's default): 4-5x less work, and the finest features it gives up are finer than
    a textured object's detail at hand-camera distances. Smaller images are upsampled, as
    their objects are a few dozen pixels across.
    """
    return _sift_channels(rgb, lambda crop: [(GREY, _grey(crop))], max_features, mask, upsample)


def colour_features(
    rgb: NDArray[np.uint8],
    mask: NDArray[np.bool_] | None = None,
    upsample: bool | None = None,
    near: FloatArray | None = None,
) -> Features:
    """SIFT as :func:`sift_features` does, on each of the two log-opponent colour channels of
    ``rgb`` (``_opponent``; channels ``OPPONENT``, ``MAX_FEATURES`` each). Without a mask,
    ``near`` (n, 2) [px] (the grey keypoints) bounds the search: their box and
    ``NEAR_MARGIN_PX`` around it.

    Why: the grey level mixes three colours into one, and neighbouring surfaces of different
    hues but alike in brightness (most of a randomly coloured texture: the grey level's
    spread is 0.67 of one channel's) leave it nearly flat. Two close, low views of a table
    (bench_locate seed 2) gave 8 and 2 PnP inliers on the grey level alone, 162 and 267
    with these two channels added. Being differences of logs, they do not see a shading
    factor."""
    box = None
    if mask is None and near is not None and len(near):
        # The object's outline has grey keypoints even where its colours are alike in
        # brightness (it stands out from what lies behind it): SIFT where they are, not on
        # the whole frame (a hand-camera view at 1.2-2.5 m leaves most of it to the
        # background; half the colour step's SIFT time on the bucket).
        lo, hi = np.floor(near.min(axis=0)), np.ceil(near.max(axis=0))
        h, w = rgb.shape[:2]
        box = (
            max(0, int(lo[1]) - NEAR_MARGIN_PX),
            min(h, int(hi[1]) + 1 + NEAR_MARGIN_PX),
            max(0, int(lo[0]) - NEAR_MARGIN_PX),
            min(w, int(hi[0]) + 1 + NEAR_MARGIN_PX),
        )

    def channels(crop: NDArray[np.uint8]) -> list[tuple[int, NDArray[np.float32]]]:
        o1, o2 = _opponent(crop)
        return [(OPPONENT[0], o1), (OPPONENT[1], o2)]

    return _sift_channels(rgb, channels, MAX_FEATURES, mask, upsample, box)


def _sift_channels(
    rgb: NDArray[np.uint8],
    images: Callable[[NDArray[np.uint8]], list[tuple[int, NDArray[np.float32]]]],
    max_features: int,
    mask: NDArray[np.bool_] | None,
    upsample: bool | None,
    box: tuple[int, int, int, int] | None = None,
) -> Features:
    """The keypoints of SIFT on each (channel, float32 image in [0, 1]) that ``images`` makes
    of a crop of ``rgb`` (the whole image, ``box`` (row0, row1, col0, col1), or the mask's
    box), joined, in ``rgb``'s pixels; with ``mask``, those on the mask only."""
    up = rgb.shape[1] < 640 if upsample is None else upsample
    if box is None:
        box = (0, rgb.shape[0], 0, rgb.shape[1])
    if mask is not None:  # SIFT on the mask's box only (a margin for the descriptors)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if not len(rows):
            return Features(np.zeros((0, 2)), np.zeros((0, 128), np.float32))
        h, w = mask.shape
        box = (
            max(0, rows[0] - _MARGIN_PX),
            min(h, rows[-1] + 1 + _MARGIN_PX),
            max(0, cols[0] - _MARGIN_PX),
            min(w, cols[-1] + 1 + _MARGIN_PX),
        )
    r0, r1, c0, c1 = box
    xys, descs, chans = [], [], []
    for channel, image in images(rgb[r0:r1, c0:c1]):
        xy, desc = _sift(np.ascontiguousarray(image), max_features, up)
        xy = xy + [c0, r0]
        if mask is not None:
            h, w = mask.shape
            keep = mask[
                np.clip(xy[:, 1].astype(int), 0, h - 1), np.clip(xy[:, 0].astype(int), 0, w - 1)
            ]
            xy, desc = xy[keep], desc[keep]
        xys.append(xy)
        descs.append(desc)
        chans.append(np.full(len(xy), channel, dtype=np.int8))
    return Features(np.concatenate(xys), np.concatenate(descs), np.concatenate(chans))


def _sift(
    image: NDArray[np.float32], max_features: int, upsample: bool
) -> tuple[FloatArray, NDArray[np.float32]]:
    """Keypoints (n, 2) [px] and unit descriptors (n, 128) of one (h, w) float32 image."""
    import pycolmap  # heavy import, only when poses are estimated

    opts = pycolmap.FeatureExtractionOptions()
    opts.use_gpu = False
    opts.num_threads = 1  # deterministic
    opts.sift.max_num_features = max_features
    opts.sift.first_octave = -1 if upsample else 0
    with quiet_colmap():
        kp, desc = pycolmap.Sift(opts, device=pycolmap.Device.cpu).extract(image)
    xy = np.asarray(kp[:, :2], dtype=np.float64).reshape(-1, 2)
    desc = np.asarray(desc, dtype=np.float32).reshape(-1, 128)
    norms = np.linalg.norm(desc, axis=1, keepdims=True)
    return xy, desc / np.maximum(norms, 1e-12)


def _grey(rgb: NDArray[np.uint8]) -> NDArray[np.float32]:
    """SIFT's (h, w) float32 image in [0, 1] of (h, w, 3) uint8 ``rgb``: the log of its grey
    level (``LOG_EPS``), rescaled so that black is 0 and white 1."""
    grey = (rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0
    lo, hi = np.log(LOG_EPS), np.log(1.0 + LOG_EPS)
    return np.ascontiguousarray((np.log(grey + LOG_EPS) - lo) / (hi - lo), dtype=np.float32)


def _opponent(rgb: NDArray[np.uint8]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The two log-opponent colour images (h, w) float32 in [0, 1] of (h, w, 3) uint8 ``rgb``:
    ``(log R - log G) / sqrt 2`` and ``(log R + log G - 2 log B) / sqrt 6`` (each level + LOG_EPS,
    as the grey level's), mapped from +-OPPONENT_RANGE; a grey pixel is 0.5 in both. A
    shading factor on a pixel adds the same log to R, G and B, so it drops out."""
    log = np.log(rgb.astype(np.float32) / 255.0 + LOG_EPS)
    r, g, b = log[..., 0], log[..., 1], log[..., 2]
    o1 = (r - g) / np.sqrt(2.0)
    o2 = (r + g - 2.0 * b) / np.sqrt(6.0)

    def unit(o: NDArray[np.float32]) -> NDArray[np.float32]:
        out = np.clip(0.5 + o / (2.0 * OPPONENT_RANGE), 0.0, 1.0)
        return np.ascontiguousarray(out, dtype=np.float32)

    return unit(o1), unit(o2)


def _features_on_the_object(view: ReferenceView) -> Features:
    """SIFT of the view on the object (depth > 0), grey and colour channels (a query uses
    the colour ones only when the grey level is not enough): only the object's box is
    searched, a fraction of the time for a view where the object fills part of the frame."""
    upsample = view.rgb.shape[1] < 640 if view.upsample is None else view.upsample
    on = view.depth > 0
    grey = sift_features(view.rgb, mask=on, upsample=upsample)
    return grey.join(colour_features(view.rgb, mask=on, upsample=upsample))


def match(
    a: Features | LiftedView, b: Features | LiftedView, ratio: float = RATIO
) -> NDArray[np.intp]:
    """(m, 2) index pairs (into a, into b): mutual nearest neighbours passing the ratio test,
    within each image channel (grey pairs first, then each colour channel's).

    The descriptors are unit vectors, so the nearest is the largest dot product (one matrix
    product, exact: the same pairs a k-d tree gives) and ``|a - b|^2 = 2 - 2 a.b``.
    """
    out = []
    for c in np.unique(a.channel):
        ia, ib = np.flatnonzero(a.channel == c), np.flatnonzero(b.channel == c)
        if len(ia) < 2 or len(ib) < 2:
            continue
        p = _mutual_ratio_pairs(a.descriptors[ia] @ b.descriptors[ib].T, ratio)
        out.append(np.stack([ia[p[:, 0]], ib[p[:, 1]]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 2), dtype=np.intp)


def _mutual_ratio_pairs(sim: NDArray[np.float32], ratio: float) -> NDArray[np.intp]:
    """:func:`match`'s pairs from the (na, nb) descriptor dot products (na, nb >= 2)."""
    rows = np.arange(len(sim))
    best = np.argmax(sim, axis=1)
    s1 = sim[rows, best]
    second = sim.copy()
    second[rows, best] = -np.inf
    s2 = second.max(axis=1)
    d1 = np.sqrt(np.maximum(2.0 - 2.0 * s1, 0.0))
    d2 = np.sqrt(np.maximum(2.0 - 2.0 * s2, 0.0))
    mutual = np.argmax(sim, axis=0)[best] == rows
    i = np.flatnonzero((d1 < ratio * d2) & mutual)
    return np.stack([i, best[i]], axis=1)


@dataclass(frozen=True)
class ChannelStack:
    """One image channel's descriptors of every view in one (n, 128) float32 matrix: view
    ``k``'s rows are ``offsets[k]:offsets[k + 1]``, and ``rows`` (n,) gives each row's index
    in its view's arrays."""

    descriptors: NDArray[np.float32]
    offsets: NDArray[np.intp]
    rows: NDArray[np.intp]


@dataclass(frozen=True)
class StackedDescriptors:
    """The references' descriptors, per image channel (:class:`ChannelStack`) for the
    ``n_views`` views: matching a query against every view is then one matrix product per
    channel the query has (one BLAS call instead of one per view: on a busy machine the
    per-call thread start-up of BLAS cost 40x the arithmetic)."""

    channels: dict[int, ChannelStack]
    n_views: int

    @classmethod
    def of(cls, views: list[LiftedView] | tuple[LiftedView, ...]) -> StackedDescriptors:
        present = np.unique(np.concatenate([v.channel for v in views] or [_no_channel()]))
        channels = {}
        for c in present.tolist():
            rows = [np.flatnonzero(v.channel == c) for v in views]
            offsets = np.zeros(len(views) + 1, dtype=np.intp)
            offsets[1:] = np.cumsum([len(r) for r in rows])
            desc = np.concatenate([v.descriptors[r] for v, r in zip(views, rows, strict=True)])
            channels[int(c)] = ChannelStack(
                np.ascontiguousarray(desc, dtype=np.float32),
                offsets,
                np.concatenate(rows).astype(np.intp),
            )
        return cls(channels, len(views))


def match_views(
    query: Features, stacked: StackedDescriptors, ratio: float = RATIO
) -> list[NDArray[np.intp]]:
    """:func:`match` of ``query`` with each view of ``stacked``: the same pairs, one product
    per channel."""
    found: list[list[NDArray[np.intp]]] = [[] for _ in range(stacked.n_views)]
    for c in np.unique(query.channel).tolist():
        block = stacked.channels.get(int(c))
        qi = np.flatnonzero(query.channel == c)
        if block is None or len(qi) < 2:
            continue
        sim = query.descriptors[qi] @ block.descriptors.T
        off = block.offsets
        for k in range(stacked.n_views):
            if off[k + 1] - off[k] >= 2:
                p = _mutual_ratio_pairs(sim[:, off[k] : off[k + 1]], ratio)
                found[k].append(np.stack([qi[p[:, 0]], block.rows[off[k] + p[:, 1]]], axis=1))
    empty = np.zeros((0, 2), dtype=np.intp)
    return [np.concatenate(f) if f else empty for f in found]


def lift(view: ReferenceView) -> LiftedView:
    """The view's keypoints that lie on the model (seen, not on a depth edge), with their
    object-frame points: what matching and PnP need of a reference."""
    xy = view.features.xy
    h, w = view.depth.shape
    col = np.clip(np.floor(xy[:, 0]).astype(int), 1, w - 2)
    row = np.clip(np.floor(xy[:, 1]).astype(int), 1, h - 2)
    patch = np.stack(
        [view.depth[row + dr, col + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1)], axis=1
    )
    z = view.depth[row, col]
    ok = (patch.min(axis=1) > 0) & (patch.max(axis=1) - patch.min(axis=1) < _MAX_DEPTH_STEP)
    k = view.intrinsics
    cam = np.stack([(xy[:, 0] - k.cx) / k.fx * z, (xy[:, 1] - k.cy) / k.fy * z, z], axis=1)
    obj = cam @ view.object_from_camera[:3, :3].T + view.object_from_camera[:3, 3]
    f = view.features
    return LiftedView(obj[ok], f.descriptors[ok], view.object_from_camera, f.channel[ok])


def _pnp(
    xy: FloatArray, xyz: FloatArray, intr: Intrinsics, max_error_px: float = MAX_ERROR_PX
) -> tuple[FloatArray, NDArray[np.bool_]] | None:
    """camera_from_object (4, 4) and the inlier mask, or None when PnP fails."""
    import pycolmap

    camera = pycolmap.Camera(
        model="PINHOLE",
        width=intr.width,
        height=intr.height,
        params=[intr.fx, intr.fy, intr.cx, intr.cy],
    )
    est = pycolmap.AbsolutePoseEstimationOptions()
    est.ransac.max_error = max_error_px
    est.ransac.random_seed = 0  # deterministic
    with quiet_colmap():
        out = pycolmap.estimate_and_refine_absolute_pose(xy, xyz, camera, est)
    if out is None:
        return None
    m = np.eye(4)
    m[:3, :4] = out["cam_from_world"].matrix()
    return m, np.asarray(out["inlier_mask"], dtype=bool)


@dataclass(frozen=True)
class PnPSolution:
    """``camera_from_object`` (4, 4) [m] from the matches of the references ``order`` (best
    first): ``matches`` on the model, ``inliers`` of them, their RMS reprojection error [px];
    ``xy`` (n, 2) and ``xyz`` (n, 3) are the inliers' pixels and object points."""

    camera_from_object: FloatArray
    order: tuple[int, ...]
    matches: int
    inliers: int
    rms_error_px: float
    xy: FloatArray
    xyz: FloatArray


def solve_pnp(
    query: Features,
    references: list[LiftedView],
    intr: Intrinsics,
    min_inliers: int = MIN_INLIERS,
    pool: int = CANDIDATE_REFERENCES,
    max_error_px: float = MAX_ERROR_PX,
    stacked: StackedDescriptors | None = None,
    pairs: list[NDArray[np.intp]] | None = None,
) -> PnPSolution:
    """Match ``query`` to every reference, pool the best ``pool`` references' matches (their
    3-D points are all in the object frame) into one PnP. ``stacked``: the references'
    :class:`StackedDescriptors`, made once for a reference set (else here, per call);
    ``pairs``: the matches themselves, when the caller has them (:func:`match_views` of
    ``query``, one (m, 2) array per reference).

    On a symmetric object some outliers agree on the turned pose: an inlier counts only when
    its reference saw its point from near this camera's direction (:func:`_seen_alike`), and
    a pose with fewer than ``AMBIGUITY_BELOW`` inliers is kept only when the matches it
    leaves out agree on no other pose with half as many inliers (:func:`_ambiguous`).

    Raises FailedPrecondition "no reliable pose: N inliers ..." when fewer than
    ``min_inliers`` matches agree on one pose within ``max_error_px`` (the object is not
    in the image, or not this object), or when a pose on few inliers is ambiguous.
    """
    if not references:
        raise InvalidInput("object pose estimation needs at least one reference view")
    if not (isinstance(pool, int) and pool >= 1):
        raise InvalidInput(f"pool must be an integer >= 1, got {pool!r}")
    if pairs is None:
        if stacked is None:
            stacked = StackedDescriptors.of(references)
        elif stacked.n_views != len(references):
            raise InvalidInput("the stacked descriptors are not those of the references")
        pairs = match_views(query, stacked)
    elif len(pairs) != len(references):
        raise InvalidInput("the matches are not those of the references")
    by_matches = sorted(range(len(references)), key=lambda i: (-len(pairs[i]), i))
    order = by_matches[:pool]
    # A query keypoint matched in several references counts once per match: RANSAC
    # keeps the consistent ones.
    xy = np.concatenate([query.xy[pairs[r][:, 0]] for r in order])
    xyz = np.concatenate([references[r].points[pairs[r][:, 1]] for r in order])
    source = np.concatenate([np.full(len(pairs[r]), r) for r in order])
    enough = len(xy) >= max(min_inliers, 4)
    solved = _seen_pnp(xy, xyz, intr, max_error_px, (source, references)) if enough else None
    n_in = 0 if solved is None else int(np.count_nonzero(solved[1]))
    counts = ", ".join(str(len(pairs[i])) for i in order)
    if solved is None or n_in < min_inliers:
        raise FailedPrecondition(
            f"no reliable pose: {n_in} inliers, at least {min_inliers} needed (the best "
            f"references gave {counts} SIFT matches of {len(query.xy)} keypoints): the "
            f"object is not in view, or not this object"
        )
    camera_from_object, inl = solved
    if n_in < AMBIGUITY_BELOW:
        rival = _ambiguous(
            camera_from_object, inl, xy, xyz, intr, max_error_px, (source, references)
        )
        if rival is not None:
            raise FailedPrecondition(
                f"no reliable pose: {n_in} inliers from the best {len(order)} references, but "
                f"{rival} of the other matches agree on another pose (a symmetric object "
                f"or a repeated pattern)"
            )
    rms = reprojection_rms(camera_from_object, xy[inl], xyz[inl], intr)
    return PnPSolution(camera_from_object, tuple(order), len(xy), n_in, rms, xy[inl], xyz[inl])


def _seen_alike(
    camera_from_object: FloatArray,
    xyz: FloatArray,
    source: NDArray[np.intp],
    references: list[LiftedView],
) -> NDArray[np.bool_]:
    """(n,) bool: the matches whose reference camera looks at the point ``xyz`` (n, 3, object
    frame) from within ``MAX_VIEW_TURN_DEG`` of the direction this camera does."""
    here = np.linalg.inv(camera_from_object)[:3, 3]
    there = np.stack([references[r].object_from_camera[:3, 3] for r in source])
    a, b = here - xyz, there - xyz
    cos = np.einsum("ij,ij->i", a, b) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12
    )
    return cos >= np.cos(np.radians(MAX_VIEW_TURN_DEG))


def _seen_pnp(
    xy: FloatArray,
    xyz: FloatArray,
    intr: Intrinsics,
    max_error_px: float,
    seen: tuple[NDArray[np.intp], list[LiftedView]] | None,
) -> tuple[FloatArray, NDArray[np.bool_]] | None:
    """``_pnp``, its inliers kept only where the match's reference sees the point alike
    (``seen``: the matches' references (n,) and the reference views; :func:`_seen_alike`):
    a point matched in a reference that sees the object from far around (over
    MAX_VIEW_TURN_DEG from this camera) cannot be seen here. None when PnP finds no pose."""
    solved = _pnp(xy, xyz, intr, max_error_px)
    if solved is None or seen is None:
        return solved
    source, references = seen
    return solved[0], solved[1] & _seen_alike(solved[0], xyz, source, references)


def _ambiguous(
    camera_from_object: FloatArray,
    inliers: NDArray[np.bool_],
    xy: FloatArray,
    xyz: FloatArray,
    intr: Intrinsics,
    max_error_px: float,
    seen: tuple[NDArray[np.intp], list[LiftedView]] | None = None,
) -> int | None:
    """The inlier count of another pose (over 10 deg or 10 % of the distance away) that
    the matches outside ``inliers`` agree on with at least half as many inliers, else None.

    ``seen``: the matches' references (n,) and the reference views: the other pose's
    inliers count only when seen alike from it (:func:`_seen_alike`), as the pose's own do
    (without it, a table's correct low-view pose with 29 inliers was refused for its
    180-deg turn, whose 15 inliers came from references on the near side)."""
    rest = ~inliers
    n_in = int(np.count_nonzero(inliers))
    if np.count_nonzero(rest) < max(4, n_in // 2):
        return None
    rest_seen = None if seen is None else (seen[0][rest], seen[1])
    other = _seen_pnp(xy[rest], xyz[rest], intr, max_error_px, rest_seen)
    if other is None:
        return None
    n_other = int(np.count_nonzero(other[1]))
    if 2 * n_other < n_in:
        return None
    a, b = camera_from_object, other[0]
    turn = np.degrees(rotation_angle(a[:3, :3].T @ b[:3, :3]))
    shift = np.linalg.norm(a[:3, 3] - b[:3, 3]) / max(float(np.linalg.norm(a[:3, 3])), 1e-9)
    return n_other if turn > 10.0 or shift > 0.1 else None


def pose_std(
    camera_from_object: FloatArray, xyz: FloatArray, intr: Intrinsics, rms_px: float
) -> tuple[float, float]:
    """The PnP pose's standard deviations, rotation [deg] and translation [m], from its
    inliers' object points ``xyz`` (n, 3) [m]: the Gauss-Newton covariance
    ``(J^T J)^-1 sigma^2`` of the reprojection (J by finite differences of a small motion of
    the camera, (2n, 6)), sigma the inliers' RMS error ``rms_px`` [px], at least
    ``MIN_SIGMA_PX`` (a pose that fits its few points exactly is not exact)."""
    base = _project(camera_from_object, xyz, intr).ravel()
    jac = np.zeros((base.size, 6))
    h = 1e-6
    for k in range(6):
        step = np.zeros(6)
        step[k] = h
        motion = np.eye(4)
        motion[:3, :3] = Rotation.from_rotvec(step[:3]).as_matrix()
        motion[:3, 3] = step[3:]
        jac[:, k] = (_project(motion @ camera_from_object, xyz, intr).ravel() - base) / h
    normal = jac.T @ jac
    if np.linalg.cond(normal) > 1e12:
        return float("inf"), float("inf")
    cov = np.linalg.inv(normal) * max(rms_px, MIN_SIGMA_PX) ** 2
    return float(np.degrees(np.sqrt(np.trace(cov[:3, :3])))), float(np.sqrt(np.trace(cov[3:, 3:])))


def check_rotation_certain(sol: PnPSolution, intr: Intrinsics) -> None:
    """Raise FailedPrecondition when the PnP pose's rotation is less certain than
    ``MAX_ROTATION_STD_DEG`` (:func:`pose_std`): its inliers are few, bunched, or near a
    line. Held-out low views (seed 2 of bench_locate) gave two such poses, 21 and 23 deg
    off, with 2.9 and 10.7 deg; the 46 correct ones of those two objects at most 1.8 deg."""
    rot_std, _ = pose_std(sol.camera_from_object, sol.xyz, intr, sol.rms_error_px)
    if rot_std > MAX_ROTATION_STD_DEG:
        raise FailedPrecondition(
            f"no reliable pose: its {sol.inliers} inliers leave the rotation uncertain by "
            f"{rot_std:.1f} deg (at most {MAX_ROTATION_STD_DEG:.1f} deg): they cover too "
            f"little of the object; a depth image would settle it"
        )


def _project(camera_from_object: FloatArray, xyz: FloatArray, intr: Intrinsics) -> FloatArray:
    """Pixels (n, 2) of the object points ``xyz`` (n, 3) [m]."""
    cam = xyz @ camera_from_object[:3, :3].T + camera_from_object[:3, 3]
    return np.stack(
        [intr.fx * cam[:, 0] / cam[:, 2] + intr.cx, intr.fy * cam[:, 1] / cam[:, 2] + intr.cy],
        axis=1,
    )


def reprojection_rms(
    camera_from_object: FloatArray, xy: FloatArray, xyz: FloatArray, intr: Intrinsics
) -> float:
    """RMS distance [px] between pixels ``xy`` (n, 2) and the projections of ``xyz`` (n, 3)."""
    proj = _project(camera_from_object, xyz, intr)
    return float(np.sqrt(np.mean(np.sum((proj - xy) ** 2, axis=1))))


def estimate_object_pose(
    rgb: NDArray[np.uint8],
    intr: Intrinsics,
    world_from_camera: FloatArray,
    references: list[ReferenceView],
    min_inliers: int = MIN_INLIERS,
    pool: int = CANDIDATE_REFERENCES,
) -> ObjectPose:
    """Pose of the object in the world from one image (module docstring).

    Parameters
    ----------
    rgb : (h, w, 3) uint8 image from the robot's camera ``intr``.
    world_from_camera : (4, 4) that camera's pose in the world [m] (OpenCV axes).
    references : views of the object model with their poses (:func:`render_references`).
    pool : how many of the best-matching references pool their matches (1: the closest
        reference alone, as the paper's code does).

    Raises InvalidInput for a bad image, pose or empty reference list, and FailedPrecondition
    when no reference gives ``min_inliers`` PnP inliers (the object is not found).
    """
    _check_image(rgb, intr, "image")
    world_from_camera = check_transform(world_from_camera, name="world_from_camera")
    if not references:
        raise InvalidInput("object pose estimation needs at least one reference view")
    sol = solve_pnp(sift_features(rgb), [lift(r) for r in references], intr, min_inliers, pool)
    return ObjectPose(
        world_from_camera @ sol.camera_from_object,
        np.linalg.inv(sol.camera_from_object),
        sol.order,
        sol.matches,
        sol.inliers,
        sol.rms_error_px,
    )


def render_references(
    mesh: trimesh.Trimesh,
    intr: Intrinsics,
    n: int = 24,
    distance: float | None = None,
    elevations_deg: tuple[float, ...] = (15.0, 40.0),
    cell: float | None = None,
) -> list[ReferenceView]:
    """``n`` reference views of the object mesh (object frame, metres) on orbits about its
    centre at ``distance`` (default 2.5 x its largest extent), with the renderer's
    procedural texture (``model_builder.render``) — the appearance of a model built from
    images would be the images themselves (:class:`ReferenceView` takes any)."""
    centre = mesh.bounds.mean(axis=0)
    radius = distance or 2.5 * float(mesh.extents.max())
    out = []
    for pose in orbit_poses(n, radius, elevations_deg, target=centre):
        rgb, depth = render(mesh, intr, pose, cell=cell)
        out.append(ReferenceView(rgb, depth, pose, intr))
    return out


def reference_from_image(
    mesh: trimesh.Trimesh, rgb: NDArray[np.uint8], intr: Intrinsics, object_from_camera: FloatArray
) -> ReferenceView:
    """A reference from a real photo of the object with its pose in the model's frame (e.g.
    a model-building image and its pose): the depth is ray-cast on the model mesh."""
    _, depth = render(mesh, intr, check_transform(object_from_camera, name="object_from_camera"))
    return ReferenceView(rgb, depth, object_from_camera, intr)


def references_from_views(
    mesh: trimesh.Trimesh,
    names: list[str],
    data: list[bytes],
    object_from_camera: list[FloatArray | None],
    intr: Intrinsics,
) -> list[ReferenceView]:
    """References from a built model's own views (``Engine.model_views``): each encoded image
    with a pose becomes a :func:`reference_from_image` on the model mesh."""
    from ..model_builder.build import ImageInput, decode_image

    out = [
        reference_from_image(mesh, decode_image(ImageInput(name, blob), intr), intr, pose)
        for name, blob, pose in zip(names, data, object_from_camera, strict=True)
        if pose is not None
    ]  # a view whose pose the structure-from-motion did not recover
    if not out:
        raise FailedPrecondition("the model has no view with a pose to use as a reference")
    return out
