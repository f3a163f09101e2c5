"""Superquadrics: parameters, inside-outside function, radial distance, surface samples.

A superquadric has shape exponents (eps1, eps2) in (0, 2), semi-axes (ax, ay, az) > 0 [m]
and a pose ``object_from_sq`` (4, 4). In its canonical frame

    F(x) = ((x/ax)^(2/eps2) + (y/ay)^(2/eps2))^(eps2/eps1) + (z/az)^(2/eps1),

and the surface is F = 1. Marching Primitives' rows are
``[eps1, eps2, ax, ay, az, euler_z, euler_y, euler_x, tx, ty, tz]`` with
``R = Rz(euler_z) Ry(euler_y) Rx(euler_x)`` (intrinsic ZYX; scipy ``'ZYX'``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .constants import tol
from .errors import InvalidInput
from .transforms import matrix_from_pq, pq_from_matrix

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Superquadric:
    """One superquadric primitive in the object frame (metres)."""

    epsilon: tuple[float, float]
    scale: tuple[float, float, float]
    object_from_sq: FloatArray = field(repr=False)

    def __post_init__(self) -> None:
        e = np.asarray(self.epsilon, dtype=np.float64)
        a = np.asarray(self.scale, dtype=np.float64)
        if (
            e.shape != (2,)
            or not np.all(np.isfinite(e))
            or np.any(e <= 0)
            or np.any(e >= 2.0 + 1e-9)
        ):
            raise InvalidInput(
                f"superquadric epsilon must be two values in (0, 2), got {self.epsilon}"
            )
        if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise InvalidInput(
                f"superquadric scale must be three positive values, got {self.scale}"
            )
        t = np.asarray(self.object_from_sq, dtype=np.float64)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise InvalidInput(
                f"superquadric object_from_sq must be a finite (4, 4), got {t.shape}"
            )
        object.__setattr__(self, "epsilon", (float(e[0]), float(e[1])))
        object.__setattr__(self, "scale", (float(a[0]), float(a[1]), float(a[2])))
        object.__setattr__(self, "object_from_sq", t)

    # --- construction / conversion -----------------------------------------------------
    @classmethod
    def from_pq(
        cls, epsilon: ArrayLike, scale: ArrayLike, position: ArrayLike, quat_wxyz: ArrayLike
    ) -> Superquadric:
        e, a = np.asarray(epsilon, dtype=float), np.asarray(scale, dtype=float)
        return cls((e[0], e[1]), (a[0], a[1], a[2]), matrix_from_pq(position, quat_wxyz))

    @classmethod
    def from_mp_row(cls, row: ArrayLike) -> Superquadric:
        """Build from an 11-value Marching Primitives row (intrinsic ZYX Euler angles)."""
        x = np.asarray(row, dtype=np.float64)
        if x.shape != (11,):
            raise InvalidInput(f"MP row must have 11 values, got shape {x.shape}")
        t = np.eye(4)
        t[:3, :3] = Rotation.from_euler("ZYX", x[5:8]).as_matrix()
        t[:3, 3] = x[8:11]
        eps = np.clip(x[0:2], tol.min_epsilon, 2.0)
        return cls((eps[0], eps[1]), (x[2], x[3], x[4]), t)

    def to_mp_row(self) -> FloatArray:
        """Inverse of :meth:`from_mp_row` (intrinsic ZYX both ways)."""
        eul = Rotation.from_matrix(self.object_from_sq[:3, :3]).as_euler("ZYX")
        return np.concatenate([self.epsilon, self.scale, eul, self.object_from_sq[:3, 3]])

    @property
    def position(self) -> FloatArray:
        return self.object_from_sq[:3, 3].copy()

    @property
    def rotation(self) -> FloatArray:
        """(3, 3) ``object_from_sq`` rotation; column k is the SQ's k-th axis in the object frame."""
        return self.object_from_sq[:3, :3].copy()

    def to_dict(self) -> dict[str, Any]:
        """JSON shape used by the CLI: epsilon, scale, position, orientation (w, x, y, z)."""
        pos, quat = pq_from_matrix(self.object_from_sq)
        return {
            "epsilon": list(self.epsilon),
            "scale": list(self.scale),
            "position": pos.tolist(),
            "orientation": quat.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Superquadric:
        return cls.from_pq(d["epsilon"], d["scale"], d["position"], d["orientation"])

    # --- geometry ---------------------------------------------------------------------
    def to_local(self, points_object: ArrayLike) -> FloatArray:
        """(n, 3) object-frame points -> (n, 3) points in the SQ's canonical frame."""
        p = np.asanyarray(points_object, dtype=np.float64)
        rot = self.object_from_sq[:3, :3]
        return (p - self.object_from_sq[:3, 3]) @ rot

    def inside_outside(self, points_object: ArrayLike) -> FloatArray:
        """F(x) at (n, 3) object-frame points: < 1 inside, 1 on the surface, > 1 outside."""
        return inside_outside_local(self.to_local(points_object), self.epsilon, self.scale)

    def radial_distance(self, points_object: ArrayLike) -> FloatArray:
        """Marching Primitives' radial signed distance ``|p|(1 - F^(-eps1/2))`` [m], (n,).

        Negative inside. Exact on the ray through the centre, a good approximation near the
        surface, which is where it is used.
        """
        local = self.to_local(points_object)
        f = np.maximum(
            inside_outside_local(local, self.epsilon, self.scale), tol.min_inside_outside
        )
        e1 = max(self.epsilon[0], tol.min_epsilon)
        d: FloatArray = np.linalg.norm(local, axis=1) * (1.0 - f ** (-e1 / 2.0))
        return d

    def surface_points(self, n_eta: int = 50, n_omega: int = 50) -> FloatArray:
        """(n_eta * n_omega, 3) object-frame points on the surface by the spherical product."""
        eta = np.linspace(-np.pi / 2, np.pi / 2, n_eta)
        omega = np.linspace(-np.pi, np.pi, n_omega)
        eta_g, om_g = np.meshgrid(eta, omega, indexing="ij")
        local = spherical_product(eta_g.ravel(), om_g.ravel(), self.epsilon, self.scale)
        return local @ self.object_from_sq[:3, :3].T + self.object_from_sq[:3, 3]

    def volume(self) -> float:
        """Closed-form volume [m^3] (Jaklic et al.): 2 a1 a2 a3 e1 e2 B(e1/2+1, e1) B(e2/2, e2/2)."""
        from scipy.special import beta

        e1, e2 = self.epsilon
        ax, ay, az = self.scale
        return float(2 * ax * ay * az * e1 * e2 * beta(e1 / 2 + 1, e1) * beta(e2 / 2, e2 / 2))


def signed_power(base: ArrayLike, exponent: float) -> FloatArray:
    """sign(b) |b|^e, the building block of the spherical product."""
    b = np.asanyarray(base, dtype=np.float64)
    return np.sign(b) * np.abs(b) ** exponent


def spherical_product(
    eta: ArrayLike, omega: ArrayLike, epsilon: tuple[float, float], scale: ArrayLike
) -> FloatArray:
    """Canonical-frame surface points (n, 3) at parameters eta in [-pi/2, pi/2], omega in [-pi, pi]."""
    e1, e2 = epsilon
    a = np.asanyarray(scale, dtype=np.float64)
    eta = np.asanyarray(eta, dtype=np.float64)
    omega = np.asanyarray(omega, dtype=np.float64)
    ce, se = signed_power(np.cos(eta), e1), signed_power(np.sin(eta), e1)
    co, so = signed_power(np.cos(omega), e2), signed_power(np.sin(omega), e2)
    return np.stack([a[0] * ce * co, a[1] * ce * so, a[2] * se], axis=-1)


def inside_outside_local(
    points_local: ArrayLike, epsilon: tuple[float, float], scale: ArrayLike
) -> FloatArray:
    """F at (n, 3) canonical-frame points (see module docstring)."""
    p = np.abs(np.asanyarray(points_local, dtype=np.float64))
    a = np.asanyarray(scale, dtype=np.float64)
    e1 = max(float(epsilon[0]), tol.min_epsilon)
    e2 = max(float(epsilon[1]), tol.min_epsilon)
    # Far outside a box-like SQ the powers overflow to inf, which is the right answer
    # (F > 1: outside); only the warning is silenced.
    with np.errstate(over="ignore"):
        xy = (p[:, 0] / a[0]) ** (2.0 / e2) + (p[:, 1] / a[1]) ** (2.0 / e2)
        f: FloatArray = xy ** (e2 / e1) + (p[:, 2] / a[2]) ** (2.0 / e1)
        return f


def superquadrics_inside(sqs: list[Superquadric], points_object: ArrayLike) -> NDArray[np.bool_]:
    """(n,) bool: is each object-frame point inside the union of the superquadrics."""
    p = np.asanyarray(points_object, dtype=np.float64)
    inside = np.zeros(len(p), dtype=bool)
    for sq in sqs:
        # F is only evaluated in the SQ's bounding box (F > 1 everywhere outside it).
        half = np.abs(sq.object_from_sq[:3, :3]) @ np.asarray(sq.scale)
        centre = sq.object_from_sq[:3, 3]
        near = np.flatnonzero(np.all(np.abs(p - centre) <= half, axis=1) & ~inside)
        inside[near[sq.inside_outside(p[near]) <= 1.0]] = True
    return inside
