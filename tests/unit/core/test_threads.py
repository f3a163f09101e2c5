"""The kernels' threading layer (core._threads): thread-safe or none."""

from __future__ import annotations

import subprocess
import sys

import numba

from sqgrasp.core import _threads

_PROBE = """
import numba.np.ufunc.parallel as parallel
def unavailable():
    raise ValueError("No threading layer could be loaded.")
parallel._launch_threads = unavailable
import numba
import sqgrasp.core._threads as threads
print(threads.PARALLEL, numba.config.THREADING_LAYER)
"""


def test_a_threadsafe_layer_or_none() -> None:
    """Here (libgomp present, two cores) the OpenMP layer runs; never numba's workqueue, which
    aborts on concurrent launches."""
    if _threads.PARALLEL:
        assert numba.config.THREADING_LAYER == "threadsafe"
        assert numba.threading_layer() in ("omp", "tbb")
    else:
        assert numba.config.THREADING_LAYER != "threadsafe"


def test_without_a_threadsafe_layer_the_serial_kernels_are_chosen() -> None:
    """A machine where no thread-safe layer loads: PARALLEL is False and numba's default
    layer is left in place (it compiles the threaded kernels, which then never launch)."""
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.split() == ["False", "default"]


def test_one_thread_means_serial() -> None:
    code = "import sqgrasp.core._threads as t; print(t.PARALLEL)"
    env = {"NUMBA_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
        env=env,
    )
    assert out.stdout.strip() == "False"
