"""The decomposition's shape set: names, determinism and independent ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.evaluation.shape_set import load_set_object, set_names, solid_occupancy


def test_names_are_unique_and_unknown_ones_refused() -> None:
    names = set_names()
    assert len(names) == len(set(names)) == 35
    with pytest.raises(InvalidInput, match="unknown set object"):
        load_set_object("no_such_object")


@pytest.mark.parametrize("name", ["bentwood_chair_a", "bentwood_chair_b", "pail_a"])
def test_curved_sheet_objects_have_watertight_parts_and_a_thin_curved_wall(name: str) -> None:
    a, b = load_set_object(name), load_set_object(name)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)  # deterministic
    assert all(s.is_watertight and s.volume > 0 for s in a.solids)
    lo, hi = a.mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12)  # standing on the floor
    # The curved part (the back board / the revolved wall): a thin wall bent round an
    # axis. Across its middle, the occupancy along a ray is one run of 6-16 mm.
    if name.startswith("pail"):
        start, direction = np.array([0.0, 0.0, 0.15]), np.array([1.0, 0.0, 0.0])
    else:
        start, direction = np.array([lo[0] - 0.01, 0.0, hi[2] - 0.1]), np.array([1.0, 0.0, 0.0])
    t = np.arange(0.0, 0.3, 0.0002)
    inside = solid_occupancy(a.solids, start + t[:, None] * direction)
    run = np.flatnonzero(inside)
    assert len(run) and np.all(np.diff(run) == 1), "one wall crossed"
    assert 0.006 <= len(run) * 0.0002 <= 0.017


def test_fresh_objects_cover_every_category_at_new_seeds() -> None:
    from sqgrasp.evaluation.shape_set import FRESH_CATEGORIES, SET_SPEC, fresh_specs, load_spec

    assert set(FRESH_CATEGORIES) == {s[1] for s in SET_SPEC}
    specs = fresh_specs([101, 102])
    assert len(specs) == 2 * len(FRESH_CATEGORIES)
    assert {s[3] for s in specs} == {"clean", "soup", "open"}
    by_name = {s[0]: s for s in specs}
    assert by_name["bucket_s101"] == ("bucket_s101", "bucket", 101, "open")
    a, b = load_spec(by_name["stool_s101"]), load_spec(by_name["stool_s101"])
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)  # deterministic
    own = load_set_object("stool_a")
    assert a.mesh.vertices.shape != own.mesh.vertices.shape or not np.allclose(
        a.mesh.vertices, own.mesh.vertices
    )
    with pytest.raises(InvalidInput):
        fresh_specs([11])
