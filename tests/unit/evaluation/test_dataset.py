"""The evaluation dataset: the paper's 15 synthetic objects at real scale, real chairs, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import InvalidInput
from sqgrasp.evaluation.dataset import load_object, synthetic_names


def test_fifteen_synthetic_objects_in_the_papers_categories() -> None:
    names = synthetic_names()
    assert len(names) == 15
    cats = [n.rpartition("_")[0] for n in names]
    assert {c: cats.count(c) for c in set(cats)} == {
        "chair": 3,
        "cart": 3,
        "bucket": 2,
        "box": 2,
        "suitcase": 2,
        "table": 2,
        "folding_chair": 1,
    }


@pytest.mark.parametrize("name", synthetic_names())
def test_objects_are_large_on_the_floor_and_seeded(name: str) -> None:
    a, b = load_object(name), load_object(name)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    lo, hi = a.mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9)
    assert 0.3 < float(a.mesh.extents.max()) < 2.0  # metres: furniture, not tabletop items


def test_same_category_objects_differ() -> None:
    assert not np.allclose(load_object("chair_1").mesh.extents, load_object("chair_2").mesh.extents)


def test_real_chair_is_scaled_to_real_size() -> None:
    o = load_object("mp_chair6")
    assert o.mesh.extents[2] == pytest.approx(0.9)


def test_a_mesh_file_with_scale(tmp_path: Path) -> None:
    p = tmp_path / "crate.obj"
    trimesh.creation.box(extents=[40.0, 30.0, 20.0]).export(p)  # centimetres
    o = load_object(str(p), scale=0.01)
    assert o.name == "crate" and o.source == "file"
    np.testing.assert_allclose(o.mesh.extents, [0.4, 0.3, 0.2], atol=1e-9)
    with pytest.raises(InvalidInput, match="does not exist"):
        load_object(str(tmp_path / "missing.obj"))
    with pytest.raises(InvalidInput, match="unknown"):
        load_object("sofa_1")
