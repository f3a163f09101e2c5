"""GPD-style antipodal grasp sampler on a point cloud: the network-free baseline.

Contact-GraspNet's weights cannot be downloaded here, so the baselines use the classic
geometric detector (ten Pas et al., "Grasp Pose Detection in Point Clouds", without its
learned classifier, with its geometric antipodal label as the score):

1. sample surface points of the cloud (seeded);
2. a local frame at each from the covariance of the neighbours' normals: the normal (largest
   eigenvector, signed like the point's normal), the curvature axis (smallest: the direction
   along which the normals do not turn, e.g. a leg's axis) and the binormal;
3. hand orientations rotated about the curvature axis; approach x = -normal rotated, closing
   z perpendicular to the approach and the axis, y = z x x (our grasp frame);
4. for each orientation and a few lateral shifts along z, push the hand forward along x
   until its fingers or palm would touch a cloud point (less a clearance): the deepest
   collision-free pose;
5. keep hands whose closing region holds >= k points with normals within theta of +z and
   >= k within theta of -z (the antipodal test on the cloud), score = min of the two counts;
6. optional approach filter (the hand comes from the camera's side), non-maximum
   suppression, the top ``top_k`` by score.

The hands are then judged by the same validity check as every other method.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..core.gripper import GripperSpec
from ..core.transforms import grasp_rotation_distance
from .clouds import Cloud


@dataclass(frozen=True)
class SamplerParams:
    n_samples: int = 400
    n_orientations: int = 8  # rotations about the curvature axis over [-90, 90) degrees
    n_shifts: int = 5  # lateral hand positions along the closing axis
    frame_neighbours: int = 20  # normals used for each local frame
    clearance: float = 0.005  # m left between the hand and the first cloud point
    min_antipodal: int = 3  # points per jaw side (the cloud is thinned to ~5 mm)
    antipodal_angle: float = np.pi / 6  # theta: as the validity check
    min_points: int = 6  # points inside the closing region
    top_k: int = 50
    nms_distance: float = 0.01  # m: hands closer than this and nms_angle are duplicates
    nms_angle: float = np.radians(10.0)


@dataclass(frozen=True)
class SampledGrasps:
    """object_from_grasp (m, 4, 4); score (m,) descending."""

    object_from_grasp: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return len(self.score)


def _empty() -> SampledGrasps:
    return SampledGrasps(np.zeros((0, 4, 4)), np.zeros(0))


def local_frames(
    cloud: Cloud, idx: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(normal, axis, binormal), each (m, 3), at cloud points ``idx`` (GPD's Darboux-like frame)."""
    k = min(k, len(cloud.points))
    _, nb = cKDTree(cloud.points).query(cloud.points[idx], k=k)
    nrm = cloud.normals[nb.reshape(len(idx), k)]
    _, vecs = np.linalg.eigh(np.einsum("mki,mkj->mij", nrm, nrm))
    normal, axis = vecs[:, :, 2], vecs[:, :, 0]
    flip = np.einsum("mi,mi->m", normal, cloud.normals[idx]) < 0
    normal[flip] *= -1
    binormal = np.cross(axis, normal)
    return normal, axis, binormal


