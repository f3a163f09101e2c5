"""Gripper-versus-mesh collision with python-fcl (validation helper).

The mesh's BVH is built once; each gripper part is an ``fcl.Box`` inflated by the clearance.
fcl only sees the surface (a polygon soup has no inside), so a part lying wholly inside the
object is caught separately from the sign of the SDF (or a ray test on a watertight mesh) at
the part's centre: a part that touches no surface is either wholly inside or wholly outside,
and its centre is then at least its smallest half extent from the surface, far beyond the
SDF's error.
"""

from __future__ import annotations

import logging
import time

import fcl
import numpy as np
import trimesh
from numpy.typing import NDArray

from .gripper import GripperSpec
from .sdf_grid import SDFGrid

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


# fcl fits the bounding volume of a box with two equal extents badly: measured here, a cube's
# collision query against a 657k-face BVH took 450-900 us instead of 8 us (python-fcl 0.7).
# Equal extents are therefore pulled apart by this much [m], only ever enlarging the box.
_EXTENT_SPLIT = 1e-5


def distinct_extents(extents: FloatArray) -> FloatArray:
    """(3,) box extents [m] enlarged by at most 2 * _EXTENT_SPLIT so that no two are equal."""
    out = np.array(extents, dtype=np.float64)
    for k in range(1, 3):
        while np.any(np.abs(out[:k] - out[k]) < 0.5 * _EXTENT_SPLIT):
            out[k] += _EXTENT_SPLIT
    return out


class BoxCollider:
    """Inflated gripper boxes against one mesh's BVH.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The original mesh, object frame [m].
    gripper : GripperSpec
    clearance : float
        Every box grows by this much on every side [m].
    sdf : SDFGrid or None
        Used for the "part inside the object" test when given.
    widen : float
        With ``widen > 0`` a second set of boxes, grown by ``clearance + widen``, answers
        ``collides(..., wide=True)``: a pose free with those is free when shifted by up to
        ``widen`` along any axis (each shifted box lies inside its wide box, and a wide box
        clear of the surface whose centre is outside holds no point inside the object).
    floor : (a, b, c, d) or None
        The floor plane [m, object frame; (a, b, c) the unit normal towards the object]: a
        pose with any (inflated) box reaching below it collides
        (``ValidationParams.floor_plane``). None: no floor.
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        gripper: GripperSpec,
        clearance: float,
        sdf: SDFGrid | None,
        widen: float = 0.0,
        floor: tuple[float, float, float, float] | None = None,
    ) -> None:
        t0 = time.perf_counter()
        bvh = fcl.BVHModel()
        bvh.beginModel(len(mesh.vertices), len(mesh.faces))
        bvh.addSubModel(
            np.ascontiguousarray(mesh.vertices, dtype=np.float64),
            np.ascontiguousarray(mesh.faces, dtype=np.int32),
        )
        bvh.endModel()
        self._mesh_obj = fcl.CollisionObject(bvh, fcl.Transform())
        self.bvh_seconds = time.perf_counter() - t0
        parts = gripper.boxes()
        # Fingers first: on candidates near the surface they are the parts that hit most.
        self._centres = np.stack([c for _, c, _ in parts])  # (4, 3) grasp frame
        self._boxes = [
            fcl.CollisionObject(fcl.Box(*distinct_extents(ext + 2.0 * clearance)), fcl.Transform())
            for _, _, ext in parts
        ]
        grown = clearance + widen
        self._wide_boxes = [
            fcl.CollisionObject(fcl.Box(*distinct_extents(ext + 2.0 * grown)), fcl.Transform())
            for _, _, ext in parts
        ]
        # Half extents (parts, 3) of the inflated and the wide boxes, for the floor test.
        self._half = np.stack([0.5 * ext + clearance for _, _, ext in parts])
        self._wide_half = self._half + widen
        self._floor = None if floor is None else np.asarray(floor, dtype=np.float64)
        self._request = fcl.CollisionRequest()
        self._sdf = sdf
        self._mesh = mesh
        log.debug("fcl BVH of %d faces built in %.3f s", len(mesh.faces), self.bvh_seconds)

    def part_centres(self, object_from_grasp: FloatArray) -> FloatArray:
        """(n, parts, 3) centres of the gripper parts in the object frame [m]."""
        rot, t = object_from_grasp[:, :3, :3], object_from_grasp[:, :3, 3]
        centres: FloatArray = np.einsum("nij,pj->npi", rot, self._centres) + t[:, None, :]
        return centres

    def collides(self, object_from_grasp: FloatArray, wide: bool = False) -> BoolArray:
        """(n,) True where any inflated part (``wide``: the boxes grown by ``widen`` as
        well) touches the surface or lies inside the object."""
        rot = np.ascontiguousarray(object_from_grasp[:, :3, :3])
        centres = self.part_centres(object_from_grasp)
        # With an SDF the inside test is one vectorised lookup, so it goes first and the
        # poses it already refuses skip fcl (the answer is the same: either test refuses);
        # on reconstructed models 30-55 % of the colliding poses have a part centre inside.
        hit: BoolArray = np.zeros(len(rot), dtype=bool)
        if self._floor is not None:
            # A box's lowest corner lies sum_j |n . R[:, j]| * half_j below its centre along
            # the floor's normal n (R's columns are the box's axes): exact, vectorised, and it
            # spares fcl those poses.
            normal, offset = self._floor[:3], self._floor[3]
            half = self._wide_half if wide else self._half
            reach = np.abs(np.einsum("kij,i->kj", rot, normal)) @ half.T  # (n, parts)
            hit |= (centres @ normal + offset - reach < 0.0).any(axis=1)
        if self._sdf is not None:
            hit |= self._inside(centres.reshape(-1, 3)).reshape(len(rot), -1).any(axis=1)
        req, mesh_obj = self._request, self._mesh_obj
        boxes = self._wide_boxes if wide else self._boxes
        # setRotation + setTranslation rather than setTransform(fcl.Transform(r, t)): the same
        # pose without building a Transform from numpy arrays, which took half of each
        # part's ~17 us (python-fcl 0.7, on reconstructed cart_1's valid grasps: 11 us). One
        # result object serves every call: collide returns this call's count, the object
        # only gathers contacts, cleared after each hit.
        result = fcl.CollisionResult()
        for i in np.flatnonzero(~hit):
            r = rot[i]
            for p, box in enumerate(boxes):
                box.setRotation(r)
                box.setTranslation(centres[i, p])
                if fcl.collide(box, mesh_obj, req, result):
                    hit[i] = True
                    result.contacts.clear()
                    result.is_collision = False
                    break
        free = np.flatnonzero(~hit)
        if len(free) and self._sdf is None:
            hit[free] = (
                self._inside(centres[free].reshape(-1, 3)).reshape(len(free), -1).any(axis=1)
            )
        return hit

    def _inside(self, points: FloatArray) -> BoolArray:
        if self._sdf is not None:
            return self._sdf.sample(points) < 0.0
        if self._mesh.is_watertight:
            return np.asarray(self._mesh.contains(points), dtype=bool)
        # A soup without an SDF has no reliable inside; only surface contact is checked.
        return np.zeros(len(points), dtype=bool)
