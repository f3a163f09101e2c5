"""Report pieces on hand-made results: paper table transcription, means, wins, gripper outline."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import trimesh

from sqgrasp.core.gripper import SPOT
from sqgrasp.evaluation.harness import METHODS, Fidelity, MethodResult, MethodView, ObjectResult
from sqgrasp.evaluation.metrics import ViewResult, summarise
from sqgrasp.evaluation.paper_table import PAPER_METHOD, TABLE_I
from sqgrasp.evaluation.pictures import gripper_segments, worst_view
from sqgrasp.evaluation.report import fmt, method_means, sweep_means, view_wins, wins

PAPER_CSV = Path(__file__).resolve().parents[2] / "data" / "paper-table-i.csv"


def _paper_rows() -> dict[str, dict[str, tuple[float, ...]]]:
    """Table I as extracted from the paper's source: object -> method -> (mRD, mTD, mNum)."""
    lines = [ln for ln in PAPER_CSV.read_text().splitlines() if not ln.startswith("#")]
    out: dict[str, dict[str, tuple[float, ...]]] = {}
    for row in csv.DictReader(lines):
        figures = (float(row["mRD"]), float(row["mTD"]), float(row["mNum"]))
        out.setdefault(row["object"], {})[row["method"]] = figures
    return out


def test_paper_table_matches_the_paper() -> None:
    parsed = _paper_rows()
    assert len(parsed) == len(TABLE_I) == 20
    assert [r.object for r in TABLE_I] == list(parsed)  # the paper's order
    for row in TABLE_I:
        assert set(row.figures) == set(parsed[row.object]) == set(PAPER_METHOD.values())
        for method, figures in row.figures.items():
            assert parsed[row.object][method] == pytest.approx(figures, abs=1e-9)
    assert set(PAPER_METHOD) == set(METHODS)
    slots = [r.slot for r in TABLE_I if r.slot]
    assert len(slots) == 15 and len(set(slots)) == 15


def _result(name: str, per_method: dict[str, list[ViewResult]]) -> ObjectResult:
    methods = {}
    for m in METHODS:
        views = [
            MethodView(
                np.zeros((v.n_returned, 4, 4)),
                np.zeros(v.n_returned, bool),
                np.zeros(v.n_returned, "<U9"),
                v,
            )
            for v in per_method[m]
        ]
        methods[m] = MethodResult(m, views, summarise([v.result for v in views]))
    return ObjectResult(
        name,
        "box",
        "procedural",
        "original",
        12,
        1.0,
        [],
        methods,
        Fidelity(),
        {},
        trimesh.creation.box(),
    )


def _ok(n_valid: int, td: float, rd: float) -> ViewResult:
    return ViewResult(50, n_valid, 0, td, rd, np.array([0.0, 0.0, rd]))


def test_means_and_wins_over_objects() -> None:
    a = _result(
        "a",
        {
            "SuperQ-GRASP": [_ok(10, 1.0, 10.0), _ok(20, 1.2, 20.0)],
            "Sampler+Mesh": [_ok(30, 2.0, 40.0), ViewResult(50, 0)],
            "Sampler+Depth": [ViewResult(0, 0), ViewResult(0, 0)],
        },
    )
    b = _result(
        "b",
        {
            "SuperQ-GRASP": [ViewResult(50, 0), ViewResult(50, 0)],
            "Sampler+Mesh": [_ok(4, 1.5, 5.0), _ok(4, 1.5, 5.0)],
            "Sampler+Depth": [_ok(1, 1.0, 90.0), ViewResult(10, 0)],
        },
    )
    means = method_means([a, b])
    assert means["SuperQ-GRASP"]["mNum"] == pytest.approx((15 + 0) / 2)
    assert means["SuperQ-GRASP"]["mTD"] == pytest.approx(1.1)  # only object a has a valid view
    assert means["Sampler+Mesh"]["mRD"] == pytest.approx((40 + 5) / 2)
    assert means["Sampler+Depth"]["objects_ok"] == 1
    w = wins([a, b])
    # mNum on a: SuperQ-GRASP 15 and Sampler+Mesh 15, a tie that counts for both; b: Mesh.
    assert w["SuperQ-GRASP"]["mNum"] == 1 and w["Sampler+Mesh"]["mNum"] == 2
    assert w["SuperQ-GRASP"]["mTD"] == 1 and w["Sampler+Depth"]["mTD"] == 1
    assert w["SuperQ-GRASP"]["mRD"] == 1 and w["Sampler+Mesh"]["mRD"] == 1
    # Best on both: SuperQ-GRASP on a (TD 1.1, RD 15); on b Depth has the TD, Mesh the RD.
    assert [w[m]["both"] for m in METHODS] == [1, 0, 0]


