"""Grasp candidates on superquadrics (paper §IV-B), with the reference's weaknesses fixed.

Per superquadric the jaws close along its *shortest* axis, so candidates lie on the
cross-section through the SQ centre perpendicular to that axis: a 2-D superellipse

    x = a cos^eps(w),  y = b sin^eps(w)        (signed powers)

whose (a, b, eps) come from the SQ: shortest z -> (ax, ay, eps2),
shortest y -> (ax, az, eps1), shortest x -> (ay, az, eps1).

The first quadrant of the curve is turned into a *path* from (a, 0) to (0, b):

- eps >= 1: the curve itself (its derivative is bounded, no discontinuity).
- eps < 1 (box-like): the parametric derivative blows up at w -> 0 and w -> pi/2, which is
  where the flat sides are. The boundary angles are where the derivative magnitude reaches
  ``derivative_threshold`` *scaled as the reference does*: |dy/dw| = thr * eps * b near the
  right side and |dx/dw| = thr * eps * a near the top, i.e. the dimensionless conditions
  ``sin^(eps-1) cos = thr`` and ``cos^(eps-1) sin = thr`` (the paper's unscaled |x'| = 4
  depends on the unit of length, so it is not used). The path is then: the straight
  "asymptotic" segment from (a, 0) to the right boundary point, the curve between the two
  boundary points, and the straight segment from the top boundary point to (0, b).

The whole closed path (the other quadrants by reflection) is sampled at n points *evenly spaced
in arc length*, at arc positions (k + 1/2) L / n counted counter-clockwise from (a, 0): no RNG,
so no duplicates, and no sample on an axis end, where the path's normal is only one-sided
(the segments' chords tilt there). For an even n the set is its own mirror image about both
in-plane axes (n divisible by 4 puts n/4 in each quadrant); an odd n cannot be mirror
symmetric about both. At each path point with outward
unit normal n (the analytic curve normal on the curve, the segment normal on a segment):

    position = point + l_t * n,        approach (+x of the grasp) = -n  (toward the object),

with l_t = ``tolerance_ratio * gripper.finger_length``. The grasp's z is the closing axis (the
SQ axis normal to the plane, in the object frame) and y = z x x, so frames are right-handed.
The reference instead inflated the axes, pointed the gripper at the SQ centre and drew angles
at random with replacement.

What the paper samples, and what is added here
----------------------------------------------
The paper (and its reference code) samples the one plane perpendicular to the shortest axis,
plus the plane perpendicular to the second-shortest axis when that axis is within 25% of the
shortest (``per_sq`` = 50 and ``second_plane_per_sq`` = 20 samples): every grasp approaches
along the cross-section's normal and closes along that one SQ axis, so the orientations on
offer are few, and a level hand beside a thin rail whose shortest axis is horizontal finds
none (``PAPER_SAMPLING`` keeps exactly this). Added, still analytic and seeded by nothing:

- **every axis the jaws span**: each further SQ axis whose full extent 2a is below the
  gripper opening gets its own cross-section (``jaw_plane_per_sq`` samples, closing along
  that axis), e.g. a chair leg is grasped closing along both of its thin axes;
- **level planes on round rods**: an SQ whose longest axis is its z and whose cross-section
  across it is rounded (section exponent eps2 >= ``LEVEL_MIN_EPS``, semi-axes within
  ``LEVEL_MAX_ASPECT``) has no in-section axes of its own, so where Marching Primitives put
  its x and y is arbitrary (a storage box's round handle came out with its axes 25 degrees
  off the vertical, and every candidate on it collided with the box). Two more planes
  (``level_plane_per_sq`` samples each) close along the object's up (z) as seen across the
  rod and along the level direction across it: a level hand reaching for a handle or a
  rail. They are sampled on the SQ turned about its z to those azimuths (:func:`level_section`),
  whose x-z and y-z sections are the SQ's own sections at those azimuths;
- **face normals of diamond sections**: a cross-section whose exponent is at least
  ``DIAMOND_MIN_EPS`` (2 is a rhombus with its corners on the SQ's axes) and whose semi-axes
  are within ``DIAMOND_MAX_ASPECT`` is a square bar fitted with its axes along the
  bar's diagonals (Marching Primitives does this to square chair legs and stretchers). Closing
  along either of those axes puts the jaws on two corners: the reconstruction's rounded
  corners pass the antipodal check, the true sharp ones do not. Such a section closes instead
  along the normals of its two face pairs, (1/a, +-1/b) in the section's axes (the curve's
  normal at w = 45 degrees for any exponent), ``diamond_plane_per_sq`` samples each, on the
  SQ's section through its centre perpendicular to that normal (:func:`diamond_closings`,
  :func:`section_samples`: an arbitrary central section of an SQ is not a superellipse, so
  it is tabulated from the SQ's radial function ``r(d) = F(d)^(-eps1/2)``, F being
  homogeneous, and sampled evenly in arc length as above). The axis planes and level planes
  closing within a diamond section are not sampled;
- **turned copies** of the *valid* plane grasps (``turned_candidates``, validated in a second
  round by ``pipeline.plan_grasps``), each standing off the same surface point: tilted by
  ``tilts_deg`` about the grasp's y (the approach and closing axis pitch together: the
  contact normals of a flat face then lie that angle off the closing axis, inside the
  validator's 30 degree antipodal tolerance), rolled by ``rolls_deg`` about the approach
  (the closing axis leaves the SQ axis by that angle, also inside it) and swung by
  ``swings_deg`` about the closing axis (the approach turns within the cross-section; the
  contacts stay antipodal). Both signs of every angle.

Jaw symmetry: a grasp and its 180 degree roll about the approach are the same grasp; the
query scores both (``grasp_query``), so the set holds one of each pair, and the plane samples
are mirror symmetric (even counts) so that every approach has its opposite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from .constants import tol
from .errors import InvalidInput
from .gripper import GripperSpec
from .superquadric import Superquadric, inside_outside_local

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Dense parameter grid used to tabulate arc length on the curved part of a quarter. The
# parametric speed there is bounded (by eps*a for eps >= 1, by thr*eps*max(a, b) for eps < 1),
# so 2048 chords give the arc length to ~1e-7 relative error, far below any grasp tolerance.
_ARC_TABLE_SIZE = 2048
# A boundary segment shorter than this fraction of the quarter's size is dropped (eps close to
# 1 puts the boundary point within 1e-30 of the axis end point).
_MIN_SEGMENT_FRACTION = 1e-9

# (plane-normal axis) -> (in-plane axis u, in-plane axis v, index into epsilon) of the
# superellipse of that cross-section.
_PLANE_AXES: dict[int, tuple[int, int, int]] = {2: (0, 1, 1), 1: (0, 2, 0), 0: (1, 2, 0)}


@dataclass(frozen=True)
class SamplingParams:
    """Parameters of the candidate sampler.

    Attributes
    ----------
    per_sq : int
        Candidates on the primary plane (perpendicular to the shortest axis) of each SQ.
    tolerance_ratio : float
        l_t / finger length: the palm centre stands off the surface by l_t along the normal.
    derivative_threshold : float
        Boundary of the continuous part for eps < 1, on the reference's scaled derivative
        |dy/dw| / (eps b) (and |dx/dw| / (eps a)); the paper's value is 4.
    second_plane_ratio : float
        Also sample the plane perpendicular to the second-shortest axis when
        (a_second - a_min) / a_min < this ratio (strict, as the reference).
    second_plane_per_sq : int or None
        Candidates on that second plane (the reference used 20); None uses ``per_sq``.
    jaw_plane_per_sq : int
        Candidates on the plane of each further axis the open jaws span (2a < opening); 0
        turns these planes off.
    level_plane_per_sq : int
        Candidates on each of the two level planes of a round rod the jaws span
        (:func:`level_section`); 0 turns them off.
    diamond_plane_per_sq : int
        Candidates closing along each face-pair normal of a diamond section
        (:func:`diamond_closings`); 0 turns these off and keeps the axis planes there.
    tilts_deg, rolls_deg, swings_deg : tuple of float
        Angles in (0, 90) [deg] of the turned copies of the valid plane grasps, about the
        grasp's y, x (approach) and z (closing) axes, each with both signs (module docstring;
        ``()`` none). The tilt and the roll stay below the validator's 30 degree antipodal
        tolerance.
    """

    per_sq: int = 50
    tolerance_ratio: float = 0.3
    derivative_threshold: float = 4.0
    second_plane_ratio: float = 0.25
    second_plane_per_sq: int | None = 20  # as the reference: 50-70 candidates per SQ
    jaw_plane_per_sq: int = 20
    level_plane_per_sq: int = 20
    diamond_plane_per_sq: int = 40
    tilts_deg: tuple[float, ...] = (15.0,)
    rolls_deg: tuple[float, ...] = (15.0,)
    swings_deg: tuple[float, ...] = (20.0,)

    def __post_init__(self) -> None:
        for name in ("per_sq", "second_plane_per_sq"):
            v = getattr(self, name)
            if v is None and name == "second_plane_per_sq":
                continue
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise InvalidInput(f"SamplingParams.{name} must be an integer >= 1, got {v!r}")
        for name in ("jaw_plane_per_sq", "level_plane_per_sq", "diamond_plane_per_sq"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                raise InvalidInput(f"SamplingParams.{name} must be an integer >= 0, got {v!r}")
        for name in ("tilts_deg", "rolls_deg", "swings_deg"):
            angles = getattr(self, name)
            if not all(np.isfinite(x) and 0.0 < x < 90.0 for x in angles):
                raise InvalidInput(
                    f"SamplingParams.{name} must be angles in (0, 90) degrees, got {angles!r}"
                )
        if not (np.isfinite(self.tolerance_ratio) and self.tolerance_ratio >= 0.0):
            raise InvalidInput(
                f"SamplingParams.tolerance_ratio must be finite and >= 0, got {self.tolerance_ratio!r}"
            )
        if not (np.isfinite(self.derivative_threshold) and self.derivative_threshold > 1.0):
            # At or below 1 the scaled derivative never reaches the threshold on (0, pi/4].
            raise InvalidInput(
                "SamplingParams.derivative_threshold must be finite and > 1, "
                f"got {self.derivative_threshold!r}"
            )
        if not (np.isfinite(self.second_plane_ratio) and self.second_plane_ratio >= 0.0):
            raise InvalidInput(
                "SamplingParams.second_plane_ratio must be finite and >= 0, "
                f"got {self.second_plane_ratio!r}"
            )


#: The paper's sampler alone: the shortest axis's plane and the reference's second plane.
PAPER_SAMPLING = SamplingParams(
    jaw_plane_per_sq=0,
    level_plane_per_sq=0,
    diamond_plane_per_sq=0,
    tilts_deg=(),
    rolls_deg=(),
    swings_deg=(),
)

#: A rod's section counts as round from this exponent (0.1 is a square, 1 an ellipse) ...
LEVEL_MIN_EPS = 0.5
#: ... and semi-axis ratio (larger / smaller) up; its long axis must be 1.5 x the larger.
LEVEL_MAX_ASPECT = 1.3
_LEVEL_MIN_LENGTH = 1.5
#: Up along the rod within this cosine: a standing rod, levelled to the object's x instead.
_LEVEL_MAX_UP_COS = 0.9

#: A cross-section counts as a diamond from this exponent up (1 an ellipse, 2 a rhombus) ...
DIAMOND_MIN_EPS = 1.5
#: ... with semi-axes within this ratio: a square bar's diagonals are equal. A rhombus of
#: aspect 1.5 fitted to reconstructed pybullet_table's rectangular top rail had its face
#: normals 14 and 36 degrees off the rail's faces (its axes 20), and its new grasps collided.
DIAMOND_MAX_ASPECT = 1.3
# Polar angles tabulating a central section's arc length (a box-like SQ's corners span well
# under a degree; 4096 steps are 0.09 degrees).
_SECTION_TABLE_SIZE = 4096


class _QuarterPath:
    """First-quadrant path of a superellipse from (a, 0) to (0, b), tabulated by arc length."""

    def __init__(self, a: float, b: float, eps: float, threshold: float) -> None:
        self.a, self.b, self.eps = a, b, eps
        self.seg_right = 0.0  # length of the straight segment at the right side (near (a, 0))
        self.seg_top = 0.0  # length of the straight segment at the top (near (0, b))
        w_lo, w_hi = 0.0, np.pi / 2
        if eps < 1.0:
            w_r = _boundary_angle(eps, threshold)
            w_t = np.pi / 2 - w_r  # same condition with sin and cos swapped
            self.p_right = self._curve(np.array([w_r]))[0]
            self.p_top = self._curve(np.array([w_t]))[0]
            self.seg_right = float(np.hypot(a - self.p_right[0], self.p_right[1]))
            self.seg_top = float(np.hypot(self.p_top[0], b - self.p_top[1]))
            tiny = _MIN_SEGMENT_FRACTION * max(a, b)
            if self.seg_right < tiny or self.seg_top < tiny:
                self.seg_right = self.seg_top = 0.0
            else:
                w_lo, w_hi = w_r, w_t
                # Outward unit normals of the two segments (perpendicular to the chord).
                self.n_right = _unit(np.array([self.p_right[1], a - self.p_right[0]]))
                self.n_top = _unit(np.array([b - self.p_top[1], self.p_top[0]]))
        self.w_table = np.linspace(w_lo, w_hi, _ARC_TABLE_SIZE)
        pts = self._curve(self.w_table)
        self.s_table = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        )
        self.curve_length = float(self.s_table[-1])
        self.length = self.seg_right + self.curve_length + self.seg_top

    def _curve(self, w: FloatArray) -> FloatArray:
        """(n,) angles in [0, pi/2] -> (n, 2) curve points (cos, sin >= 0 there)."""
        c = np.clip(np.cos(w), 0.0, 1.0)
        s = np.clip(np.sin(w), 0.0, 1.0)
        return np.stack([self.a * c**self.eps, self.b * s**self.eps], axis=-1)

    def _curve_normal(self, w: FloatArray) -> FloatArray:
        """(n,) angles -> (n, 2) outward unit normals, the gradient of (x/a)^(2/e) + (y/b)^(2/e).

        With x/a = cos^e and y/b = sin^e the gradient is proportional to
        (cos^(2-e) / a, sin^(2-e) / b): finite and NaN-free at w = 0 and pi/2 since e < 2.
        """
        c = np.clip(np.cos(w), 0.0, 1.0)
        s = np.clip(np.sin(w), 0.0, 1.0)
        g = np.stack([c ** (2.0 - self.eps) / self.a, s ** (2.0 - self.eps) / self.b], axis=-1)
        unit: FloatArray = g / np.linalg.norm(g, axis=-1, keepdims=True)
        return unit

    def evaluate(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Arc positions (n,) in [0, length] -> points (n, 2) and outward unit normals (n, 2)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        pts = np.zeros((len(s), 2))
        nrm = np.zeros((len(s), 2))
        on_right = s < self.seg_right
        on_top = s > self.seg_right + self.curve_length
        on_curve = ~(on_right | on_top)
        if np.any(on_curve):
            w = np.interp(s[on_curve] - self.seg_right, self.s_table, self.w_table)
            pts[on_curve] = self._curve(w)
            nrm[on_curve] = self._curve_normal(w)
        if np.any(on_right):
            f = (s[on_right] / self.seg_right)[:, None]
            pts[on_right] = (1.0 - f) * np.array([self.a, 0.0]) + f * self.p_right
            nrm[on_right] = self.n_right
        if np.any(on_top):
            f = ((s[on_top] - self.seg_right - self.curve_length) / self.seg_top)[:, None]
            pts[on_top] = (1.0 - f) * self.p_top + f * np.array([0.0, self.b])
            nrm[on_top] = self.n_top
        return pts, nrm


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v)


def _boundary_angle(eps: float, threshold: float) -> float:
    """Angle w in (0, pi/4) where sin^(eps-1)(w) cos(w) = threshold, for eps < 1.

    Solved for u = ln sin(w) so that eps close to 1 (root sin w ~ threshold^(1/(eps-1)), far
    below float resolution of w near 0) stays well conditioned. h(u) is strictly decreasing.
    """
    log_thr = float(np.log(threshold))

    def h(u: float) -> float:
        value: float = (eps - 1.0) * u + 0.5 * np.log1p(-np.exp(2.0 * u)) - log_thr
        return value

    u_hi = float(np.log(np.sin(np.pi / 4)))
    u_lo = log_thr / (eps - 1.0) - 1.0  # h(u_lo) = (1 - eps) + log(cos) > 0
    u = brentq(h, u_lo, u_hi, xtol=1e-14, rtol=1e-14, maxiter=200)
    return float(np.arcsin(np.exp(u)))


class SuperellipsePath:
    """Closed sampling path of a 2-D superellipse (the quarter path reflected to all quadrants).

    Parameters
    ----------
    a, b : float
        Semi-axes along the plane's u and v axes [m].
    eps : float
        Exponent in (0, 2).
    threshold : float
        Scaled derivative threshold of the eps < 1 boundary points.
    """

    def __init__(self, a: float, b: float, eps: float, threshold: float = 4.0) -> None:
        self.quarter = _QuarterPath(float(a), float(b), float(eps), float(threshold))
        self.length = 4.0 * self.quarter.length

    def samples(self, n: int) -> tuple[FloatArray, FloatArray]:
        """n points evenly spaced in arc length, at (k + 1/2) L / n from (a, 0), counter-clockwise.

        Half a step off the axis ends so that, for even n, the set is mirror symmetric about
        both axes (see the module docstring).

        Returns
        -------
        points : (n, 2) float
            On the path [m].
        normals : (n, 2) float
            Outward unit normals.
        """
        q_len = self.quarter.length
        arc = (np.arange(n, dtype=np.float64) + 0.5) * (self.length / n)
        quadrant = np.minimum((arc // q_len).astype(np.int64), 3)
        s = arc - quadrant * q_len
        # Quadrants II and IV traverse the first-quadrant path backwards (mirror images).
        backwards = (quadrant == 1) | (quadrant == 3)
        pts, nrm = self.quarter.evaluate(np.where(backwards, q_len - s, s))
        sign = np.ones((n, 2))
        sign[(quadrant == 1) | (quadrant == 2), 0] = -1.0
        sign[(quadrant == 2) | (quadrant == 3), 1] = -1.0
        return pts * sign, nrm * sign


def superellipse_samples(
    a: float, b: float, eps: float, n: int, tolerance: float, threshold: float = 4.0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Evenly spaced (in arc length) samples around a whole 2-D superellipse path.

    Parameters
    ----------
    a, b, eps, threshold
        The path, as in :class:`SuperellipsePath`.
    n : int
        Number of samples around the closed path, counter-clockwise from half a step past
        (a, 0).
    tolerance : float
        Offset l_t along the outward normal [m].

    Returns
    -------
    positions : (n, 2) float
        Path point + tolerance * outward normal [m].
    normals : (n, 2) float
        Outward unit normals (the approach is their negative).
    path_points : (n, 2) float
        The points on the path itself [m].
    """
    pts, nrm = SuperellipsePath(a, b, eps, threshold).samples(n)
    return pts + tolerance * nrm, nrm, pts


