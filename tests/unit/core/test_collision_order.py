"""The collider's two tests in either order (core._validation_collision.BoxCollider).

A pose collides when an inflated gripper box touches the surface (fcl) or a part's centre
lies inside the object. With an SDF the inside test runs first and the poses it refuses
skip fcl; the answer must be the union of the two tests, pose by pose.
"""

from __future__ import annotations

import numpy as np
import trimesh

from sqgrasp.core._validation_collision import BoxCollider
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.sdf import compute_sdf
from sqgrasp.core.transforms import matrix_from_pq


def test_the_answer_is_surface_contact_or_a_centre_inside() -> None:
    # A box missing one face: not watertight, so without an SDF only fcl decides.
    box = trimesh.creation.box([0.5, 0.4, 0.3])
    mesh = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    sdf = compute_sdf(mesh, resolution=48)
    rng = np.random.default_rng(7)
    poses = []
    for _ in range(600):
        q = rng.normal(size=4)
        p = rng.uniform(-0.45, 0.45, 3)
        poses.append(matrix_from_pq(tuple(p), tuple(q / np.linalg.norm(q))))
    object_from_grasp = np.stack(poses)
    with_sdf = BoxCollider(mesh, SPOT, 0.005, sdf)
    fcl_only = BoxCollider(mesh, SPOT, 0.005, None)
    touches = fcl_only.collides(object_from_grasp)
    centres = with_sdf.part_centres(object_from_grasp)
    inside = (sdf.sample(centres.reshape(-1, 3)) < 0.0).reshape(len(poses), -1).any(axis=1)
    got = with_sdf.collides(object_from_grasp)
    assert np.array_equal(got, touches | inside)
    # Every kind of pose is in the sample: free, touching only, inside without touching.
    assert (~got).sum() > 20 and (touches & ~inside).sum() > 20 and (inside & ~touches).sum() > 0
