"""Content-addressed, versioned artifact ids.

An id is ``<kind>:sha256:<64 hex>``; the digest covers the canonical JSON of the kind, the
ids of the inputs, the parameters and the algorithm version, so the same request always
names the same artifact and a new algorithm version names a new one. Uploaded meshes are
keyed by their normalised content (vertices in metres + faces), not by the file bytes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..core.errors import InvalidInput

ID_RE = re.compile(r"^(?P<kind>[a-z][a-z0-9_]{0,31}):sha256:(?P<hex>[0-9a-f]{64})$")
KIND_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")

# Version of the mesh normalisation below (bump if the quantum or the byte layout changes).
MESH_KEY_VERSION = "1"
# Vertices are quantised to 10 nm before hashing: far below any scan resolution, far above
# float64 rounding, so 450 mm * 0.001 and 0.45 m hash the same.
MESH_QUANTUM_M = 1e-8


def to_jsonable(value: Any) -> Any:
    """Plain JSON types only; tuples -> lists, numpy -> Python, dataclasses -> dicts."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        if not math.isfinite(f):
            raise InvalidInput(f"artifact parameters must be finite, got {f}")
        return f
    if value is None or isinstance(value, str):
        return value
    raise InvalidInput(
        f"artifact parameter of type {type(value).__name__} has no canonical form: {value!r}"
    )


def canonical_json(value: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces) of parameters."""
    return json.dumps(to_jsonable(value), sort_keys=True, separators=(",", ":"), allow_nan=False)


def artifact_id(kind: str, inputs: list[str], params: dict[str, Any], version: str) -> str:
    """The id of the artifact of ``kind`` made from ``inputs`` with ``params`` by ``version``.

    Parameters
    ----------
    kind : artifact kind, lower-case (mesh, sdf, superquadrics, grasps, ...).
    inputs : ids of the input artifacts; order matters.
    params : everything else that changes the output (dataclasses, numpy values allowed).
    version : algorithm version string of the step that makes it.
    """
    if not KIND_RE.match(kind):
        raise InvalidInput(f"artifact kind must match {KIND_RE.pattern}, got {kind!r}")
    body = canonical_json(
        {"kind": kind, "inputs": list(inputs), "params": params, "version": str(version)}
    )
    return f"{kind}:sha256:{hashlib.sha256(body.encode()).hexdigest()}"


def parse_id(artifact: str) -> tuple[str, str]:
    """(kind, hex digest) of a well-formed id; InvalidInput otherwise."""
    m = ID_RE.match(artifact) if isinstance(artifact, str) else None
    if m is None:
        raise InvalidInput(f"not an artifact id (want '<kind>:sha256:<64 hex>'): {artifact!r}")
    return m["kind"], m["hex"]


def mesh_content_digest(vertices_m: ArrayLike, faces: ArrayLike) -> str:
    """sha256 hex of a mesh's normalised content: quantised vertices [m] and faces.

    vertices_m : (n, 3) float, metres. faces : (m, 3) int.
    """
    v = np.asarray(vertices_m, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise InvalidInput(f"mesh arrays must be (n, 3) and (m, 3), got {v.shape} and {f.shape}")
    q = np.round(v / MESH_QUANTUM_M).astype("<i8")
    h = hashlib.sha256()
    h.update(f"mesh-v{MESH_KEY_VERSION}:{len(q)}:{len(f)}:".encode())
    h.update(np.ascontiguousarray(q).tobytes())
    h.update(np.ascontiguousarray(f.astype("<i8")).tobytes())
    return h.hexdigest()


def mesh_id(
    vertices_m: ArrayLike, faces: ArrayLike, colours: tuple[str, ArrayLike] | None = None
) -> str:
    """Artifact id of an uploaded mesh: the same geometry in any unit file gives one id.

    colours : the mesh's own colours (``core.mesh_io.own_colours``: kind, (k, 3) uint8), if
    any; they are part of what is stored (its rendered references show them), so a coloured
    mesh has an id of its own. Without colours the id is the geometry's alone, as before.
    """
    digest = mesh_content_digest(vertices_m, faces)
    parents = [f"content:sha256:{digest}"]
    if colours is not None:
        rgb = np.ascontiguousarray(np.asarray(colours[1], dtype=np.uint8))
        h = hashlib.sha256(f"{colours[0]}:{rgb.shape}:".encode())
        h.update(rgb.tobytes())
        parents.append(f"colours:sha256:{h.hexdigest()}")
    return artifact_id("mesh", parents, {"quantum_m": MESH_QUANTUM_M}, MESH_KEY_VERSION)