def _plane_grasps(
    sq: Superquadric, normal_axis: int, n: int, tolerance: float, threshold: float
) -> FloatArray:
    """(n, 4, 4) object_from_grasp on the SQ cross-section perpendicular to ``normal_axis``."""
    u, v, e_idx = _PLANE_AXES[normal_axis]
    scale = sq.scale
    pos2, nrm2, _ = superellipse_samples(
        scale[u], scale[v], sq.epsilon[e_idx], n, tolerance, threshold
    )
    rot = sq.object_from_sq[:3, :3]
    origin = sq.object_from_sq[:3, 3]
    ax_u, ax_v, ax_z = rot[:, u], rot[:, v], rot[:, normal_axis]
    positions = origin + pos2[:, :1] * ax_u + pos2[:, 1:] * ax_v
    approach = -(nrm2[:, :1] * ax_u + nrm2[:, 1:] * ax_v)
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    closing = np.broadcast_to(ax_z, approach.shape)
    y_axis = np.cross(closing, approach)
    out = np.zeros((n, 4, 4))
    out[:, :3, 0] = approach
    out[:, :3, 1] = y_axis
    out[:, :3, 2] = closing
    out[:, :3, 3] = positions
    out[:, 3, 3] = 1.0
    return out


def _axis_rotation(axis: int, angle: float) -> FloatArray:
    """(3, 3) rotation by ``angle`` [rad] about grasp-frame axis 0 (x), 1 (y) or 2 (z)."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def sample_planes(
    sq: Superquadric, params: SamplingParams, opening: float | None = None
) -> list[tuple[int, int]]:
    """The (plane-normal axis, sample count) pairs sampled on this SQ.

    The primary plane is perpendicular to the shortest axis (ties: the lower axis index);
    the second is perpendicular to the second-shortest axis when it is within
    ``second_plane_ratio`` of the shortest (both the paper's). With ``opening`` [m] and
    ``params.jaw_plane_per_sq``, every other axis the open jaws span (full extent 2a below
    the opening) adds its plane too. With ``opening`` and ``params.diamond_plane_per_sq``,
    the planes closing along an axis of a diamond section (:func:`diamond_closings`) are
    left out.
    """
    a = np.asarray(sq.scale)
    order = np.argsort(a, kind="stable")
    planes = [(int(order[0]), int(params.per_sq))]
    ratio = (a[order[1]] - a[order[0]]) / a[order[0]]
    if ratio < params.second_plane_ratio:
        n2 = params.per_sq if params.second_plane_per_sq is None else params.second_plane_per_sq
        planes.append((int(order[1]), int(n2)))
    if opening is not None and params.jaw_plane_per_sq:
        done = {axis for axis, _ in planes}
        planes += [
            (int(i), int(params.jaw_plane_per_sq))
            for i in order
            if int(i) not in done and 2.0 * a[i] < opening
        ]
    if opening is not None and params.diamond_plane_per_sq:
        corners = _diamond_axes(sq, opening)
        planes = [(axis, n) for axis, n in planes if axis not in corners]
    return planes


def _diamond_axes(sq: Superquadric, opening: float) -> set[int]:
    """The SQ axes lying in a diamond section with a spanned face pair: closing along them
    puts the jaws on the diamond's corners."""
    return {axis for k, _ in diamond_closings(sq, opening) for axis in _PLANE_AXES[k][:2]}


def level_section(sq: Superquadric, opening: float) -> Superquadric | None:
    """The round rod ``sq`` turned about its own z so that its x is the object's up (z) as
    seen across the rod, or None when ``sq`` is not a round rod the jaws span.

    A rod: z is the longest axis (``_LEVEL_MIN_LENGTH`` times the larger section
    semi-axis), the section's exponent eps2 >= ``LEVEL_MIN_EPS`` and its semi-axes within
    ``LEVEL_MAX_ASPECT``; spanned: twice the larger section semi-axis below ``opening`` [m].
    A rod standing within ``acos(_LEVEL_MAX_UP_COS)`` of the up is turned to the object's x
    instead. The turned SQ's semi-axes along its new x and y are the section's radii at
    those azimuths, r(phi) = (|cos phi / a|^(2/e) + |sin phi / b|^(2/e))^(-e/2), so its x-z and
    y-z cross-sections are exactly the original SQ's at those azimuths (the SQ's z is the
    axis of the section: ``|x|, |y|`` enter only through that radius).
    """
    a, b, c = (float(v) for v in sq.scale)
    e1, e2 = sq.epsilon
    if e2 < LEVEL_MIN_EPS or max(a, b) > LEVEL_MAX_ASPECT * min(a, b):
        return None
    if c < _LEVEL_MIN_LENGTH * max(a, b) or 2.0 * max(a, b) >= opening:
        return None
    rot = sq.object_from_sq[:3, :3]
    up_local = rot.T @ np.array([0.0, 0.0, 1.0])
    if abs(up_local[2]) > _LEVEL_MAX_UP_COS:
        up_local = rot.T @ np.array([1.0, 0.0, 0.0])
    phi = float(np.arctan2(up_local[1], up_local[0]))

    def radius(angle: float) -> float:
        ca, sa = abs(np.cos(angle)) / a, abs(np.sin(angle)) / b
        return float((ca ** (2.0 / e2) + sa ** (2.0 / e2)) ** (-e2 / 2.0))

    turn = np.eye(4)
    turn[:3, :3] = _axis_rotation(2, phi)
    return Superquadric(
        (e1, e2), (radius(phi), radius(phi + 0.5 * np.pi), c), sq.object_from_sq @ turn
    )


def diamond_closings(sq: Superquadric, opening: float) -> list[tuple[int, FloatArray]]:
    """The face-pair normals of ``sq``'s diamond cross-sections that the jaws span.

    A central cross-section (perpendicular to SQ axis k, in-plane axes u, v, exponent eps as
    in ``_PLANE_AXES``) is a diamond when eps >= ``DIAMOND_MIN_EPS`` and its semi-axes are
    within ``DIAMOND_MAX_ASPECT``; its faces' normals are (1/a_u, +-1/a_v) in (u, v). A face
    pair is spanned when its width, twice the SQ's radius along the normal, is below
    ``opening`` [m].

    Returns
    -------
    list of (k, closing)
        k : int, the normal axis of the diamond section; closing : (3,) float, the unit face
        normal in the SQ frame (in the section's plane, so perpendicular to axis k).
    """
    out: list[tuple[int, FloatArray]] = []
    scale = np.asarray(sq.scale, dtype=np.float64)
    for k in (2, 0, 1):
        u, v, e_idx = _PLANE_AXES[k]
        a_u, a_v = float(scale[u]), float(scale[v])
        if sq.epsilon[e_idx] < DIAMOND_MIN_EPS:
            continue
        if max(a_u, a_v) > DIAMOND_MAX_ASPECT * min(a_u, a_v):
            continue
        for sign in (1.0, -1.0):
            closing = np.zeros(3)
            closing[u], closing[v] = 1.0 / a_u, sign / a_v
            closing = _unit(closing)
            if 2.0 * float(_sq_radius(sq, closing[None, :])[0]) < opening:
                out.append((k, closing))
    return out


def _sq_radius(sq: Superquadric, directions: FloatArray) -> FloatArray:
    """(n, 3) unit directions in the SQ frame -> (n,) distance [m] from the centre to the surface.

    F is homogeneous of degree 2/eps1, so the surface point along d is F(d)^(-eps1/2) d; d is
    scaled first so that its largest |d_i| / a_i is 1 (no overflow for small exponents).
    """
    e1 = max(float(sq.epsilon[0]), tol.min_epsilon)
    m = (np.abs(directions) / np.asarray(sq.scale, dtype=np.float64)).max(axis=1)
    f = inside_outside_local(directions / m[:, None], sq.epsilon, sq.scale)
    radius: FloatArray = f ** (-e1 / 2.0) / m
    return radius


def _sq_gradient(sq: Superquadric, points: FloatArray) -> FloatArray:
    """(n, 3) SQ-frame points on or inside the surface -> (n, 3) grad F, up to a positive factor.

    dF/dx = (2/e1) (X + Y)^(e2/e1 - 1) |x/a|^(2/e2 - 1) sign(x) / a (y alike) and
    dF/dz = (2/e1) |z/c|^(2/e1 - 1) sign(z) / c, with X = |x/a|^(2/e2), Y = |y/b|^(2/e2); the
    factor 2/e1 is dropped. On the z axis (X + Y = 0) the x, y components are 0 * inf: 0.
    """
    e1 = max(float(sq.epsilon[0]), tol.min_epsilon)
    e2 = max(float(sq.epsilon[1]), tol.min_epsilon)
    a = np.asarray(sq.scale, dtype=np.float64)
    r = np.abs(points) / a
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        xy = r[:, 0] ** (2.0 / e2) + r[:, 1] ** (2.0 / e2)
        g = np.empty_like(r)
        g[:, :2] = (xy ** (e2 / e1 - 1.0))[:, None] * r[:, :2] ** (2.0 / e2 - 1.0)
        g[:, 2] = r[:, 2] ** (2.0 / e1 - 1.0)
    gradient: FloatArray = np.where(np.isfinite(g), g, 0.0) * np.sign(points) / a
    return gradient


def section_samples(
    sq: Superquadric, p: FloatArray, q: FloatArray, n: int
) -> tuple[FloatArray, FloatArray]:
    """n points evenly spaced in arc length around ``sq``'s central section spanned by p and q.

    The section is tabulated at ``_SECTION_TABLE_SIZE`` polar angles from p toward q and
    sampled at arc positions (k + 1/2) L / n from p, as :meth:`SuperellipsePath.samples`.

    Parameters
    ----------
    sq : Superquadric
    p, q : (3,) float
        Orthonormal directions in the SQ frame.
    n : int

    Returns
    -------
    points : (n, 3) float
        On the surface, in the SQ frame [m].
    normals : (n, 3) float
        Outward unit normals of the section curve in its plane: the surface normal less its
        component along p x q (the curve's tangent is normal to both).
    """
    theta = np.linspace(0.0, 2.0 * np.pi, _SECTION_TABLE_SIZE + 1)
    d = np.cos(theta)[:, None] * p + np.sin(theta)[:, None] * q
    table = _sq_radius(sq, d)[:, None] * d
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(table, axis=0), axis=1))])
    at = np.interp((np.arange(n) + 0.5) * (s[-1] / n), s, theta)
    d = np.cos(at)[:, None] * p + np.sin(at)[:, None] * q
    points = _sq_radius(sq, d)[:, None] * d
    grad = _sq_gradient(sq, points)
    m = np.cross(p, q)
    grad -= (grad @ m)[:, None] * m
    norm = np.linalg.norm(grad, axis=1, keepdims=True)
    # A zero gradient (not met on a surface point off the centre) falls back to the radial.
    normals: FloatArray = np.where(norm > 0.0, grad / np.where(norm > 0.0, norm, 1.0), d)
    return points, normals


