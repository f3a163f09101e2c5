"""Threads for the compiled kernels: numba's threading layer, chosen once, thread-safe only.

The Marching Primitives LM spreads the blocks of its largest sample sets (a chair seat's
13,000 samples) over the cores (``_mp_kernel.normal_equations``, ``parallel``); the blocks'
sums are added in block order afterwards, so the result is the serial one bit for bit. The
band pass of a large window (the seat's: 130,000 voxels) scans its x slabs on all cores and
joins them in slab order (``_mp_kernel.active_band``, ``parallel``), again the serial result.
Below ``PARALLEL_MIN_SAMPLES`` and ``PARALLEL_MIN_WINDOW`` a parallel launch costs more than it
saves.

- Layer: only a thread-safe one (TBB or OpenMP). The service fits meshes in several threads
  at once, and numba's fallback, the workqueue layer, aborts the process on concurrent
  launches. Without a thread-safe layer (no libgomp or TBB) ``PARALLEL`` is False and the
  serial kernels run.
- Waiting threads sleep (``OMP_WAIT_POLICY=PASSIVE``, unless already set): by default GNU
  OpenMP's idle threads spin, and on this 2-core machine a spinning thread slowed the
  single-threaded code beside it by up to 50% (measured 2026-12-17).
- GNU OpenMP is not fork safe: a process that forks after a parallel launch must not launch
  again in the child. Nothing here forks (the job worker runs jobs in process; uvicorn's
  workers are spawned).

Measured (2-core AMD EPYC, 2026-12-17, threaded and serial interleaved in one process, best
of 10 each, five processes): chair6 MP 0.239-0.256 s against 0.283-0.297 s (1.15-1.21x),
chair2 0.384-0.390 s against 0.389-0.409 s (1.01-1.05x: few of its fits are that large);
the refinement after it unchanged (its sample sets are small, and the waiting thread
sleeps). A threshold of 1,024 samples gave 0.94-1.15x, less steady. The threaded band pass
on top (windows of 16,384 voxels or more): chair6 1.04-1.09x more, chair2 1.00x (32,768:
no gain; 8,192: 1.04-1.10x on chair6, the same on chair2).
"""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before libgomp is loaded

import numba  # noqa: E402 - after the environment it reads

PARALLEL_MIN_SAMPLES = 4096  # LM sample sets at least this large use both cores
PARALLEL_MIN_WINDOW = 16384  # band-pass windows [voxels] at least this large use both cores


def _start_threadsafe_layer() -> bool:
    """Select a thread-safe threading layer and start it, as numba's first parallel launch
    would (so the choice, and any failure, happens here, not inside a decomposition); False,
    with numba's default left in place, if none loads (no libgomp, no usable TBB)."""
    config: Any = numba.config  # numba's settings, module attributes set at its import
    if (config.NUMBA_NUM_THREADS or 1) < 2:
        return False
    from numba.np.ufunc import parallel

    previous = config.THREADING_LAYER
    config.THREADING_LAYER = "threadsafe"
    try:
        parallel._launch_threads()
    except Exception:  # noqa: BLE001 - a probe: any failure to load means no such layer
        config.THREADING_LAYER = previous
        return False
    return True


PARALLEL = _start_threadsafe_layer()
