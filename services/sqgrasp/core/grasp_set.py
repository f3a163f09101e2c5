"""The precomputed, validated grasp set of one (mesh, SDF params, MP params, gripper).

Serialised as a compressed ``.npz`` with ``allow_pickle=False`` on read: plain arrays only,
so a stored set never executes code and does not depend on the numpy version's pickles.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInput

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Reasons a candidate carries; "ok" iff valid ("floater": not validated, on a small detached
#: piece of the mesh, ``core.floaters``; "shifted": a copy of it shifted by the hand's position
#: error fails, ``ValidationParams.shift_m``).
REASONS = ("ok", "collision", "antipodal", "width", "floater", "shifted")
_FORMAT_VERSION = 1
_KEYS = ("format_version", "object_from_grasp", "superquadric_index", "valid", "reason", "gripper")


@dataclass(frozen=True)
class GraspSet:
    """Grasp candidates with their validation outcome.

    Attributes
    ----------
    object_from_grasp : (n, 4, 4) float
        Candidate poses in the object frame [m], in the grasp frame (``core.gripper``).
    superquadric_index : (n,) int64
        SQ each candidate was sampled on.
    valid : (n,) bool
    reason : (n,) str
        "ok" for valid candidates, otherwise why it failed (e.g. "collision", "antipodal",
        "width"). Any short string is accepted so validators can be more specific.
    gripper : str
        Name of the gripper the set was validated for.
    """

    object_from_grasp: FloatArray
    superquadric_index: IntArray
    valid: BoolArray
    reason: list[str] | NDArray[np.str_]
    gripper: str

    def __post_init__(self) -> None:
        poses = np.asarray(self.object_from_grasp, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise InvalidInput(f"GraspSet.object_from_grasp must be (n, 4, 4), got {poses.shape}")
        n = len(poses)
        if not np.all(np.isfinite(poses)):
            raise InvalidInput("GraspSet.object_from_grasp has non-finite values")
        index = np.asarray(self.superquadric_index)
        if index.shape != (n,) or (n and not np.issubdtype(index.dtype, np.integer)):
            raise InvalidInput(
                f"GraspSet.superquadric_index must be ({n},) int, got {index.shape} {index.dtype}"
            )
        if n and index.min() < 0:
            raise InvalidInput(f"GraspSet.superquadric_index must be >= 0, got {index.min()}")
        valid = np.asarray(self.valid)
        if valid.shape != (n,) or (n and valid.dtype != np.bool_):
            raise InvalidInput(
                f"GraspSet.valid must be ({n},) bool, got {valid.shape} {valid.dtype}"
            )
        reason = np.asarray(self.reason, dtype=np.str_)
        if reason.shape != (n,):
            raise InvalidInput(f"GraspSet.reason must have shape ({n},), got {reason.shape}")
        ok = reason == "ok"
        if np.any(ok != valid):
            bad = int(np.flatnonzero(ok != valid)[0])
            raise InvalidInput(
                f"GraspSet: reason must be 'ok' exactly for valid grasps; grasp {bad} has "
                f"valid={bool(valid[bad])} reason={reason[bad]!r}"
            )
        object.__setattr__(self, "object_from_grasp", poses)
        object.__setattr__(self, "superquadric_index", index.astype(np.int64))
        object.__setattr__(self, "valid", valid.astype(bool))
        object.__setattr__(self, "reason", reason)
        object.__setattr__(self, "gripper", str(self.gripper))

    def __len__(self) -> int:
        return len(self.valid)

    @property
    def n_valid(self) -> int:
        return int(np.count_nonzero(self.valid))

    def reason_counts(self) -> dict[str, int]:
        """How many candidates carry each reason, e.g. {"ok": 40, "collision": 10}."""
        names, counts = np.unique(self.reason, return_counts=True)
        return {str(k): int(v) for k, v in zip(names, counts, strict=True)}

    def to_bytes(self) -> bytes:
        """Compressed npz of plain arrays (no pickled objects)."""
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            format_version=np.int64(_FORMAT_VERSION),
            object_from_grasp=self.object_from_grasp,
            superquadric_index=self.superquadric_index,
            valid=self.valid,
            reason=self.reason,
            gripper=np.str_(self.gripper),
        )
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> GraspSet:
        """Inverse of :meth:`to_bytes`; raises InvalidInput on anything else."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                missing = [k for k in _KEYS if k not in npz.files]
                if missing:
                    raise InvalidInput(f"grasp set bytes lack arrays {missing}")
                arrays: dict[str, Any] = {k: npz[k] for k in _KEYS}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
            if isinstance(err, InvalidInput):
                raise
            raise InvalidInput(f"not a serialised grasp set ({len(data)} bytes): {err}") from None
        version = int(arrays.pop("format_version"))
        if version != _FORMAT_VERSION:
            raise InvalidInput(
                f"grasp set format version {version} unsupported (want {_FORMAT_VERSION})"
            )
        arrays["gripper"] = str(arrays["gripper"])
        return cls(**arrays)
