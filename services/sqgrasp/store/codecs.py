"""Artifact payloads <-> domain objects: compressed npz, never pickle.

Every decoder loads with ``allow_pickle=False`` and checks the arrays it needs, so a payload
from an untrusted store cannot execute code and a malformed one raises ``InvalidInput``.
Round trips are exact (float64 kept as float64), so a value read back from the store gives
the same downstream results as the value computed in memory.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

from ..core.errors import InvalidInput
from ..core.mesh_io import own_colours
from ..core.sdf_grid import SDFGrid
from ..core.superquadric import Superquadric

if TYPE_CHECKING:
    from ..core.grasp_set import GraspSet
    from ..perception.references import ReferenceSet

CODEC_VERSION = 1


def _pack(kind: str, **arrays: Any) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, __codec__=np.array(f"{kind}/{CODEC_VERSION}"), **arrays)
    return buf.getvalue()


def _unpack(
    kind: str, payload: bytes, names: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as z:
            tag = str(z["__codec__"]) if "__codec__" in z.files else ""
            if tag != f"{kind}/{CODEC_VERSION}":
                raise InvalidInput(f"payload is not a {kind} artifact (codec tag {tag!r})")
            missing = [n for n in names if n not in z.files]
            if missing:
                raise InvalidInput(f"{kind} payload lacks arrays {missing}")
            return {n: z[n] for n in (*names, *optional) if n in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        if isinstance(err, InvalidInput):
            raise
        raise InvalidInput(f"{kind} payload cannot be decoded: {err}") from None


def _json_array(value: Any) -> np.ndarray:
    return np.array(json.dumps(value, sort_keys=True, default=str))


# --- mesh ---------------------------------------------------------------------------
def encode_mesh(mesh: trimesh.Trimesh) -> bytes:
    """vertices (n, 3) float64 [m], faces (m, 3) int (int32 when it fits: half the size), and
    the mesh's own colours when it has them (``vertex_colors`` (n, 3) or ``face_colors``
    (m, 3) uint8: ``core.mesh_io.own_colours``)."""
    faces = np.asarray(mesh.faces)
    fdt = np.int32 if len(mesh.vertices) < 2**31 else np.int64
    colours = own_colours(mesh)
    extra = {} if colours is None else {f"{colours[0]}_colors": colours[1]}
    return _pack(
        "mesh",
        vertices=np.asarray(mesh.vertices, dtype=np.float64),
        faces=faces.astype(fdt),
        **extra,
    )


def decode_mesh(payload: bytes) -> trimesh.Trimesh:
    a = _unpack("mesh", payload, ("vertices", "faces"), ("vertex_colors", "face_colors"))
    n, m = len(a["vertices"]), len(a["faces"])
    for name, count in (("vertex_colors", n), ("face_colors", m)):
        if name in a and (a[name].shape != (count, 3) or a[name].dtype != np.uint8):
            raise InvalidInput(f"mesh payload's {name} must be ({count}, 3) uint8")
    return trimesh.Trimesh(
        vertices=a["vertices"],
        faces=a["faces"].astype(np.int64),
        vertex_colors=a.get("vertex_colors"),
        face_colors=a.get("face_colors"),
        process=False,
    )


# --- SDF grid -----------------------------------------------------------------------
def encode_sdf(sdf: SDFGrid) -> bytes:
    return _pack(
        "sdf",
        values=sdf.values,
        origin=sdf.origin,
        spacing=np.float64(sdf.spacing),
        truncation=np.float64(sdf.truncation),
        info=_json_array(sdf.info),
    )


def decode_sdf(payload: bytes) -> SDFGrid:
    a = _unpack("sdf", payload, ("values", "origin", "spacing", "truncation", "info"))
    return SDFGrid(
        values=a["values"],
        origin=a["origin"],
        spacing=float(a["spacing"]),
        truncation=float(a["truncation"]),
        info=json.loads(str(a["info"])),
    )


# --- superquadric set ---------------------------------------------------------------
def encode_superquadrics(sqs: list[Superquadric]) -> bytes:
    """epsilon (n, 2), scale (n, 3), object_from_sq (n, 4, 4)."""
    n = len(sqs)
    eps = np.zeros((n, 2))
    scale = np.zeros((n, 3))
    pose = np.zeros((n, 4, 4))
    for i, sq in enumerate(sqs):
        eps[i], scale[i], pose[i] = sq.epsilon, sq.scale, sq.object_from_sq
    return _pack("superquadrics", epsilon=eps, scale=scale, object_from_sq=pose)


def decode_superquadrics(payload: bytes) -> list[Superquadric]:
    a = _unpack("superquadrics", payload, ("epsilon", "scale", "object_from_sq"))
    e, s, t = a["epsilon"], a["scale"], a["object_from_sq"]
    if not (
        e.ndim == 2 and e.shape[1] == 2 and s.shape == (len(e), 3) and t.shape == (len(e), 4, 4)
    ):
        raise InvalidInput(
            f"superquadrics payload has inconsistent shapes {e.shape}, {s.shape}, {t.shape}"
        )
    return [
        Superquadric((e[i, 0], e[i, 1]), (s[i, 0], s[i, 1], s[i, 2]), t[i]) for i in range(len(e))
    ]


# --- grasp set ----------------------------------------------------------------------
def encode_grasp_set(grasp_set: GraspSet) -> bytes:
    """The core's own compact encoding (GraspSet.to_bytes: npz, no pickle)."""
    return bytes(grasp_set.to_bytes())


