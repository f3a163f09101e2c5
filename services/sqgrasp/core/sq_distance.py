"""Distance from a point to superquadric surfaces, for ordering SQs nearest-first, cheaply.

Used by the nearest-grasp query to order SQs by the distance from the gripper to each SQ's
*surface* (the reference code ordered them by centre distance).

- **Surface samples.** About 2000 points per SQ spread evenly by area (arc-length rings), in
  the object frame, contiguous per SQ. The distance to an SQ is the distance to its nearest
  sample: larger than the true distance by at most the samples' covering radius (a few mm on
  a 0.5 m SQ; the tests measure it against a fine triangulation).
- **Order without measuring every SQ.** Best-first by bounding spheres: an SQ's samples lie
  within ``|scale|`` of its centre, so ``|p - centre| - |scale|`` bounds its sample distance
  from below, and an SQ is measured only once its bound is the smallest left. The result is
  exactly the order of the brute-force sample distances (ties by SQ index). One compiled pass
  (``_query_kernel.surface_order``), cheaper than the numpy version it replaced (a KD-tree's
  first 16 neighbours, then a heap; ``bench/bench_query.py``).
- **Inside.** The sign comes from the inside-outside function (exact). An SQ that contains
  the point has a negative distance and comes first (the deepest first).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._query_kernel import SQArrays, surface_order
from .grasp_sampling import SuperellipsePath
from .superquadric import Superquadric

FloatArray = NDArray[np.float64]

# Samples per SQ: 2000 puts the covering radius near 1 cm on a 0.5 m SQ, so the sample
# distance is within a few mm of the true one (tests: p95 < 6 mm, max < 12 mm on SQs up to 0.5 m across).
DEFAULT_SAMPLES = 2000


def _pnorm2(u: FloatArray, v: FloatArray, p: FloatArray) -> FloatArray:
    """(u^p + v^p)^(1/p) for u, v >= 0 without overflow (factor out the larger)."""
    hi = np.maximum(u, v)
    lo = np.minimum(u, v)
    safe = np.where(hi > 0.0, hi, 1.0)
    return hi * (1.0 + (lo / safe) ** p) ** (1.0 / p)


def even_surface_samples(sq: Superquadric, n: int) -> FloatArray:
    """About n canonical-frame surface points (m, 3), spread roughly evenly by area.

    The profile (eta) and each ring (omega) are sampled evenly in arc length, and each ring
    gets a number of points proportional to its size, so the flat faces of box-like SQs are
    covered as well as their edges (a uniform parameter grid bunches at the edges).
    """
    ax, ay, az = sq.scale
    e1, e2 = sq.epsilon
    a_r = 0.5 * (ax + ay)
    ring_path = SuperellipsePath(ax, ay, e2)
    profile_path = SuperellipsePath(a_r, az, e1)
    half_profile = 0.5 * profile_path.length
    # Spacing h such that (half_profile / h) rings of up to (ring length / h) points, whose
    # sizes average ~2/pi of the largest, make about n points.
    h = float(np.sqrt(half_profile * ring_path.length * 2.0 / np.pi / max(n, 8)))
    n_half = max(2, int(np.ceil(half_profile / h)))
    # A multiple of 4 samples of the closed profile, none on an axis (half-step offset):
    # exactly half of them have r > 0, and the poles are added explicitly.
    loop, _ = profile_path.samples(4 * ((n_half + 1) // 2))
    parts = [np.array([[0.0, 0.0, az], [0.0, 0.0, -az]])]
    for r, z in loop[loop[:, 0] > 0.0]:
        frac = float(r) / a_r
        m = int(round(frac * ring_path.length / h))
        if m <= 1:
            continue  # a ring smaller than the spacing: the pole covers it
        ring, _ = ring_path.samples(m)
        parts.append(np.column_stack([ring * frac, np.full(m, z)]))
    return np.vstack(parts)


class SuperquadricDistance:
    """Signed surface distance from a point to each of a fixed list of superquadrics.

    Parameters
    ----------
    sqs : list of Superquadric
        In the object frame [m].
    samples_per_sq : int
        Precomputed surface samples per SQ (about; see ``even_surface_samples``).
    """

    def __init__(self, sqs: list[Superquadric], samples_per_sq: int = DEFAULT_SAMPLES) -> None:
        self.n = len(sqs)
        self.rotation = np.array([sq.object_from_sq[:3, :3] for sq in sqs]).reshape(-1, 3, 3)
        self.origin = np.array([sq.object_from_sq[:3, 3] for sq in sqs]).reshape(-1, 3)
        scale = np.array([sq.scale for sq in sqs], dtype=np.float64).reshape(-1, 3)
        eps = np.array([sq.epsilon for sq in sqs], dtype=np.float64).reshape(-1, 2)
        self.inv_scale = 1.0 / scale
        # Every SQ lies inside its box [-a, a]^3 (each term of F is <= F), so inside the sphere
        # of radius |scale| about its centre: points outside it need no inside-outside test.
        self.bound_sq = np.einsum("si,si->s", scale, scale)
        self.p_outer = 2.0 / eps[:, 0]  # exponent of (r, |z|/az)
        self.p_inner = 2.0 / eps[:, 1]  # exponent of (|x|/ax, |y|/ay)
        local = [even_surface_samples(sq, samples_per_sq) for sq in sqs]
        # Object-frame samples of all SQs, contiguous per SQ: SQ i owns [start[i], start[i+1]).
        self.samples = (
            np.vstack(
                [p @ r.T + o for p, r, o in zip(local, self.rotation, self.origin, strict=True)]
            )
            if sqs
            else np.zeros((0, 3))
        )
        counts = np.array([len(p) for p in local], dtype=np.int64)
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        # Each SQ's samples lie within radius |scale| of its centre (see bound_sq), so
        # |p - centre| - |scale| is a lower bound of the distance to its nearest sample.
        self.bound = np.sqrt(self.bound_sq)
        self._all = np.ones(self.n, dtype=bool)
        self._arrays = SQArrays(
            self.rotation,
            self.origin,
            self.inv_scale,
            self.p_inner,
            self.p_outer,
            self.bound_sq,
            self.bound,
            self.samples,
            self.start,
        )

    def to_local(self, point: ArrayLike) -> FloatArray:
        """(3,) object-frame point -> (s, 3) the point in each SQ's canonical frame."""
        p = np.asarray(point, dtype=np.float64)
        local: FloatArray = np.einsum("sji,sj->si", self.rotation, p - self.origin)
        return local

    def radial_norm(self, local: FloatArray, which: NDArray[np.int64] | None = None) -> FloatArray:
        """F^(eps1/2) at canonical-frame points, one per SQ: < 1 inside.

        ``local`` is (s, 3), or (len(which), 3) for the SQs ``which``. The nested p-norm of
        (|x|/ax, |y|/ay, |z|/az), computed without overflow (F itself overflows far from a
        box-like SQ, its exponents reaching 200).
        """
        sel = slice(None) if which is None else which
        u = np.abs(local) * self.inv_scale[sel]
        return _pnorm2(_pnorm2(u[:, 0], u[:, 1], self.p_inner[sel]), u[:, 2], self.p_outer[sel])

    def inside(self, point: ArrayLike) -> NDArray[np.bool_]:
        """(s,) bool: the object-frame point (3,) is strictly inside each SQ."""
        p = np.asarray(point, dtype=np.float64)
        d = p - self.origin
        near = np.flatnonzero(np.einsum("si,si->s", d, d) < self.bound_sq)
        out = np.zeros(self.n, dtype=bool)
        if len(near):
            local = np.einsum("sji,sj->si", self.rotation[near], d[near])
            out[near] = self.radial_norm(local, near) < 1.0
        return out

    def distance(self, point: ArrayLike) -> FloatArray:
        """Signed sample distance [m] from one object-frame point (3,) to every SQ, (s,).

        Negative inside. Brute force over all samples, vectorised over the SQs (the reference
        the tests hold :meth:`order`'s compiled per-point loops to); :meth:`order` is the
        fast path.
        """
        p = np.asarray(point, dtype=np.float64)
        if self.n == 0:
            return np.zeros(0)
        diff = self.samples - p
        d2 = np.einsum("ij,ij->i", diff, diff)
        d = np.sqrt(np.minimum.reduceat(d2, self.start[:-1]))
        return np.where(self.inside(p), -d, d)

    def order(
        self,
        point: ArrayLike,
        weight: NDArray[np.int64] | None = None,
        need: int | None = None,
        candidates: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[np.int64], FloatArray]:
        """SQ indices (m,) nearest surface first and their signed sample distances (m,) [m].

        SQs containing the point come first (most negative distance first), then the others
        by increasing sample distance; equal distances by SQ index. Stops once the SQs
        returned hold ``need`` of ``weight`` (s,) (default: every SQ). Only ``candidates`` (s,)
        bool are visited.
        """
        p = np.ascontiguousarray(point, dtype=np.float64).reshape(3)
        w = (
            np.ones(self.n, dtype=np.int64)
            if weight is None
            else np.ascontiguousarray(weight, dtype=np.int64)
        )
        c = self._all if candidates is None else np.ascontiguousarray(candidates, dtype=bool)
        total = int(w.sum()) if need is None else int(need)
        return surface_order(p, self._arrays, c, w, total)

    def nearest_first(
        self, point: ArrayLike, candidates: NDArray[np.bool_] | None = None
    ) -> Iterator[tuple[int, float]]:
        """Yield (SQ index, signed distance [m]) nearest surface first (see :meth:`order`).

        Parameters
        ----------
        point : (3,) float
            Object-frame point [m].
        candidates : (s,) bool, optional
            Only these SQs are visited.
        """
        if self.n == 0:
            return
        ids, dist = self.order(point, candidates=candidates)
        yield from zip(ids.tolist(), dist.tolist(), strict=True)
