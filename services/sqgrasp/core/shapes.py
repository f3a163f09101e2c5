"""Meshes with known answers, for tests, benchmarks and the evaluation dataset.

All in metres. Each returns a ``trimesh.Trimesh``.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from .superquadric import Superquadric, spherical_product


def superquadric_mesh(sq: Superquadric, n_eta: int = 64, n_omega: int = 128) -> trimesh.Trimesh:
    """Closed, watertight triangulation of a superquadric's surface in the object frame.

    Built on the (eta, omega) parameter grid with poles collapsed to single vertices.
    """
    eta = np.linspace(-np.pi / 2, np.pi / 2, n_eta + 1)[1:-1]  # interior rings
    omega = np.linspace(-np.pi, np.pi, n_omega, endpoint=False)
    eg, og = np.meshgrid(eta, omega, indexing="ij")
    ring = spherical_product(eg.ravel(), og.ravel(), sq.epsilon, sq.scale)
    south = np.array([[0.0, 0.0, -sq.scale[2]]])
    north = np.array([[0.0, 0.0, sq.scale[2]]])
    verts = np.vstack([ring, south, north])
    n_r, n_o = len(eta), n_omega
    s_idx, n_idx = n_r * n_o, n_r * n_o + 1
    faces = []
    for i in range(n_r - 1):
        for j in range(n_o):
            a = i * n_o + j
            b = i * n_o + (j + 1) % n_o
            c = (i + 1) * n_o + j
            d = (i + 1) * n_o + (j + 1) % n_o
            faces += [[a, b, d], [a, d, c]]
    for j in range(n_o):
        faces.append([s_idx, (j + 1) % n_o, j])
        top = (n_r - 1) * n_o
        faces.append([n_idx, top + j, top + (j + 1) % n_o])
    m = trimesh.Trimesh(vertices=verts, faces=np.asarray(faces), process=True)
    m.apply_transform(sq.object_from_sq)
    trimesh.repair.fix_normals(m)
    return m


def box_mesh(extents: ArrayLike, object_from_box: ArrayLike | None = None) -> trimesh.Trimesh:
    """Box with full extents (3,) [m], centred at the origin of its pose."""
    box: trimesh.Trimesh = trimesh.creation.box(
        extents=np.asarray(extents, dtype=float), transform=object_from_box
    )
    return box


def cylinder_mesh(radius: float, height: float, sections: int = 64) -> trimesh.Trimesh:
    """Cylinder along z, centred at the origin."""
    cylinder: trimesh.Trimesh = trimesh.creation.cylinder(
        radius=radius, height=height, sections=sections
    )
    return cylinder


def box_chair(
    seat: float = 0.45,
    seat_height: float = 0.45,
    back_height: float = 0.45,
    leg: float = 0.04,
    seat_thickness: float = 0.04,
) -> trimesh.Trimesh:
    """A chair made of 6 boxes (4 legs, seat, backrest) as a polygon soup of separate parts.

    z is up; the floor is z = 0. Parts overlap where they touch, as downloaded models do.
    """
    parts = []
    h = seat_height - seat_thickness
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = [sx * (seat / 2 - leg / 2), sy * (seat / 2 - leg / 2), h / 2]
            parts.append(box_mesh([leg, leg, h], trimesh.transformations.translation_matrix(c)))
    parts.append(
        box_mesh(
            [seat, seat, seat_thickness],
            trimesh.transformations.translation_matrix([0, 0, seat_height - seat_thickness / 2]),
        )
    )
    parts.append(
        box_mesh(
            [leg, seat, back_height],
            trimesh.transformations.translation_matrix(
                [-seat / 2 + leg / 2, 0, seat_height + back_height / 2]
            ),
        )
    )
    return cast(trimesh.Trimesh, trimesh.util.concatenate(parts))  # a list of meshes gives one


def large_test_chair(
    path: str, extent: float = 0.9, target_faces: int = 657_000
) -> trimesh.Trimesh:
    """The benchmark mesh: a chair scaled to ``extent`` m across, subdivided to ~target_faces.

    Midpoint subdivision keeps the shape exactly; the edge length is chosen so the face
    count lands near the target (the reference's 657k-face chair2 at 0.9 m).
    """
    from .mesh_io import load_mesh

    m = load_mesh(path)
    m.apply_scale(extent / float(m.extents.max()))
    v, f = m.vertices, m.faces
    while len(f) * 4 <= target_faces:
        v, f = trimesh.remesh.subdivide(v, f)
    if len(f) < target_faces:
        # Subdivide only the largest faces to land on the target count.
        area = trimesh.triangles.area(v[f])
        n_extra = (target_faces - len(f)) // 3
        idx = np.argsort(-area, kind="stable")[:n_extra]
        v, f = trimesh.remesh.subdivide(v, f, face_index=idx)
    return trimesh.Trimesh(vertices=v, faces=f, process=False)
