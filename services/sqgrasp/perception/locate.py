"""Locate a stored object in one camera image: SIFT + PnP against its references, then, with a
depth image, point-to-plane ICP against the mesh and a check that the pose explains the depth.

The colour step (``object_pose.solve_pnp``) gives ``camera_from_object`` with its PnP
inliers and reprojection error, or refuses ("no reliable pose: 7 inliers ..."): on the grey
level's SIFT keypoints first, and with those of two colour channels added when that gives
fewer than ``object_pose.AMBIGUITY_BELOW`` inliers or none (``colour_features``); without
depth it also refuses a pose whose rotation its inliers leave uncertain by more than
``object_pose.MAX_ROTATION_STD_DEG`` (``check_rotation_certain``), after trying a grey
pose it refuses again with the colour channels added.
With depth, the object's points in the depth image (inside the mask, if any, and within the
object's bounding sphere at that pose) are aligned to the mesh's surface samples; the
refined pose is kept only when

- at least ``MIN_DEPTH_INLIER_FRACTION`` of those points lie within ``DEPTH_INLIER_M`` of
  the surface (the depth agrees with the model), not counting the points in front of the
  model (an occluder between the camera and the object says nothing against the pose:
  nearer than the model's surface at that pixel, or than its nearest point, by more than
  ``SEE_THROUGH_M``), and
- at least ``MIN_EXPLAINED_FRACTION`` of the model's camera-facing surface samples that
  fall in the image are not seen *through*: the depth there is no further than the model
  (an occluder in front is fine; background where the model should be is not),

otherwise it is refused with both figures. Depth is z along the optical axis [m], 0 where
the sensor has no reading (Spot's hand depth image: uint16 millimetres).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..core.errors import FailedPrecondition, InvalidInput
from ..core.transforms import check_transform
from ..model_builder.camera import Intrinsics
from .object_pose import (
    AMBIGUITY_BELOW,
    MIN_INLIERS,
    Features,
    PnPSolution,
    _check_image,
    check_rotation_certain,
    colour_features,
    match_views,
    reprojection_rms,
    sift_features,
    solve_pnp,
)
from .references import ReferenceSet

FloatArray = NDArray[np.float64]

DEPTH_INLIER_M = 0.015  # a depth point this near a surface sample is explained (~1 cm spacing)
MIN_DEPTH_INLIER_FRACTION = 0.6
MIN_EXPLAINED_FRACTION = 0.8
SEE_THROUGH_M = 0.03  # depth this far behind the model's surface sees through it
# Points nearer than the model by more than this at the colour pose are occluders (wide: that
# pose may be centimetres off along the optical axis); after ICP, SEE_THROUGH_M.
PRE_OCCLUDER_M = 0.1
OCCLUDER_BLOCK_PX = 8
# ICP's further starts when the first is not confirmed: the colour pose moved along the line
# of sight [m] (+: away from the camera), nearest first.
RAY_SHIFTS_M = (0.04, -0.04, 0.08, -0.08)
MAX_DEPTH_POINTS = 3000  # ICP subsample (every k-th point: deterministic)
MIN_DEPTH_POINTS = 50
# ICP pair-rejection distances [m], one per iteration: wide first (the PnP pose may be off
# by centimetres along the optical axis), then tight.
ICP_SCHEDULE = (0.06, 0.04, 0.03, 0.02, 0.015, 0.01, 0.01, 0.01, 0.01, 0.01)


@dataclass(frozen=True)
class Located:
    """The object's pose and its confidence.

    world_from_object, object_from_camera : (4, 4) [m].
    matches, inliers, reprojection_error_px : of the PnP (at the image's own scale).
    depth_refined : whether ICP on the depth image gave the final pose; then
    depth_inlier_fraction, explained_fraction (module docstring) and depth_rms_m (the
    inliers' point-to-plane RMS) describe it (NaN without depth).
    references : indices of the reference views used, best first. seconds: wall time.
    """

    world_from_object: FloatArray
    object_from_camera: FloatArray
    matches: int
    inliers: int
    reprojection_error_px: float
    depth_refined: bool
    depth_inlier_fraction: float
    explained_fraction: float
    depth_rms_m: float
    references: tuple[int, ...]
    seconds: float


def _check_depth(depth: FloatArray, intr: Intrinsics) -> FloatArray:
    d = np.asarray(depth, dtype=np.float64)
    if d.shape != (intr.height, intr.width) or not np.all(np.isfinite(d)) or (d < 0).any():
        raise InvalidInput(
            f"depth must be a finite, non-negative ({intr.height}, {intr.width}) image [m] "
            f"as the intrinsics say, got shape {d.shape}"
        )
    return d


def _check_mask(mask: NDArray[np.bool_], intr: Intrinsics) -> NDArray[np.bool_]:
    m = np.asarray(mask)
    if m.shape != (intr.height, intr.width):
        raise InvalidInput(
            f"mask must be ({intr.height}, {intr.width}) as the intrinsics say, got {m.shape}"
        )
    if not m.any():
        raise InvalidInput("mask is empty: it must mark where the object may be")
    return m.astype(bool)


def locate(
    rgb: NDArray[np.uint8],
    intr: Intrinsics,
    world_from_camera: FloatArray,
    refs: ReferenceSet,
    depth: FloatArray | None = None,
    mask: NDArray[np.bool_] | None = None,
    min_inliers: int = MIN_INLIERS,
) -> Located:
    """``world_from_object`` of the object ``refs`` describe, from one image (module docstring).

    Parameters
    ----------
    rgb : (h, w, 3) uint8 from the camera ``intr`` at ``world_from_camera`` (4, 4) [m],
        OpenCV axes.
    depth : optional (h, w) z-depth [m] registered to ``rgb`` (0: no reading).
    mask : optional (h, w) bool, True where the object may be.

    Raises InvalidInput for malformed input and FailedPrecondition, with the figures, when no
    reliable pose is found.
    """
    t0 = time.perf_counter()
    _check_image(rgb, intr, "image")
    world_from_camera = check_transform(world_from_camera, name="world_from_camera")
    depth = None if depth is None else _check_depth(depth, intr)
    mask = None if mask is None else _check_mask(mask, intr)
    views = list(refs.views)
    stacked = refs.stacked
    grey = sift_features(rgb, mask=mask)
    grey_pairs = match_views(grey, stacked)
    with_colour = False
    try:
        sol: PnPSolution | None = solve_pnp(
            grey, views, intr, min_inliers, stacked=stacked, pairs=grey_pairs
        )
    except FailedPrecondition:
        sol = None
    if sol is None or sol.inliers < AMBIGUITY_BELOW:
        # Too few grey matches, or a pose on few inliers (a wrong, 180-deg turned table pose
        # had 22): the colour channels' keypoints join the grey ones, and their pose is the
        # answer, or their refusal. No further try: the upsampled image with the wider pool
        # of references, an earlier last resort, gave no true pose in bench_locate's seeds
        # 1-4 once the colour channels were in, and the only wrong-object poses (chair6
        # seen as chair2, 15-16 inliers).
        sol, with_colour = _with_colour(rgb, mask, grey, grey_pairs, refs, intr, min_inliers), True
    camera_from_object = sol.camera_from_object
    fractions = (float("nan"),) * 3
    if depth is None:
        # Colour alone: an uncertain rotation is refused. With depth, ICP and the depth
        # checks judge the pose (they corrected both poses this check refuses in the bench).
        try:
            check_rotation_certain(sol, intr)
        except FailedPrecondition:
            if with_colour:
                raise
            # A grey pose on enough inliers, but bunched (chair2, bench_locate seed 4: 90
            # inliers, rotation 2.7 deg uncertain): the colour keypoints may cover more of
            # the object. Their pose passes the same checks, or its refusal is the answer.
            sol = _with_colour(rgb, mask, grey, grey_pairs, refs, intr, min_inliers)
            check_rotation_certain(sol, intr)
            camera_from_object = sol.camera_from_object
    else:
        camera_from_object, fractions = refine_with_depth(
            sol.camera_from_object, depth, intr, refs, mask
        )
    rms_px = reprojection_rms(camera_from_object, sol.xy, sol.xyz, intr)
    return Located(
        world_from_camera @ camera_from_object,
        np.linalg.inv(camera_from_object),
        sol.matches,
        sol.inliers,
        rms_px,
        depth is not None,
        fractions[0],
        fractions[1],
        fractions[2],
        sol.order,
        time.perf_counter() - t0,
    )


def _with_colour(
    rgb: NDArray[np.uint8],
    mask: NDArray[np.bool_] | None,
    grey: Features,
    grey_pairs: list[NDArray[np.intp]],
    refs: ReferenceSet,
    intr: Intrinsics,
    min_inliers: int,
) -> PnPSolution:
    """``solve_pnp`` on the grey keypoints ``grey`` and the colour channels' of ``rgb``
    (``colour_features``) together: 2 more SIFT passes, so only when the grey level is not
    enough. The grey matches ``grey_pairs`` are reused (the same pairs ``match_views``
    would give the joined keypoints: grey first, then each colour channel's)."""
    colour = colour_features(rgb, mask=mask, near=grey.xy)
    shift = np.array([len(grey.xy), 0], dtype=np.intp)  # colour keypoints follow the grey
    pairs = [
        np.concatenate([g, c + shift])
        for g, c in zip(grey_pairs, match_views(colour, refs.stacked), strict=True)
    ]
    return solve_pnp(
        grey.join(colour), list(refs.views), intr, min_inliers, stacked=refs.stacked, pairs=pairs
    )


def _depth_points(
    depth: FloatArray,
    intr: Intrinsics,
    mask: NDArray[np.bool_] | None,
    centre_cam: FloatArray,
    radius: float,
) -> FloatArray:
    """Camera-frame points (n, 3) [m] of the depth pixels (in the mask, if any) within
    ``radius`` [m] of ``centre_cam`` (3,), in row-major order."""
    sel = depth > 0 if mask is None else (depth > 0) & mask
    v, u = np.nonzero(sel)
    z = depth[v, u]
    pts = np.stack([(u + 0.5 - intr.cx) / intr.fx * z, (v + 0.5 - intr.cy) / intr.fy * z, z], 1)
    return pts[np.linalg.norm(pts - centre_cam, axis=1) < radius]


def _model_depth(
    camera_from_object: FloatArray, intr: Intrinsics, refs: ReferenceSet
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """The surface samples' camera-frame z [m] and pixels (u, v), those in front of the
    camera and inside the image."""
    r, t = camera_from_object[:3, :3], camera_from_object[:3, 3]
    p = refs.surface_points @ r.T + t
    p = p[p[:, 2] > 0.05]
    u = np.floor(intr.fx * p[:, 0] / p[:, 2] + intr.cx).astype(np.intp)
    v = np.floor(intr.fy * p[:, 1] / p[:, 2] + intr.cy).astype(np.intp)
    inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    return u[inside], v[inside], p[inside, 2]


def _in_front(
    pts: FloatArray,
    camera_from_object: FloatArray,
    intr: Intrinsics,
    refs: ReferenceSet,
    margin: float,
) -> NDArray[np.bool_]:
    """(n,) bool: the camera-frame points ``pts`` (n, 3) [m] nearer than the model at
    ``camera_from_object`` by more than ``margin`` [m] — nearer than its nearest point, or
    than its surface in the same ``OCCLUDER_BLOCK_PX`` block of the image (the surface
    samples are too sparse for a per-pixel depth; a block's nearest sample stands for it)."""
    u, v, z = _model_depth(camera_from_object, intr, refs)
    if not len(z):
        return np.zeros(len(pts), dtype=bool)
    b = OCCLUDER_BLOCK_PX
    bw, bh = -(-intr.width // b), -(-intr.height // b)
    nearest = np.full(bw * bh, np.inf)
    np.minimum.at(nearest, (v // b) * bw + u // b, z)
    pu = np.clip(
        np.floor(intr.fx * pts[:, 0] / pts[:, 2] + intr.cx).astype(np.intp), 0, intr.width - 1
    )
    pv = np.clip(
        np.floor(intr.fy * pts[:, 1] / pts[:, 2] + intr.cy).astype(np.intp), 0, intr.height - 1
    )
    model_z = nearest[(pv // b) * bw + pu // b]  # inf: no sample in that block
    return (pts[:, 2] < z.min() - margin) | (np.isfinite(model_z) & (pts[:, 2] < model_z - margin))


def refine_with_depth(
    camera_from_object: FloatArray,
    depth: FloatArray,
    intr: Intrinsics,
    refs: ReferenceSet,
    mask: NDArray[np.bool_] | None = None,
) -> tuple[FloatArray, tuple[float, float, float]]:
    """Point-to-plane ICP of the depth points onto the mesh's surface samples, from
    ``camera_from_object`` (4, 4); returns the refined pose and (inlier fraction, explained
    fraction, inlier RMS [m]). Raises FailedPrecondition when the depth does not confirm it.

    The colour pose is least sure along the line of sight (a few cm at 2 m): when ICP from
    it is not confirmed, it is run again from that pose moved by each of
    ``RAY_SHIFTS_M`` along the ray to the object's centre (ICP on a thin object such as a
    chair settles in a near minimum, its seat on the backrest's depth), and the first
    confirmed pose is kept; none confirmed: refused with the best try's figures.
    """
    centre = camera_from_object[:3, :3] @ refs.centre + camera_from_object[:3, 3]
    ray = centre / max(float(np.linalg.norm(centre)), 1e-9)
    best: tuple[float, str] | None = None
    for shift in (0.0, *RAY_SHIFTS_M):
        start = camera_from_object.copy()
        start[:3, 3] += shift * ray
        pose, figures, refusal = _icp(start, depth, intr, refs, mask)
        if refusal is None:
            return pose, figures
        score = figures[0] * figures[1]  # both shares: how near the try came
        if best is None or score > best[0]:
            best = (score, refusal)
    assert best is not None
    raise FailedPrecondition(best[1])


def _icp(
    camera_from_object: FloatArray,
    depth: FloatArray,
    intr: Intrinsics,
    refs: ReferenceSet,
    mask: NDArray[np.bool_] | None,
) -> tuple[FloatArray, tuple[float, float, float], str | None]:
    """One ICP from ``camera_from_object``: (pose, (inlier fraction, explained fraction,
    inlier RMS [m]), None) when the depth confirms the pose, else the refusal's reason in
    place of None (the figures then say how near it came)."""
    pose = camera_from_object.copy()
    centre_cam = pose[:3, :3] @ refs.centre + pose[:3, 3]
    pts = _depth_points(depth, intr, mask, centre_cam, refs.radius + 0.05)
    # Occluders out first (the colour pose may be centimetres off along the optical axis:
    # a wide margin), so that they neither crowd the subsample nor pull the alignment.
    pts = pts[~_in_front(pts, camera_from_object, intr, refs, PRE_OCCLUDER_M)]
    step = max(1, int(np.ceil(len(pts) / MAX_DEPTH_POINTS)))
    pts = pts[::step]
    nothing = (0.0, 0.0, float("nan"))
    if len(pts) < MIN_DEPTH_POINTS:
        return (
            pose,
            nothing,
            (
                f"no reliable pose: the depth image has {len(pts)} points near the pose the "
                f"colour image gave (at least {MIN_DEPTH_POINTS} needed)"
            ),
        )
    tree, surf, normals = refs.surface_tree, refs.surface_points, refs.surface_normals
    for limit in ICP_SCHEDULE:
        p = (pts - pose[:3, 3]) @ pose[:3, :3]  # object frame
        dist, idx = tree.query(p, distance_upper_bound=limit)
        ok = np.isfinite(dist)
        if np.count_nonzero(ok) < MIN_DEPTH_POINTS:
            break
        p, q, n = p[ok], surf[idx[ok]], normals[idx[ok]]
        # Linearised: a small motion (w, t) of the points, residual n . (p + w x p + t - q).
        a = np.concatenate([np.cross(p, n), n], axis=1)
        b = np.einsum("ij,ij->i", n, q - p)
        # Normal equations, 6 x 6 (einsum, not lstsq's SVD of the (n, 6) system: that one
        # BLAS/LAPACK call cost 10 ms a step on a busy 2-core machine).
        ata = np.einsum("ij,ik->jk", a, a)
        x = np.linalg.solve(ata + 1e-12 * np.eye(6), np.einsum("ij,i->j", a, b))
        motion = np.eye(4)
        motion[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
        motion[:3, 3] = x[3:]
        pose = pose @ np.linalg.inv(motion)  # the points move by motion in the object frame
    pts = pts[~_in_front(pts, pose, intr, refs, SEE_THROUGH_M)]
    if len(pts) < MIN_DEPTH_POINTS:
        return (
            pose,
            nothing,
            (
                f"no reliable pose: {len(pts)} depth points near the pose are not in front of the "
                f"model (at least {MIN_DEPTH_POINTS} needed)"
            ),
        )
    p = (pts - pose[:3, 3]) @ pose[:3, :3]
    dist, idx = tree.query(p)
    inl = dist < DEPTH_INLIER_M
    inlier_fraction = float(np.mean(inl))
    plane = np.einsum("ij,ij->i", normals[idx[inl]], p[inl] - surf[idx[inl]])
    rms = float(np.sqrt(np.mean(plane**2))) if inl.any() else float("nan")
    explained = _explained_fraction(pose, depth, intr, refs)
    figures = (inlier_fraction, explained, rms)
    if inlier_fraction < MIN_DEPTH_INLIER_FRACTION or explained < MIN_EXPLAINED_FRACTION:
        return (
            pose,
            figures,
            (
                f"no reliable pose: the depth does not confirm it ({inlier_fraction:.0%} of "
                f"{len(pts)} depth points on the model, at least {MIN_DEPTH_INLIER_FRACTION:.0%} "
                f"needed; {explained:.0%} of the model's visible surface consistent with the "
                f"depth, at least {MIN_EXPLAINED_FRACTION:.0%} needed)"
            ),
        )
    return pose, figures, None


def _explained_fraction(
    camera_from_object: FloatArray, depth: FloatArray, intr: Intrinsics, refs: ReferenceSet
) -> float:
    """Of the surface samples facing the camera inside the image and not hidden (the depth
    is not nearer than them by more than ``SEE_THROUGH_M``), the share the depth confirms
    (within ``SEE_THROUGH_M``), the rest being seen through (depth behind them, or none)."""
    r, t = camera_from_object[:3, :3], camera_from_object[:3, 3]
    p = refs.surface_points @ r.T + t
    n = refs.surface_normals @ r.T
    # Samples of an unoriented soup face either way: take the side toward the camera.
    facing = np.abs(np.einsum("ij,ij->i", n, p)) > 0.2 * np.linalg.norm(p, axis=1)
    facing &= p[:, 2] > 0.05
    p = p[facing]
    u = np.floor(intr.fx * p[:, 0] / p[:, 2] + intr.cx).astype(int)
    v = np.floor(intr.fy * p[:, 1] / p[:, 2] + intr.cy).astype(int)
    inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    if not inside.any():
        return 0.0
    observed, z = depth[v[inside], u[inside]], p[inside, 2]
    through = (observed <= 0) | (observed > z + SEE_THROUGH_M)
    # Samples behind something nearer (another part of the object, an occluder) say nothing.
    seen = np.abs(observed - z) <= SEE_THROUGH_M
    judged = np.count_nonzero(through) + np.count_nonzero(seen)
    return float(np.count_nonzero(seen)) / judged if judged else 0.0