def _hands_at_point(
    p: np.ndarray,
    normal: np.ndarray,
    axis: np.ndarray,
    binormal: np.ndarray,
    nb_pts: np.ndarray,
    nb_nrm: np.ndarray,
    g: GripperSpec,
    prm: SamplerParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Hands (h, 4, 4) and scores (h,) at one sample point; neighbours (m, 3) in the object frame."""
    phi = np.linspace(-np.pi / 2, np.pi / 2, prm.n_orientations, endpoint=False)
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    x = -(c * normal + s * binormal)  # (O, 3) approach
    z = -s * normal + c * binormal  # (O, 3) closing, perpendicular to x and the axis
    y = np.cross(z, x)
    rot = np.stack([x, y, z], axis=2)  # (O, 3, 3) object_from_hand rotation
    q = np.einsum("oji,mj->omi", rot, nb_pts - p)  # neighbours in hand axes at p: (O, m, 3)
    qn = np.einsum("oji,mj->omi", rot, nb_nrm)
    half_w, fw, length = g.opening / 2, g.finger_width, g.finger_length
    half_y = max(g.finger_thickness, g.palm_thickness) / 2
    shifts = np.linspace(-half_w * 0.8, half_w * 0.8, prm.n_shifts)
    zh = q[:, None, :, 2] - shifts[None, :, None]  # (O, S, m)
    in_y = (np.abs(q[:, :, 1]) < half_y)[:, None, :]
    col_close = in_y & (np.abs(zh) < half_w)
    col_finger = in_y & (np.abs(zh) >= half_w) & (np.abs(zh) < half_w + fw)
    big = 1e9
    xq = np.broadcast_to(q[:, None, :, 0], zh.shape)
    first_finger = np.where(col_finger, xq, big).min(axis=2)
    first_any = np.where(col_close | col_finger, xq, big).min(axis=2)
    # Deepest palm position: the finger tips stop at the first point in a finger column, the
    # palm face at the first point anywhere in the hand's column.
    x0 = np.minimum(first_finger - length, first_any) - prm.clearance  # (O, S)
    inside = col_close & (xq >= x0[:, :, None]) & (xq <= (x0 + length)[:, :, None])
    nz = np.broadcast_to(qn[:, None, :, 2], zh.shape)
    cos_t = np.cos(prm.antipodal_angle)
    n_pos = np.count_nonzero(inside & (nz > cos_t), axis=2)
    n_neg = np.count_nonzero(inside & (nz < -cos_t), axis=2)
    # A hand pushed back beyond the neighbourhood may sit inside unseen geometry: drop it.
    seen = x0 - g.palm_depth >= -(2 * length + g.palm_depth)
    ok = (
        (n_pos >= prm.min_antipodal)
        & (n_neg >= prm.min_antipodal)
        & (np.count_nonzero(inside, axis=2) >= prm.min_points)
        & seen
    )
    o_i, s_i = np.nonzero(ok)
    if len(o_i) == 0:
        return np.zeros((0, 4, 4)), np.zeros(0)
    hands = np.zeros((len(o_i), 4, 4))
    hands[:, :3, :3] = rot[o_i]
    hands[:, :3, 3] = p + x[o_i] * x0[o_i, s_i][:, None] + z[o_i] * shifts[s_i][:, None]
    hands[:, 3, 3] = 1.0
    score = np.minimum(n_pos, n_neg)[o_i, s_i].astype(float)
    return hands, score


def _nms(hands: np.ndarray, score: np.ndarray, prm: SamplerParams, limit: int) -> np.ndarray:
    order = np.argsort(-score, kind="stable")
    kept: list[int] = []
    for i in order:
        if kept:
            k = np.asarray(kept)
            near = np.linalg.norm(hands[k, :3, 3] - hands[i, :3, 3], axis=1) < prm.nms_distance
            if (
                near.any()
                and (
                    grasp_rotation_distance(hands[i, :3, :3], hands[k[near], :3, :3])
                    < prm.nms_angle
                ).any()
            ):
                continue
        kept.append(int(i))
        if len(kept) >= limit:
            break
    return np.asarray(kept, dtype=int)


def sample_grasps(
    cloud: Cloud,
    gripper: GripperSpec,
    params: SamplerParams = SamplerParams(),
    seed: int = 0,
    approach_towards: np.ndarray | None = None,
    max_approach_angle: float = np.pi / 2,
    top_k: int | None = None,
) -> SampledGrasps:
    """Antipodal hands on ``cloud``, best ``top_k`` (default ``params.top_k``) first.

    Parameters
    ----------
    cloud : points and normals (n, 3) in the object frame [m].
    approach_towards : (3,) unit direction, optional: keep hands whose approach (+x) is within
        ``max_approach_angle`` [rad] of it (GPD's approach filter; the camera's optical axis).
    """
    n = len(cloud.points)
    limit = params.top_k if top_k is None else top_k
    if n < params.min_points:
        return _empty()
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(n, size=min(params.n_samples, n), replace=False))
    normal, axis, binormal = local_frames(cloud, idx, params.frame_neighbours)
    g = gripper
    # The neighbourhood must hold every point that could stop the hand's push along x: fingers
    # and palm of a hand whose palm is up to one finger length behind the sample point.
    half_y = max(g.finger_thickness, g.palm_thickness) / 2
    reach = float(
        np.sqrt(
            (2 * g.finger_length + g.palm_depth + 0.01) ** 2
            + (g.opening / 2 + g.finger_width) ** 2
            + half_y**2
        )
    )
    tree = cKDTree(cloud.points)
    all_h, all_s = [], []
    for j, i in enumerate(idx):
        nb = np.asarray(tree.query_ball_point(cloud.points[i], reach), dtype=int)
        # Every orientation turns about the curvature axis, which is the hand's y: only the
        # slab |y| < half_y can touch the hand.
        nb = nb[np.abs((cloud.points[nb] - cloud.points[i]) @ axis[j]) < half_y]
        h, s = _hands_at_point(
            cloud.points[i],
            normal[j],
            axis[j],
            binormal[j],
            cloud.points[nb],
            cloud.normals[nb],
            g,
            params,
        )
        all_h.append(h)
        all_s.append(s)
    hands, score = np.concatenate(all_h), np.concatenate(all_s)
    if approach_towards is not None and len(hands):
        d = np.asarray(approach_towards, dtype=float)
        d = d / np.linalg.norm(d)
        keep = hands[:, :3, 0] @ d >= np.cos(max_approach_angle)
        hands, score = hands[keep], score[keep]
    if len(hands) == 0:
        return _empty()
    kept = _nms(hands, score, params, limit)
    return SampledGrasps(hands[kept], score[kept])
