"""Geometry core: mesh intake, SDF, Marching Primitives, grasp sampling, validation, query.

Imports nothing from grpc or fastapi. Units are metres and radians; quaternions are
scalar-first (w, x, y, z); transforms are named ``a_from_b`` (maps points in b to a).
"""

from ._numba_cache import configure as _configure_kernel_cache

_configure_kernel_cache()
