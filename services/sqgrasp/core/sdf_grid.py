"""The signed-distance grid shared by the SDF builder, Marching Primitives and validation.

The grid is regular and axis-aligned: sample ``(i, j, k)`` lies exactly at
``origin + spacing * (i, j, k)`` [m]. ``values[i, j, k]`` is the (truncated) signed distance
there [m], negative inside. The stored coordinates are the sampling coordinates; nothing
is stretched (the reference's header claimed a 1% larger range than it sampled).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInput

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SDFGrid:
    """values : (nx, ny, nz) float, metres; origin : (3,) metres; spacing : metres."""

    values: FloatArray = field(repr=False)
    origin: FloatArray
    spacing: float
    truncation: float  # |values| <= truncation everywhere (metres)
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.values, dtype=np.float64)
        if v.ndim != 3 or min(v.shape) < 2:
            raise InvalidInput(f"SDF values must be a 3-D grid, got shape {v.shape}")
        o = np.asarray(self.origin, dtype=np.float64)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise InvalidInput(f"SDF origin must be finite (3,), got {o}")
        if not (np.isfinite(self.spacing) and self.spacing > 0):
            raise InvalidInput(f"SDF spacing must be > 0, got {self.spacing}")
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "origin", o)
        object.__setattr__(self, "spacing", float(self.spacing))
        object.__setattr__(self, "truncation", float(self.truncation))

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.values.shape
        return (int(s[0]), int(s[1]), int(s[2]))

    def axes(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The three 1-D coordinate arrays [m] of the samples."""
        n = self.shape
        return tuple(self.origin[d] + self.spacing * np.arange(n[d]) for d in range(3))

    def points(self) -> FloatArray:
        """(nx*ny*nz, 3) sample coordinates [m] in C order (index k fastest)."""
        gx, gy, gz = np.meshgrid(*self.axes(), indexing="ij")
        return np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)

    def upper(self) -> FloatArray:
        """(3,) coordinate of the last sample on each axis [m]."""
        return self.origin + self.spacing * (np.asarray(self.shape) - 1)

    def sample(self, points: NDArray[np.float64]) -> FloatArray:
        """Trilinear interpolation of the SDF at (n, 3) points [m]; outside the grid: +truncation."""
        from scipy.ndimage import map_coordinates

        p = (np.asanyarray(points, dtype=np.float64) - self.origin) / self.spacing
        out: FloatArray = map_coordinates(
            self.values, p.T, order=1, mode="constant", cval=self.truncation
        )
        return out

    def gradient(self, points: NDArray[np.float64]) -> FloatArray:
        """(n, 3) central-difference gradient of the trilinear SDF at points (unnormalised)."""
        h = 0.5 * self.spacing
        p = np.asanyarray(points, dtype=np.float64)
        g = np.zeros_like(p)
        for d in range(3):
            off = np.zeros(3)
            off[d] = h
            g[:, d] = (self.sample(p + off) - self.sample(p - off)) / (2 * h)
        return g
