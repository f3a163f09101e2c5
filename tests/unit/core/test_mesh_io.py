"""Mesh intake: every bad file gets its clear error before any work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.mesh_io import load_mesh, load_mesh_bytes, mesh_stats, mesh_to_bytes


def test_chair_stats(chair6_path: Path) -> None:
    m = load_mesh(chair6_path)
    s = mesh_stats(m)
    assert s.faces == 256 and s.vertices == 360
    assert not s.watertight and s.components > 1
    assert s.extent_max == pytest.approx(0.870388, rel=1e-6)


def test_scale_is_applied(chair6_path: Path) -> None:
    m = load_mesh(chair6_path, scale=0.5)
    assert mesh_stats(m).extent_max == pytest.approx(0.435194, rel=1e-6)


@pytest.mark.parametrize("fmt", ["ply", "stl", "off", "obj", "glb"])
def test_formats_round_trip(fmt: str) -> None:
    box = trimesh.creation.box(extents=[0.2, 0.3, 0.4])
    m = load_mesh_bytes(mesh_to_bytes(box, fmt), fmt)
    np.testing.assert_allclose(m.extents, [0.2, 0.3, 0.4], atol=1e-6)


@pytest.mark.parametrize(
    "data,fmt,match",
    [
        (b"", "obj", "empty"),
        (b"hello world\n", "obj", "no (triangle mesh|vertices|faces)|could not be parsed"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "obj", "no faces|no vertices|no triangle mesh|parsed"),
        (b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "obj", "non-finite"),
        (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "off", "out of range|parsed"),
        (b"v 0 0 0\nv 1000 0 0\nv 0 1 0\nf 1 2 3\n", "obj", "across"),
        (b"v 0 0 0\nv 0.00001 0 0\nv 0 0.00001 0\nf 1 2 3\n", "obj", "across"),
        (b"solid x\nendsolid x\n", "stl", "."),
    ],
)
def test_bad_meshes(data: bytes, fmt: str, match: str) -> None:
    with pytest.raises(InvalidInput, match=match):
        load_mesh_bytes(data, fmt)


def test_unknown_format_and_bad_scale() -> None:
    with pytest.raises(InvalidInput, match="not supported"):
        load_mesh_bytes(b"x", "dwg")
    with pytest.raises(InvalidInput, match="scale"):
        load_mesh_bytes(b"x", "obj", scale=-1.0)
    with pytest.raises(InvalidInput, match="cannot be read"):
        load_mesh("/nonexistent/file.obj")