def _diamond_grasps(
    sq: Superquadric, k: int, closing: FloatArray, n: int, tolerance: float
) -> FloatArray:
    """(n, 4, 4) object_from_grasp closing along ``closing`` (SQ frame, perpendicular to SQ
    axis k), standing off ``tolerance`` [m] from the central section spanned by axis k and
    ``closing`` x axis k."""
    p = np.zeros(3)
    p[k] = 1.0
    q = _unit(np.cross(closing, p))
    points, normals = section_samples(sq, p, q, n)
    rot = sq.object_from_sq[:3, :3]
    approach = -(normals @ rot.T)
    out = np.zeros((n, 4, 4))
    out[:, :3, 0] = approach
    out[:, :3, 2] = rot @ closing
    out[:, :3, 1] = np.cross(out[:, :3, 2], approach)
    out[:, :3, 3] = (points + tolerance * normals) @ rot.T + sq.object_from_sq[:3, 3]
    out[:, 3, 3] = 1.0
    return out


def turns(params: SamplingParams) -> list[tuple[int, float]]:
    """(grasp-frame axis, angle [rad]) of every turned copy, both signs of each angle: tilts
    about y, then rolls about x, then swings about z."""
    out = []
    for axis, angles in ((1, params.tilts_deg), (0, params.rolls_deg), (2, params.swings_deg)):
        for deg in angles:
            out += [(axis, np.radians(deg)), (axis, -np.radians(deg))]
    return out


