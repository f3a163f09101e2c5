"""An uploaded mesh's own colours: kept through intake and the store, a coloured mesh's own
id, shown by the renderer, and what its rendered references match."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import FailedPrecondition
from sqgrasp.core.mesh_io import load_mesh, load_mesh_bytes, mesh_to_bytes, own_colours
from sqgrasp.core.transforms import rotation_angle
from sqgrasp.evaluation.dataset import SHARED_DATA
from sqgrasp.model_builder.camera import Intrinsics, look_at
from sqgrasp.model_builder.render import render
from sqgrasp.perception.locate import locate
from sqgrasp.perception.references import rendered_references
from sqgrasp.store import codecs, keys

CAMERA = Intrinsics(320, 240, 276.0, 276.0, 160.0, 120.0)
LIGHT = np.array([-0.4, 0.3, 0.8]) / np.linalg.norm([-0.4, 0.3, 0.8])


def _coloured_box() -> trimesh.Trimesh:
    """A 0.6 x 0.4 x 0.8 m box of ~3 cm triangles, each vertex a seeded random colour."""
    box = trimesh.creation.box((0.6, 0.4, 0.8))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, max_edge=0.04)
    rgb = np.random.default_rng(3).integers(0, 256, (len(v), 3), dtype=np.uint8)
    return trimesh.Trimesh(v, f, vertex_colors=rgb, process=False)


@pytest.fixture(scope="module")
def coloured() -> trimesh.Trimesh:
    """The coloured box as the service has it: through a PLY file and the mesh codec."""
    loaded = load_mesh_bytes(mesh_to_bytes(_coloured_box(), "ply"), "ply")
    return codecs.decode_mesh(codecs.encode_mesh(loaded))


def _view(mesh, az: float, el: float, r: float, colours: bool = True):
    a, e = np.radians(az), np.radians(el)
    eye = r * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    pose = look_at(eye, [0.0, 0.0, 0.0])
    rgb, depth = render(mesh, CAMERA, pose, light=LIGHT, ambient=0.25, colours=colours)
    return rgb, depth, pose


def test_a_files_colours_are_kept_through_intake_and_the_store(coloured) -> None:
    made = _coloured_box()
    kind, rgb = own_colours(coloured)
    assert kind == "vertex"
    np.testing.assert_array_equal(rgb, np.asarray(made.visual.vertex_colors)[:, :3])
    faces = trimesh.Trimesh(made.vertices, made.faces, process=False)
    shade = np.where(np.arange(len(made.faces)) % 2, 200, 30).astype(np.uint8)
    faces.visual.face_colors = np.repeat(shade[:, None], 3, axis=1)
    back = codecs.decode_mesh(codecs.encode_mesh(load_mesh_bytes(mesh_to_bytes(faces), "ply")))
    assert own_colours(back)[0] == "face"
    bare = trimesh.Trimesh(made.vertices, made.faces, process=False)
    plain = load_mesh_bytes(mesh_to_bytes(bare), "ply")
    assert own_colours(plain) is None
    one_colour = trimesh.Trimesh(made.vertices, made.faces, process=False)
    one_colour.visual.vertex_colors = [90, 90, 90, 255]
    assert own_colours(one_colour) is None  # nothing to match: the procedural texture
    # Two default greys (an OBJ whose .mtl file is missing: the shared chairs) are one colour.
    greys = np.where(np.arange(len(made.vertices)) % 2, 100, 102).astype(np.uint8)
    one_colour.visual.vertex_colors = np.repeat(greys[:, None], 3, axis=1)
    assert own_colours(one_colour) is None
    chair = load_mesh(SHARED_DATA / "mp-chair2.obj")
    assert own_colours(chair) is None and codecs.encode_mesh(chair) == codecs.encode_mesh(
        trimesh.Trimesh(chair.vertices, chair.faces, process=False)
    )
    # The geometry alone keeps its id; with colours the mesh is another artifact.
    geometry = keys.mesh_id(plain.vertices, plain.faces)
    assert keys.mesh_id(plain.vertices, plain.faces, own_colours(plain)) == geometry
    assert geometry == keys.mesh_id(coloured.vertices, coloured.faces)
    with_colours = keys.mesh_id(coloured.vertices, coloured.faces, own_colours(coloured))
    assert with_colours != keys.mesh_id(coloured.vertices, coloured.faces)


def test_the_renderer_shows_the_meshs_colours(coloured) -> None:
    """Face colours: every object pixel is one of the two colours, shaded; vertex colours:
    not the procedural texture."""
    two = trimesh.Trimesh(coloured.vertices, coloured.faces, process=False)
    red_or_blue = np.where(np.arange(len(two.faces)) % 2 == 0, 0, 1)
    two.visual.face_colors = np.array([[220, 20, 20, 255], [20, 20, 220, 255]])[red_or_blue]
    rgb, depth, _ = _view(two, 40.0, 30.0, 1.8)
    px = rgb[depth > 0].astype(int)
    assert len(px) > 2000
    assert np.all(px[:, 1] < 0.2 * px.max(axis=1) + 2)  # no green: red or blue only
    assert (px[:, 0] > px[:, 2]).mean() > 0.2 and (px[:, 2] > px[:, 0]).mean() > 0.2
    own, _, _ = _view(coloured, 40.0, 30.0, 1.8)
    procedural, _, _ = _view(coloured, 40.0, 30.0, 1.8, colours=False)
    assert np.abs(own.astype(int) - procedural.astype(int))[depth > 0].mean() > 20


def test_a_coloured_mesh_is_located_by_its_colours(coloured) -> None:
    """Its references show its colours: a view of them (another light) is located; a view
    of the same geometry in the procedural texture matches nothing."""
    refs = rendered_references(coloured, CAMERA, n_views=16)
    rgb, depth, pose = _view(coloured, 75.0, 20.0, 1.7)
    found = locate(rgb, CAMERA, np.eye(4), refs)
    np.testing.assert_allclose(found.object_from_camera[:3, 3], pose[:3, 3], atol=0.017)
    with_depth = locate(rgb, CAMERA, np.eye(4), refs, depth=depth)
    np.testing.assert_allclose(with_depth.object_from_camera, pose, atol=3e-3)
    grey, _, _ = _view(coloured, 75.0, 20.0, 1.7, colours=False)
    with pytest.raises(FailedPrecondition, match="no reliable pose"):
        locate(grey, CAMERA, np.eye(4), refs)


def _isoluminant_box() -> trimesh.Trimesh:
    """The 0.6 x 0.4 x 0.8 m box of ~4 cm triangles, each a seeded random hue of one grey
    level (0.299 R + 0.587 G + 0.114 B = 0.5): its grey image is flat but for the shading."""
    box = trimesh.creation.box((0.6, 0.4, 0.8))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, max_edge=0.06)
    w = np.array([0.299, 0.587, 0.114])
    plane = np.linalg.svd(w[None])[2][1:]  # (2, 3): the colour directions of no grey change
    rng = np.random.default_rng(4)
    colours = []
    while len(colours) < len(f):
        c = 0.5 + rng.uniform(-0.6, 0.6, 2) @ plane
        if np.all((c > 0.08) & (c < 0.98)):
            colours.append(c)
    rgb = np.round(255 * np.array(colours)).astype(np.uint8)
    return trimesh.Trimesh(v, f, face_colors=rgb, process=False)


def test_hues_alike_in_brightness_are_told_apart_by_the_colour_channels() -> None:
    """The cause of the table's failed close, low views (bench_locate seeds 2-4): its
    neighbouring texture cells differ in hue more than in grey level. On the isoluminant box
    the grey keypoints alone give no pose; with the colour channels' (colour_features)
    locate recovers the known pose."""
    from sqgrasp.perception import object_pose as op

    box = _isoluminant_box()
    assert own_colours(box) is not None
    refs = rendered_references(box, CAMERA, n_views=12)
    rgb, depth, pose = _view(box, 75.0, 20.0, 1.7)
    grey = op.sift_features(rgb)
    colour = op.colour_features(rgb)
    assert len(colour.xy) > 3 * len(grey.xy), (len(colour.xy), len(grey.xy))
    with pytest.raises(FailedPrecondition, match="no reliable pose"):
        op.solve_pnp(grey, list(refs.views), CAMERA, stacked=refs.stacked)
    found = locate(rgb, CAMERA, np.eye(4), refs)
    assert found.inliers >= op.AMBIGUITY_BELOW
    turn = np.degrees(rotation_angle(found.object_from_camera[:3, :3].T @ pose[:3, :3]))
    assert turn < 1.0
    np.testing.assert_allclose(found.object_from_camera[:3, 3], pose[:3, 3], atol=0.02)
