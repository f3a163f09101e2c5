"""Distance from a point to superquadric surfaces, for ordering SQs nearest-first, cheaply.

Used by the nearest-grasp query to order SQs by the distance from the gripper to each SQ's
*surface* (the reference ordered them by centre distance, reference-notes §9.1 item 8).

Two ingredients:

- **Lower bound, all SQs at once.** In an SQ's canonical frame G(x) = F(x)^(eps1/2) - 1 (F the
  inside-outside function) is a nested p-norm of (|x|/ax, |y|/ay, |z|/az) minus 1, so G + 1 is
  positively 1-homogeneous and convex for eps <= 2. By Euler's relation G / |grad G| is the
  signed distance from the point to the tangent plane at its radial projection x / (G + 1), a
  supporting plane of the convex SQ; hence it never exceeds the true signed distance (outside
  and inside). One vectorised evaluation gives it for every SQ.
- **Distance, on demand.** The distance to the nearest of ~2000 precomputed surface samples
  per SQ, spread evenly by area (arc-length rings), from a small KD-tree per SQ. It is an upper
  bound of the true distance, larger by at most the samples' covering radius (a few mm on a
  0.5 m SQ; the tests measure the error against a 400k-sample brute force).

:meth:`SuperquadricDistance.nearest_first` visits SQs best-first: it refines SQs in order of
their lower bound and yields an SQ as soon as its sample distance is not above the next lower
bound, so it yields SQs exactly in the order of their sample distances while querying only the
few KD-trees that can matter.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .grasp_sampling import SuperellipsePath
from .superquadric import Superquadric

FloatArray = NDArray[np.float64]

# Samples per SQ: 2000 puts the covering radius near 1 cm on a 0.5 m SQ, so the sample
# distance is within ~3 mm (p95) of the true one; a KD-tree query stays ~5 us at this size.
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
    loop, _ = profile_path.samples(4 * ((n_half + 1) // 2))
    # The loop starts at (a_r, 0) and runs counter-clockwise: keep the half with r >= 0.
    half = loop[loop[:, 0] >= -1e-15]
    parts = []
    for r, z in half:
        frac = max(float(r), 0.0) / a_r
        m = int(round(frac * ring_path.length / h))
        if m <= 1:
            parts.append(np.array([[0.0, 0.0, z]]))  # a pole
            continue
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
        Precomputed surface samples per SQ.
    """

    def __init__(self, sqs: list[Superquadric], samples_per_sq: int = DEFAULT_SAMPLES) -> None:
        self.n = len(sqs)
        self.rotation = np.array([sq.object_from_sq[:3, :3] for sq in sqs]).reshape(-1, 3, 3)
        self.origin = np.array([sq.object_from_sq[:3, 3] for sq in sqs]).reshape(-1, 3)
        scale = np.array([sq.scale for sq in sqs], dtype=np.float64).reshape(-1, 3)
        eps = np.array([sq.epsilon for sq in sqs], dtype=np.float64).reshape(-1, 2)
        self.inv_scale = 1.0 / scale
        self.p_outer = 2.0 / eps[:, 0]  # exponent of (r, |z|/az)
        self.p_inner = 2.0 / eps[:, 1]  # exponent of (|x|/ax, |y|/ay)
        self.samples = [even_surface_samples(sq, samples_per_sq) for sq in sqs]
        self.trees = [cKDTree(s) for s in self.samples]

    def to_local(self, point: ArrayLike) -> FloatArray:
        """(3,) object-frame point -> (s, 3) the point in each SQ's canonical frame."""
        p = np.asarray(point, dtype=np.float64)
        return np.einsum("sji,sj->si", self.rotation, p - self.origin)

    def _g_and_grad(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """G (s,) and its gradient (s, 3) at canonical-frame points x (s, 3), one per SQ."""
        u = np.abs(x) * self.inv_scale
        r = _pnorm2(u[:, 0], u[:, 1], self.p_inner)
        n1 = _pnorm2(r, u[:, 2], self.p_outer)
        r_safe = np.where(r > 0.0, r, 1.0)
        n1_safe = np.where(n1 > 0.0, n1, 1.0)
        # dN1/dr * dr/du = (r/N1)^(p1-1) (u/r)^(p2-1) for x, y;  (w/N1)^(p1-1) for z.
        d_outer_r = (r / n1_safe) ** (self.p_outer - 1.0)
        d_inner = (u[:, :2] / r_safe[:, None]) ** (self.p_inner - 1.0)[:, None]
        grad = np.zeros_like(x)
        grad[:, :2] = d_outer_r[:, None] * d_inner
        grad[:, 2] = (u[:, 2] / n1_safe) ** (self.p_outer - 1.0)
        grad *= np.sign(x) * self.inv_scale
        return n1 - 1.0, grad

    def lower_bound(self, local: FloatArray) -> FloatArray:
        """Lower bound (s,) [m] of the signed distance, from canonical-frame points (s, 3)."""
        g, grad = self._g_and_grad(local)
        norm = np.sqrt(np.einsum("si,si->s", grad, grad))
        # Only the exact centre has a zero gradient: it is inside, deepest possible.
        return np.where(norm > 0.0, g / np.where(norm > 0.0, norm, 1.0), -np.inf)

    def sample_distance(self, i: int, local_point: FloatArray, inside: bool) -> float:
        """Signed distance [m] from a canonical-frame point (3,) to SQ i's nearest sample."""
        d, _ = self.trees[i].query(local_point)
        return -float(d) if inside else float(d)

    def distance(self, point: ArrayLike) -> FloatArray:
        """Signed sample distance [m] from one object-frame point (3,) to every SQ, (s,)."""
        local = self.to_local(point)
        inside = self.lower_bound(local) < 0.0
        return np.array([self.sample_distance(i, local[i], bool(inside[i])) for i in range(self.n)])

    def nearest_first(
        self, point: ArrayLike, candidates: NDArray[np.bool_] | None = None
    ) -> Iterator[tuple[int, float]]:
        """Yield (SQ index, signed distance [m]) nearest surface first, lazily.

        Parameters
        ----------
        point : (3,) float
            Object-frame point [m].
        candidates : (s,) bool, optional
            Only these SQs are visited.
        """
        local = self.to_local(point)
        bound = self.lower_bound(local)
        idx = np.arange(self.n) if candidates is None else np.flatnonzero(candidates)
        order = idx[np.argsort(bound[idx], kind="stable")]
        ready: list[tuple[float, int]] = []  # heap of refined (distance, index)
        for i in order:
            lb = float(bound[i])
            while ready and ready[0][0] <= lb:
                d, j = heapq.heappop(ready)
                yield j, d
            heapq.heappush(ready, (self.sample_distance(int(i), local[i], lb < 0.0), int(i)))
        while ready:
            d, j = heapq.heappop(ready)
            yield j, d