def decode_grasp_set(payload: bytes) -> GraspSet:
    from ..core.grasp_set import GraspSet

    return GraspSet.from_bytes(payload)


# --- image bundle (model building input) --------------------------------------------
def encode_images(
    names: list[str], blobs: list[bytes], world_from_camera: list[np.ndarray | None]
) -> bytes:
    """Images as one uint8 buffer with offsets; poses (n, 4, 4) with a has_pose mask."""
    n = len(blobs)
    offsets = np.zeros(n + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(b) for b in blobs])
    poses = np.tile(np.eye(4), (n, 1, 1))
    has_pose = np.zeros(n, dtype=bool)
    for i, p in enumerate(world_from_camera):
        if p is not None:
            poses[i], has_pose[i] = p, True
    data = np.frombuffer(b"".join(blobs), dtype=np.uint8)
    return _pack(
        "images",
        names=_json_array(list(names)),
        offsets=offsets,
        data=data,
        poses=poses,
        has_pose=has_pose,
    )


def decode_images(payload: bytes) -> tuple[list[str], list[bytes], list[np.ndarray | None]]:
    a = _unpack("images", payload, ("names", "offsets", "data", "poses", "has_pose"))
    names = json.loads(str(a["names"]))
    off, raw = a["offsets"], a["data"].tobytes()
    blobs = [raw[off[i] : off[i + 1]] for i in range(len(off) - 1)]
    poses = [a["poses"][i] if a["has_pose"][i] else None for i in range(len(blobs))]
    return names, blobs, poses


# --- pose-estimation references ------------------------------------------------------
def encode_references(refs: ReferenceSet) -> bytes:
    """The views' keypoints concatenated (points (n, 3) float64, descriptors (n, 128)
    float16: half the bytes, 1e-3 of a unit descriptor; image channels (n,) int8) with
    per-view offsets and poses, and the surface samples. The descriptors are the one lossy part: the Engine always uses
    the decoded set, so stored and fresh sets answer alike."""
    offsets = np.zeros(len(refs.views) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(v.points) for v in refs.views])
    return _pack(
        "references",
        offsets=offsets,
        points=np.concatenate([v.points for v in refs.views]).astype(np.float64),
        descriptors=np.concatenate([v.descriptors for v in refs.views]).astype(np.float16),
        channel=np.concatenate([v.channel for v in refs.views]).astype(np.int8),
        poses=np.stack([v.object_from_camera for v in refs.views]),
        surface_points=refs.surface_points,
        surface_normals=refs.surface_normals,
        box=np.concatenate([refs.centre, [refs.radius]]),
        source=np.array(refs.source),
    )


def decode_references(payload: bytes) -> ReferenceSet:
    from ..perception.object_pose import LiftedView
    from ..perception.references import ReferenceSet

    names = ("offsets", "points", "descriptors", "poses", "surface_points", "surface_normals")
    a = _unpack("references", payload, (*names, "channel", "box", "source"))
    off = a["offsets"]
    n = int(off[-1]) if len(off) else -1
    if (
        len(off) < 2
        or a["points"].shape != (n, 3)
        or a["descriptors"].shape != (n, 128)
        or a["channel"].shape != (n,)
        or a["poses"].shape != (len(off) - 1, 4, 4)
        or a["box"].shape != (4,)
    ):
        raise InvalidInput("references payload has inconsistent array shapes")
    desc = a["descriptors"].astype(np.float32)
    views = tuple(
        LiftedView(a["points"][i:j], desc[i:j], a["poses"][k], a["channel"][i:j])
        for k, (i, j) in enumerate(zip(off[:-1], off[1:], strict=True))
    )
    return ReferenceSet(
        views,
        a["surface_points"],
        a["surface_normals"],
        a["box"][:3],
        float(a["box"][3]),
        str(a["source"]),
    )
