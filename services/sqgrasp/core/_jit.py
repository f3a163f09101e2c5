"""How every numba kernel of the core is compiled: one set of options, typed decorators.

``nogil``: kernels run on the services' threads without holding the GIL; ``cache``: compiled
once per version of the core's source (``_numba_cache`` says where); no ``fastmath``, and
numpy's error model (a division by zero gives inf or NaN, as numpy would, never an
exception inside a kernel). The decorators return the function's own type, so the type
checker sees a kernel's signature rather than numba's untyped dispatcher.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba as nb

F = TypeVar("F", bound=Callable[..., Any])

JIT_OPTIONS: dict[str, Any] = {
    "nogil": True,
    "cache": True,
    "fastmath": False,
    "error_model": "numpy",
}


def kernel(func: F) -> F:
    """``numba.njit`` with :data:`JIT_OPTIONS`."""
    return cast(F, nb.njit(**JIT_OPTIONS)(func))


def parallel_kernel(func: F) -> F:
    """``numba.njit(parallel=True)`` with :data:`JIT_OPTIONS` (loops over ``numba.prange``)."""
    return cast(F, nb.njit(parallel=True, **JIT_OPTIONS)(func))
