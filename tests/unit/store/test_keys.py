"""Content-addressed, versioned ids."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.mesh_io import load_mesh_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.store.keys import artifact_id, canonical_json, mesh_id, parse_id

M = "mesh:sha256:" + "0" * 64


@dataclass(frozen=True)
class P:
    a: float = 0.5
    b: tuple[int, int] = (1, 2)


def test_id_format_and_determinism():
    i = artifact_id("sdf", [M], {"resolution": 100}, "sdf-1")
    assert re.fullmatch(r"sdf:sha256:[0-9a-f]{64}", i)
    assert i == artifact_id("sdf", [M], {"resolution": 100}, "sdf-1")
    assert parse_id(i) == ("sdf", i.split(":")[2])


def test_id_depends_on_inputs_params_version_not_dict_order():
    base = artifact_id("grasps", [M, "x"], {"a": 1, "b": 2}, "1")
    assert base == artifact_id("grasps", [M, "x"], {"b": 2, "a": 1}, "1")
    assert base != artifact_id("grasps", ["x", M], {"a": 1, "b": 2}, "1")
    assert base != artifact_id("grasps", [M, "x"], {"a": 1, "b": 3}, "1")
    assert base != artifact_id("grasps", [M, "x"], {"a": 1, "b": 2}, "2")
    assert base != artifact_id("superquadrics", [M, "x"], {"a": 1, "b": 2}, "1")


def test_canonical_form_of_dataclasses_numpy_and_tuples():
    assert canonical_json({"p": P(), "n": np.int64(3), "f": np.float32(0.5), "arr": np.eye(2)}) == (
        '{"arr":[[1.0,0.0],[0.0,1.0]],"f":0.5,"n":3,"p":{"a":0.5,"b":[1,2]}}'
    )
    assert artifact_id("x", [], {"p": P()}, "1") == artifact_id(
        "x", [], {"p": {"a": 0.5, "b": [1, 2]}}, "1"
    )


def test_bad_params_and_kinds_are_rejected():
    with pytest.raises(InvalidInput, match="finite"):
        artifact_id("sdf", [], {"x": float("nan")}, "1")
    with pytest.raises(InvalidInput, match="canonical"):
        artifact_id("sdf", [], {"x": object()}, "1")
    with pytest.raises(InvalidInput, match="kind"):
        artifact_id("Bad Kind", [], {}, "1")
    with pytest.raises(InvalidInput):
        parse_id("sdf:md5:00")


def _obj(mesh, unit: float) -> bytes:
    lines = ["v " + " ".join(repr(float(c) / unit) for c in row) for row in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    return ("\n".join(lines) + "\n").encode()  # an OBJ ends with a newline (mesh_records)


def test_same_mesh_in_millimetres_and_metres_has_one_id():
    chair = box_chair()
    # Coordinates with many digits, so the millimetre file does not round-trip bit for bit.
    chair.vertices = chair.vertices + np.random.default_rng(3).uniform(
        -1e-3, 1e-3, chair.vertices.shape
    )
    in_m = load_mesh_bytes(_obj(chair, 1.0), "obj", 1.0)
    in_mm = load_mesh_bytes(_obj(chair, 0.001), "obj", 0.001)
    assert np.any(in_m.vertices != in_mm.vertices)  # float rounding differs...
    assert np.abs(in_m.vertices - in_mm.vertices).max() < 1e-12
    assert mesh_id(in_m.vertices, in_m.faces) == mesh_id(
        in_mm.vertices, in_mm.faces
    )  # ...the id does not


def test_mesh_id_changes_with_geometry_and_connectivity():
    chair = box_chair()
    v, f = np.asarray(chair.vertices), np.asarray(chair.faces)
    base = mesh_id(v, f)
    moved = v.copy()
    moved[0, 0] += 1e-6  # one micrometre
    assert mesh_id(moved, f) != base
    assert mesh_id(v, f[:, [0, 2, 1]]) != base  # flipped faces are a different mesh
    assert parse_id(base)[0] == "mesh"
