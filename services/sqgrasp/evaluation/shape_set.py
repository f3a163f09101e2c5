"""A broad set of large objects for judging the decomposition, with independent ground truth.

Thirty-five procedural objects: the evaluation's categories (:mod:`.objects`: chairs, folding
chairs, carts, buckets, boxes, suitcases, tables) and the thin-part ones of
:mod:`.thin_objects` (slatted chairs, stools, ladders, tube racks, tables with 1.5 cm
aprons, a bookshelf with a 3 mm back, an A-frame sign of 4 mm boards, a hand truck, a slat
crate, a garment rack, chairs with a bent plywood back, a smooth-walled pail). Each is a soup of overlapping watertight parts, and some are made
uglier the way downloaded and scanned meshes are:

- ``soup``: every face has its own vertices, 30% of the faces are flipped, 15% duplicated
  (double-sided);
- ``open``: the floor caps of every part removed (open boundaries where the object stands)
  and 0.5% of the other faces missing;
- ``dense``: subdivided to 100k-700k faces.

Ground truth is the union of the watertight parts themselves (``solid_occupancy``), tested
by their face planes (convex parts) or ray parity (tori, rings): independent of the SDF the
decomposition computes. Frame: metres, z up, floor at z = 0, footprint centred on z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

from ..core.errors import InvalidInput
from ..core.superquadric import Superquadric, superquadrics_inside
from .objects import BUILDERS
from .thin_objects import THIN_BUILDERS

FloatArray = NDArray[np.float64]

#: (name, category, seed, variant) of every object in the set.
SET_SPEC: tuple[tuple[str, str, int, str], ...] = (
    ("chair_a", "chair", 11, "clean"),
    ("chair_b", "chair", 12, "soup"),
    ("chair_c", "chair", 13, "dense"),
    ("folding_chair_a", "folding_chair", 11, "clean"),
    ("folding_chair_b", "folding_chair", 12, "open"),
    ("cart_a", "cart", 11, "clean"),
    ("cart_b", "cart", 12, "soup"),
    ("bucket_a", "bucket", 11, "clean"),
    ("bucket_b", "bucket", 12, "open"),
    ("box_a", "box", 11, "clean"),
    ("box_b", "box", 12, "clean"),
    ("suitcase_a", "suitcase", 11, "soup"),
    ("table_a", "table", 11, "clean"),
    ("table_b", "table", 12, "dense"),
    ("slat_chair_a", "slat_chair", 11, "clean"),
    ("slat_chair_b", "slat_chair", 12, "soup"),
    ("slat_chair_c", "slat_chair", 13, "dense"),
    ("slat_chair_d", "slat_chair", 14, "open"),
    ("stool_a", "stool", 11, "clean"),
    ("stool_b", "stool", 12, "soup"),
    ("ladder_a", "ladder", 11, "clean"),
    ("ladder_b", "ladder", 12, "open"),
    ("tube_rack_a", "tube_rack", 11, "clean"),
    ("tube_rack_b", "tube_rack", 12, "soup"),
    ("apron_table_a", "apron_table", 11, "clean"),
    ("apron_table_b", "apron_table", 12, "dense"),
    ("bookshelf_a", "bookshelf", 11, "clean"),
    ("sign_board_a", "sign_board", 11, "clean"),
    ("hand_truck_a", "hand_truck", 11, "clean"),
    ("slat_crate_a", "slat_crate", 11, "soup"),
    ("clothes_rack_a", "clothes_rack", 11, "clean"),
    ("slat_chair_e", "slat_chair", 15, "dense"),
    ("bentwood_chair_a", "bentwood_chair", 11, "clean"),
    ("bentwood_chair_b", "bentwood_chair", 12, "soup"),
    ("pail_a", "pail", 11, "open"),
)
#: Face counts the ``dense`` variants are subdivided to (at least), by object name.
DENSE_FACES: dict[str, int] = {
    "chair_c": 150_000,
    "table_b": 100_000,
    "slat_chair_c": 700_000,
    "apron_table_b": 300_000,
    "slat_chair_e": 100_000,
}


@dataclass(frozen=True)
class SetObject:
    """One object of the set: ``mesh`` is what the decomposition sees [m]; ``solids`` the
    watertight parts whose union is the true occupancy (same frame)."""

    name: str
    category: str
    variant: str
    mesh: trimesh.Trimesh
    solids: list[trimesh.Trimesh]


def set_names() -> list[str]:
    return [s[0] for s in SET_SPEC]


def _soup(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    faces = mesh.faces.copy()
    flip = rng.random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    dup = faces[rng.random(len(faces)) < 0.15][:, ::-1]
    faces = np.vstack([faces, dup])
    verts = mesh.vertices[faces.reshape(-1)]  # one vertex per face corner
    return trimesh.Trimesh(verts, np.arange(len(verts)).reshape(-1, 3), process=False)


def _open(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    tri = mesh.vertices[mesh.faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    down = normals[:, 2] < -0.99 * np.maximum(norm, 1e-30)
    floor_cap = down & (tri[:, :, 2].max(axis=1) < mesh.bounds[0, 2] + 1e-6)
    keep = ~floor_cap & (rng.random(len(tri)) >= 0.005)
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


def _dense(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """Midpoint-subdivided to about ``faces`` faces; the last pass splits only some faces
    (T-junctions, as in many downloaded models)."""
    v, f = mesh.vertices, mesh.faces
    while 4 * len(f) <= faces:
        v, f = trimesh.remesh.subdivide(v, f)
    if len(f) < faces:
        v, f = trimesh.remesh.subdivide(v, f, face_index=np.arange(-(-(faces - len(f)) // 3)))
    return trimesh.Trimesh(v, f, process=False)


#: The categories of :func:`fresh_specs`, in the order that sets their variants (the order of
#: the first such check, 2026-12-24, so that its figures can be rerun).
FRESH_CATEGORIES: tuple[str, ...] = (
    "chair", "folding_chair", "slat_chair", "stool", "bentwood_chair", "apron_table", "table",
    "ladder", "cart", "box", "suitcase", "tube_rack", "hand_truck", "slat_crate",
    "clothes_rack", "sign_board", "bookshelf", "bucket", "pail",
)  # fmt: skip


def fresh_specs(seeds: list[int]) -> tuple[tuple[str, str, int, str], ...]:
    """Objects nobody tuned on, as ``SET_SPEC`` rows: every category of the set at each of
    ``seeds`` (none of the set's own), named ``<category>_s<seed>``, the variant turning
    clean / soup / open with the category and the seed."""
    own = {s[2] for s in SET_SPEC}
    if any(seed in own for seed in seeds):
        raise InvalidInput(f"seeds {sorted(own)} build the set itself; pick others")
    variants = ("clean", "soup", "open")
    return tuple(
        (f"{c}_s{seed}", c, seed, variants[(i + j) % 3])
        for i, c in enumerate(FRESH_CATEGORIES)
        for j, seed in enumerate(seeds)
    )


def load_set_object(name: str) -> SetObject:
    """Build one object of the set by name (deterministic)."""
    spec = {s[0]: s for s in SET_SPEC}.get(name)
    if spec is None:
        raise InvalidInput(f"unknown set object {name!r}; known: {', '.join(set_names())}")
    return load_spec(spec)


def load_spec(spec: tuple[str, str, int, str]) -> SetObject:
    """Build the object of one ``SET_SPEC``-style row (name, category, seed, variant)."""
    name, category, seed, variant = spec
    builder = BUILDERS.get(category) or THIN_BUILDERS[category]
    rng = np.random.default_rng([seed, len(category)])
    clean = builder(rng)
    solids = list(clean.metadata["solids"])
    lo, hi = clean.bounds
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    clean.apply_translation(shift)
    for s in solids:
        s.apply_translation(shift)
    if variant == "soup":
        mesh = _soup(clean, rng)
    elif variant == "open":
        mesh = _open(clean, rng)
    elif variant == "dense":
        mesh = _dense(clean, DENSE_FACES[name])
    else:
        mesh = clean
    return SetObject(name, category, variant, mesh, solids)


def solid_occupancy(solids: list[trimesh.Trimesh], points: FloatArray) -> NDArray[np.bool_]:
    """(n,) bool: points [m] inside the union of the watertight ``solids``.

    Convex parts by their face planes (exact for the polyhedron), others by ray parity
    (``trimesh.Trimesh.contains``); each part only for the points in its bounding box.
    """
    pts = np.asarray(points, dtype=np.float64)
    inside = np.zeros(len(pts), dtype=bool)
    for s in solids:
        lo, hi = s.bounds
        cand = np.flatnonzero(np.all((pts >= lo - 1e-12) & (pts <= hi + 1e-12), axis=1) & ~inside)
        if len(cand) == 0:
            continue
        p = pts[cand]
        if s.is_convex:
            normals = s.face_normals
            offsets = np.einsum("fi,fi->f", normals, s.vertices[s.faces[:, 0]])
            hit = np.all(p @ normals.T <= offsets + 1e-12, axis=1)
        else:
            hit = s.contains(p)
        inside[cand[hit]] = True
    return inside


def true_volume_iou(
    sqs: list[Superquadric], solids: list[trimesh.Trimesh], n: int = 400_000, seed: int = 0
) -> float:
    """Volume IoU of the SQ union and the solids' union, at ``n`` uniform random points.

    The points fill the box holding every solid and every SQ's bounding box. Standard error
    about ``sqrt(iou (1 - iou) / m)``, m the points in the union.
    """
    lo = np.min([s.bounds[0] for s in solids], axis=0)
    hi = np.max([s.bounds[1] for s in solids], axis=0)
    for sq in sqs:
        half = np.abs(sq.object_from_sq[:3, :3]) @ np.asarray(sq.scale)
        lo = np.minimum(lo, sq.object_from_sq[:3, 3] - half)
        hi = np.maximum(hi, sq.object_from_sq[:3, 3] + half)
    pts = lo + np.random.default_rng(seed).random((n, 3)) * (hi - lo)
    truth = solid_occupancy(solids, pts)
    pred = superquadrics_inside(sqs, pts) if sqs else np.zeros(n, dtype=bool)
    union = int(np.count_nonzero(truth | pred))
    return 1.0 if union == 0 else float(np.count_nonzero(truth & pred)) / union