def test_best_per_view_and_the_worst_view() -> None:
    a = _result(
        "a",
        {
            "SuperQ-GRASP": [_ok(10, 1.0, 10.0), _ok(20, 1.2, 50.0), _ok(5, 2.0, 5.0)],
            "Sampler+Mesh": [_ok(30, 2.0, 40.0), _ok(3, 1.2, 20.0), ViewResult(50, 0)],
            "Sampler+Depth": [ViewResult(0, 0), ViewResult(0, 0), _ok(1, 1.5, 30.0)],
        },
    )
    rows = {r["method"]: r for r in view_wins([a])}
    # View 0: SuperQ-GRASP both; view 1: TD tied (both count), Mesh has the RD; view 2: Depth
    # the TD, SuperQ-GRASP the RD.
    assert (rows["SuperQ-GRASP"]["best_TD"], rows["SuperQ-GRASP"]["best_RD"]) == (2, 2)
    assert rows["SuperQ-GRASP"]["best_both"] == 1
    assert [rows["Sampler+Mesh"][k] for k in ("best_TD", "best_RD", "best_both")] == [1, 1, 1]
    assert [rows["Sampler+Depth"][k] for k in ("best_TD", "best_RD", "best_both")] == [1, 0, 0]
    assert worst_view(a) == 1 and worst_view(a, "Sampler+Depth") == 2
    nothing = _result("b", {m: [ViewResult(50, 0)] for m in METHODS})
    assert worst_view(nothing) is None


def test_weight_sweep_means_and_objects_best() -> None:
    a = _result(
        "a",
        {
            "SuperQ-GRASP": [_ok(10, 1.0, 10.0)],
            "Sampler+Mesh": [_ok(30, 2.0, 40.0)],
            "Sampler+Depth": [_ok(1, 0.5, 90.0)],
        },
    )
    a.methods["SuperQ-GRASP"].sweep = {
        0.0: summarise([_ok(10, 0.4, 60.0)]),
        0.5: summarise([_ok(10, 1.0, 10.0)]),
    }
    s = sweep_means([a])
    assert list(s) == [0.0, 0.5]
    assert (s[0.0]["mTD"], s[0.0]["mRD"], s[0.0]["best_mTD"], s[0.0]["best_mRD"]) == (
        0.4,
        60.0,
        1.0,
        0.0,
    )
    assert (s[0.5]["best_mTD"], s[0.5]["best_mRD"]) == (0.0, 1.0)


def test_fmt_shows_nan_as_a_dash() -> None:
    assert fmt(float("nan")) == "–"
    assert fmt(1.23456) == "1.23" and fmt(2, 1) == "2.0"


def test_gripper_outline_at_a_known_pose() -> None:
    pose = np.eye(4)
    pose[:3, 3] = [1.0, 2.0, 3.0]
    seg = gripper_segments(pose, SPOT)
    assert seg.shape == (4, 2, 3)
    w = SPOT.opening / 2
    np.testing.assert_allclose(seg[0], [[1, 2, 3 - w], [1 + SPOT.finger_length, 2, 3 - w]])
    np.testing.assert_allclose(seg[1, :, 2], 3 + w)
    two = gripper_segments(np.stack([pose, pose]), SPOT)
    assert two.shape == (8, 2, 3)