def sample_superquadric(
    sq: Superquadric, gripper: GripperSpec, params: SamplingParams | None = None
) -> FloatArray:
    """Grasp candidates on the cross-sections of one superquadric (:func:`sample_planes`).

    Parameters
    ----------
    sq : Superquadric
        In the object frame [m].
    gripper : GripperSpec
        ``finger_length`` (l_t = tolerance_ratio * finger_length) and ``opening`` (which
        axes the jaws span).
    params : SamplingParams, optional

    Returns
    -------
    (n, 4, 4) float
        ``object_from_grasp`` poses, plane by plane in the order of :func:`sample_planes`,
        then the two level planes of a round rod (:func:`level_section`; not when its section
        is a diamond), then the face-pair normals of its diamond sections
        (:func:`diamond_closings`).
    """
    params = SamplingParams() if params is None else params
    tolerance = params.tolerance_ratio * gripper.finger_length
    planes = [(sq, axis, n) for axis, n in sample_planes(sq, params, gripper.opening)]
    diamonds = diamond_closings(sq, gripper.opening) if params.diamond_plane_per_sq else []
    level = level_section(sq, gripper.opening) if params.level_plane_per_sq else None
    if level is not None and all(k != 2 for k, _ in diamonds):
        # closing along the up, then along the level across the rod (not across the corners
        # of a diamond section)
        planes += [(level, axis, int(params.level_plane_per_sq)) for axis in (0, 1)]
    grasps = [
        _plane_grasps(on, axis, n, tolerance, params.derivative_threshold) for on, axis, n in planes
    ]
    grasps += [
        _diamond_grasps(sq, k, closing, int(params.diamond_plane_per_sq), tolerance)
        for k, closing in diamonds
    ]
    return np.concatenate(grasps, axis=0)


