"""Mesh intake: load OBJ/PLY/STL/OFF/GLB with an explicit unit scale, reject bad input early.

A file's own colours are kept (vertex or face colours; a texture image sampled at the
vertices): the rendered references of ``perception`` show an uploaded object in them.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from .constants import (
    MAX_MESH_BYTES,
    MAX_MESH_EXTENT_M,
    MAX_MESH_FACES,
    MAX_MESH_SCALE,
    MIN_MESH_EXTENT_M,
    MIN_MESH_SCALE,
)
from .errors import InvalidInput, ResourceExhausted
from .mesh_records import check_complete

SUPPORTED_FORMATS = ("obj", "ply", "stl", "off", "glb")
# Colours spanning fewer levels (of 255) in every channel are one colour (two default greys
# 100 and 102 from different materials): no pattern to see.
MIN_COLOUR_RANGE = 24


@dataclass(frozen=True)
class MeshStats:
    vertices: int
    faces: int
    bounds_min: tuple[float, float, float]
    bounds_max: tuple[float, float, float]
    extent_max: float
    watertight: bool
    components: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "vertices": self.vertices,
            "faces": self.faces,
            "bounds_min": list(self.bounds_min),
            "bounds_max": list(self.bounds_max),
            "extent_max": self.extent_max,
            "watertight": self.watertight,
            "components": self.components,
        }


def _format_of(name: str | None, file_type: str | None) -> str:
    ft = (file_type or (os.path.splitext(name)[1] if name else "")).lower().lstrip(".")
    if ft == "gltf":
        ft = "glb"
    if ft not in SUPPORTED_FORMATS:
        raise InvalidInput(
            f"mesh format {ft or '(none)'!r} not supported; use one of {SUPPORTED_FORMATS}"
        )
    return ft


def load_mesh_bytes(data: bytes, file_type: str, scale: float = 1.0) -> trimesh.Trimesh:
    """Parse mesh bytes of a given format and scale them to metres.

    Parameters
    ----------
    data : the file content.
    file_type : one of ``SUPPORTED_FORMATS``.
    scale : metres per file unit (e.g. 0.001 for millimetres).

    Raises
    ------
    InvalidInput for empty/unreadable or truncated data (``mesh_records``), non-finite
    vertices, bad indices, no faces, absurd sizes; ResourceExhausted when the file or mesh is too large.
    """
    ft = _format_of(None, file_type)
    if not isinstance(scale, (int, float)) or not MIN_MESH_SCALE <= scale <= MAX_MESH_SCALE:
        raise InvalidInput(
            f"scale must be in [{MIN_MESH_SCALE:g}, {MAX_MESH_SCALE:g}] metres per file unit, "
            f"got {scale!r}"
        )
    if not data:
        raise InvalidInput("mesh file is empty")
    if len(data) > MAX_MESH_BYTES:
        raise ResourceExhausted(f"mesh file is {len(data)} bytes; the limit is {MAX_MESH_BYTES}")
    check_complete(data, ft)  # a truncated text file: trimesh would keep what it could read
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=ft, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for malformed files
        raise InvalidInput(f"mesh file could not be parsed as {ft}: {err}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InvalidInput(f"mesh file holds no triangle mesh (parsed as {type(loaded).__name__})")
    return _checked(loaded, float(scale))


def load_mesh(
    path: str | os.PathLike[str], scale: float = 1.0, file_type: str | None = None
) -> trimesh.Trimesh:
    """Load a mesh file (format from ``file_type`` or the extension), scaled to metres."""
    p = os.fspath(path)
    ft = _format_of(p, file_type)
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_MESH_BYTES + 1)
    except OSError as err:
        raise InvalidInput(f"mesh file {p!r} cannot be read: {err.strerror}") from None
    return load_mesh_bytes(data, ft, scale)


def _checked(mesh: trimesh.Trimesh, scale: float) -> trimesh.Trimesh:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    if len(v) == 0:
        raise InvalidInput("mesh has no vertices")
    if f.ndim != 2 or len(f) == 0:
        raise InvalidInput("mesh has no faces")
    if f.shape[1] != 3:
        raise InvalidInput(f"mesh faces must be triangles, got {f.shape[1]} indices per face")
    if len(f) > MAX_MESH_FACES:
        raise ResourceExhausted(f"mesh has {len(f)} faces; the limit is {MAX_MESH_FACES}")
    if not np.all(np.isfinite(v)):
        bad = int(np.count_nonzero(~np.isfinite(v).all(axis=1)))
        raise InvalidInput(f"mesh has {bad} vertices with non-finite coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise InvalidInput(
            f"mesh face indices out of range: [{int(f.min())}, {int(f.max())}] for {len(v)} vertices"
        )
    v = v * scale
    extent = float((v.max(axis=0) - v.min(axis=0)).max())
    if extent > MAX_MESH_EXTENT_M:
        raise InvalidInput(
            f"mesh is {extent:.3g} m across after scale {scale}; the limit is {MAX_MESH_EXTENT_M} m (wrong unit?)"
        )
    if extent < MIN_MESH_EXTENT_M:
        raise InvalidInput(
            f"mesh is {extent:.3g} m across after scale {scale}; the minimum is {MIN_MESH_EXTENT_M} m (wrong unit?)"
        )
    out = trimesh.Trimesh(
        vertices=v, faces=f.astype(np.int64), process=False, **_colour_arrays(mesh, len(v), len(f))
    )
    # Degenerate (zero-area) faces carry no geometry; drop them rather than fail on them.
    area = out.area_faces
    if not np.all(area > 0):
        out.update_faces(area > 0)
        out.remove_unreferenced_vertices()
        if len(out.faces) == 0:
            raise InvalidInput("mesh has only zero-area faces")
    return out


def _colour_arrays(mesh: trimesh.Trimesh, n_vertices: int, n_faces: int) -> dict[str, Any]:
    """``vertex_colors`` or ``face_colors`` (k, 4) uint8 of a parsed file, for the checked
    mesh; nothing when the file has none (or colours that do not fit its counts)."""
    visual: Any = mesh.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        material = getattr(visual, "material", None)
        image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
        if image is None or getattr(visual, "uv", None) is None:
            # No image (a material's flat colour, or the stand-in trimesh makes when the
            # .mtl file is missing): nothing of the object's own look.
            return {}
        try:  # the texture image's colour at each vertex's UV
            visual = visual.to_color()
            kind = visual.kind
        except Exception:  # noqa: BLE001 - odd UVs or image: no colours
            return {}
    if kind == "vertex":
        c = np.asarray(visual.vertex_colors)
        return {"vertex_colors": c} if c.shape[:1] == (n_vertices,) else {}
    if kind == "face":
        c = np.asarray(visual.face_colors)
        return {"face_colors": c} if c.shape[:1] == (n_faces,) else {}
    return {}


def own_colours(mesh: trimesh.Trimesh) -> tuple[str, NDArray[np.uint8]] | None:
    """The mesh's own colours: ``("vertex", (n, 3))`` or ``("face", (m, 3))`` uint8 RGB, or
    None when it has none or (nearly) one colour everywhere: no channel spans
    ``MIN_COLOUR_RANGE`` levels (that gives an image nothing to match: the procedural
    texture stands in for it)."""
    visual: Any = mesh.visual
    kind = getattr(visual, "kind", None)  # None until colours are set: read nothing else
    if kind == "vertex":
        rgb = np.asarray(visual.vertex_colors)[:, :3]
    elif kind == "face":
        rgb = np.asarray(visual.face_colors)[:, :3]
    else:
        return None
    if len(rgb) == 0 or int(np.ptp(rgb, axis=0).max()) < MIN_COLOUR_RANGE:
        return None
    return kind, np.ascontiguousarray(rgb, dtype=np.uint8)


def mesh_stats(mesh: trimesh.Trimesh) -> MeshStats:
    """Counts, bounds [m], watertightness and number of connected parts."""
    lo, hi = mesh.bounds
    ncomp = int(
        trimesh.graph.connected_components(
            mesh.face_adjacency, nodes=np.arange(len(mesh.faces)), min_len=1
        ).__len__()
    )
    return MeshStats(
        vertices=len(mesh.vertices),
        faces=len(mesh.faces),
        bounds_min=tuple(float(x) for x in lo),  # type: ignore[arg-type]
        bounds_max=tuple(float(x) for x in hi),  # type: ignore[arg-type]
        extent_max=float((hi - lo).max()),
        watertight=bool(mesh.is_watertight),
        components=ncomp,
    )


def mesh_to_bytes(mesh: trimesh.Trimesh, file_type: str = "ply") -> bytes:
    """Serialise a mesh (binary PLY by default: compact and exact)."""
    out = mesh.export(file_type=file_type)
    return out.encode() if isinstance(out, str) else bytes(out)
