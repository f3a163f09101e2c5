"""Argument types and helpers shared by the ``sqgrasp`` sub-commands (``cli`` and the
sub-packages' ``cli`` modules import from here, never from each other)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from .core.errors import InvalidInput

# numpy and the core's transforms (scipy) load when an argument is parsed, not when the
# parser is built: ``sqgrasp --help`` imports neither.
if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray


def pose_arg(text: str) -> NDArray[np.float64]:
    """argparse type: 'x y z qw qx qy qz' (metres, scalar-first unit quaternion) -> (4, 4).

    Checked as every interface checks a pose (``core.transforms.pose_matrix``): finite,
    within range, the quaternion unit within ``tol.rotation``.
    """
    try:
        vals = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"want 7 numbers 'x y z qw qx qy qz', got {text!r}"
        ) from None
    if len(vals) != 7:
        raise argparse.ArgumentTypeError(f"want 7 numbers 'x y z qw qx qy qz', got {len(vals)}")
    from .core.transforms import pose_matrix

    try:
        return pose_matrix(vals[:3], vals[3:], name="pose")
    except InvalidInput as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def pose_text(t: NDArray[np.float64]) -> str:
    """(4, 4) -> 'x y z qw qx qy qz', 4 decimals (what :func:`pose_arg` reads)."""
    from .core.transforms import pq_from_matrix

    p, q = pq_from_matrix(t)
    return " ".join(f"{v:.4f}" for v in (*p, *q))


def engine_from_args(args: argparse.Namespace) -> Any:
    """The Engine on ``args.store`` (default: the settings' store), for the sub-commands.

    Its jobs run in this process (``inline_jobs``): a command waits for the work it causes,
    so it must never hand that work to an RQ worker that may not exist.
    """
    from .engine import create_engine  # on use: the engine pulls in the whole core
    from .settings import load_settings

    return create_engine(load_settings(store=args.store or None), inline_jobs=True)