def turned_candidates(
    object_from_grasp: FloatArray,
    superquadric_index: IntArray,
    gripper: GripperSpec,
    params: SamplingParams | None = None,
    standoff: FloatArray | None = None,
) -> tuple[FloatArray, IntArray]:
    """Copies of grasps turned about their own axes, each standing off the same surface point.

    Every turn of :func:`turns` (grasp-frame axis, angle) gives one copy of each grasp,
    ``R @ R_axis(angle)``, placed at ``foot - s * approach'`` where ``foot = position +
    s * approach`` is the point on the SQ the grasp stood off from by ``s``: the palm keeps
    its stand-off along the new approach. ``s`` is l_t unless ``standoff`` (n,) [m] gives
    each grasp its own (the fingertip copies of ``pipeline.plan_grasps`` stand further off:
    turned about a point l_t from the palm, their fingertips would swing off a thin handle).

    Parameters
    ----------
    object_from_grasp : (n, 4, 4) float
        Grasps from :func:`sample_candidates` (``plan_grasps`` passes the valid ones).
    superquadric_index : (n,) int
    gripper, params : as :func:`sample_candidates`.

    Returns
    -------
    object_from_grasp : (len(turns) * n, 4, 4) float, turn by turn
    superquadric_index : (len(turns) * n,) int64
    """
    params = SamplingParams() if params is None else params
    tolerance = params.tolerance_ratio * gripper.finger_length
    base = np.asarray(object_from_grasp, dtype=np.float64).reshape(-1, 4, 4)
    owner = np.asarray(superquadric_index, dtype=np.int64).reshape(-1)
    stand = (
        np.full(len(base), tolerance)
        if standoff is None
        else np.asarray(standoff, dtype=np.float64).reshape(len(base))
    )[:, None]
    foot = base[:, :3, 3] + stand * base[:, :3, 0]
    spins = turns(params)
    out = np.zeros((len(spins), len(base), 4, 4))
    for t, (axis, angle) in enumerate(spins):
        out[t, :, :3, :3] = base[:, :3, :3] @ _axis_rotation(axis, angle)
        out[t, :, :3, 3] = foot - stand * out[t, :, :3, 0]
        out[t, :, 3, 3] = 1.0
    return out.reshape(-1, 4, 4), np.tile(owner, len(spins))


def sample_candidates(
    sqs: list[Superquadric], gripper: GripperSpec, params: SamplingParams | None = None
) -> tuple[FloatArray, IntArray]:
    """Grasp candidates on every superquadric.

    Returns
    -------
    object_from_grasp : (n, 4, 4) float
    superquadric_index : (n,) int64
        Index into ``sqs`` of the SQ each candidate was sampled on.
    """
    params = SamplingParams() if params is None else params
    if len(sqs) == 0:
        return np.zeros((0, 4, 4)), np.zeros(0, dtype=np.int64)
    poses = [sample_superquadric(sq, gripper, params) for sq in sqs]
    index = np.concatenate([np.full(len(p), i, dtype=np.int64) for i, p in enumerate(poses)])
    return np.concatenate(poses, axis=0), index
