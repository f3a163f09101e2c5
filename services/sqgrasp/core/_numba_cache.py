"""Where numba caches the compiled kernels: a folder named by a hash of the source of its kernels.

numba invalidates a cached function only when its own file changes. A kernel compiled with
helpers from another module (``_refine_kernel`` and ``_lm_kernel`` use ``_mp_kernel``'s)
embeds their code, so after such a helper changes, the old cache still loads and runs the old
helper: seen here on 2026-12-17, where results differed in their last bits until the caches
were cleared. Naming the folder by the source makes any change start a fresh cache.

The folder lies under ``NUMBA_CACHE_DIR`` when that is set (the container sets it), else in
this package's ``__pycache__``. Folders of older sources are left behind (a few MB each).
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_PREFIX = "sqgrasp-kernels-"


def kernel_sources() -> list[Path]:
    """The modules a compiled kernel can depend on: every module of this package that
    defines one (``njit``) and the package modules those import (a kernel embeds jitted
    helpers and freezes module-level constants, such as ``constants.tol``, at compile time).
    Other modules cannot change a kernel, so editing them keeps the cache."""
    sources = {p.name: p.read_text() for p in _PACKAGE.glob("*.py")}
    kernels = {n for n, text in sources.items() if "njit" in text and n != Path(__file__).name}
    wanted = set(kernels)
    for n in kernels:
        for mod in re.findall(r"^from \.(\w*) import ([\w, ]+)", sources[n], flags=re.M):
            names = [mod[0]] if mod[0] else [m.split()[0] for m in mod[1].split(",") if m.strip()]
            wanted.update(f"{m}.py" for m in names if f"{m}.py" in sources)
    return [_PACKAGE / n for n in sorted(wanted)]


def cache_dir() -> str:
    """The cache folder for the current source of ``sqgrasp.core``."""
    digest = hashlib.sha1()
    for path in kernel_sources():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or str(_PACKAGE / "__pycache__")
    if os.path.basename(os.path.normpath(base)).startswith(_PREFIX):
        base = os.path.dirname(os.path.normpath(base))  # set by configure() in a parent process
    return os.path.join(base, f"{_PREFIX}{digest.hexdigest()[:12]}")


def configure() -> None:
    """Point numba's cache at :func:`cache_dir`; call before any kernel module is imported.

    numba reads ``NUMBA_CACHE_DIR`` when it is first imported, and ``numba.config.CACHE_DIR``
    when a cached function is defined, so both are set as the import state requires."""
    path = cache_dir()
    if "numba" in sys.modules:
        sys.modules["numba"].config.CACHE_DIR = path
    else:
        os.environ["NUMBA_CACHE_DIR"] = path
