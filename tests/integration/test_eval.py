"""``sqgrasp eval --quick`` end to end: files, CSV columns and methods, report = CSV, determinism.

The quick run (3 objects, 2 views, coarse grids) goes through the real CLI entry point; a
second, one-object run on a mesh file checks ``--objects FILE --scale --variant`` and that
two runs with the same seed write identical CSVs.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import trimesh
from PIL import Image

from sqgrasp.cli import main
from sqgrasp.evaluation.dataset import QUICK_OBJECTS

METHODS = ("SuperQ-GRASP", "Sampler+Mesh", "Sampler+Depth")
pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _report_table(report: str, heading: str) -> list[list[str]]:
    """Body rows of the first markdown table after ``heading``."""
    lines = report[report.index(heading) :].splitlines()[1:]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    rows = []
    for ln in lines[start + 2 :]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    return rows


def _same(shown: str, value: str, digits: int = 2) -> bool:
    v = float(value)
    return shown == "–" if math.isnan(v) else shown == f"{v:.{digits}f}"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "quick"
    assert main(["eval", "--out", str(out), "--quick"]) == 0
    return out


def test_quick_run_writes_every_file(quick_run: Path) -> None:
    for name in ("report.md", "results.csv", "views.csv", "fidelity.csv", "timings.csv"):
        assert (quick_run / name).stat().st_size > 0
    pngs = [quick_run / "pictures" / f"{o}.png" for o in QUICK_OBJECTS]
    pngs += [quick_run / "charts" / f"{m}.png" for m in ("mNum", "mTD", "mRD")]
    for p in pngs:
        with Image.open(p) as im:
            assert im.format == "PNG" and im.width > 300 and im.height > 200
    report = (quick_run / "report.md").read_text()
    for p in pngs:
        assert f"({p.relative_to(quick_run).as_posix()})" in report  # embedded in the report


def test_results_csv_has_one_row_per_object_and_method(quick_run: Path) -> None:
    rows = _rows(quick_run / "results.csv")
    assert [(r["object"], r["method"]) for r in rows] == [
        (o, m) for o in QUICK_OBJECTS for m in METHODS
    ]
    for r in rows:
        assert {"object", "method", "mNum", "mTD", "mRD", "views_ok"} <= set(r)
        assert int(r["views"]) == 2 and 0 <= int(r["views_ok"]) <= 2
        assert 0.0 <= float(r["mNum"]) <= 50.0
        # mTD / mRD exist exactly when a view had a valid grasp.
        assert math.isnan(float(r["mTD"])) == (int(r["views_ok"]) == 0)
        if int(r["views_ok"]):
            assert float(r["mRD_ref_signed"]) <= float(r["mRD_euler"]) + 1e-9
            assert 0.0 <= float(r["mRD"]) <= 180.0
    views = _rows(quick_run / "views.csv")
    assert len(views) == len(rows) * 2
    # mNum is the mean of the per-view valid counts.
    for r in rows:
        per_view = [
            int(v["valid"])
            for v in views
            if (v["object"], v["method"]) == (r["object"], r["method"])
        ]
        assert float(r["mNum"]) == pytest.approx(sum(per_view) / 2)


def test_report_numbers_match_the_csv(quick_run: Path) -> None:
    report = (quick_run / "report.md").read_text()
    rows = _rows(quick_run / "results.csv")
    table = _report_table(report, "## Results per object")
    assert len(table) == len(rows)
    for cells, r in zip(table, rows, strict=True):
        assert cells[:2] == [r["object"], r["method"]]
        for cell, key in zip(
            cells[2:7], ("mNum", "mTD", "mRD", "mRD_euler", "mRD_ref_signed"), strict=True
        ):
            assert _same(cell, r[key]), (r["object"], r["method"], key, cell, r[key])
        assert cells[7] == f"{r['views_ok']}/{r['views']}"
    fid = _rows(quick_run / "fidelity.csv")
    ftable = _report_table(report, "## Decomposition fidelity")
    assert [c[0] for c in ftable] == [f["object"] for f in fid] == list(QUICK_OBJECTS)
    for cells, f in zip(ftable, fid, strict=True):
        assert cells[3] == f["n_sq"]
        assert _same(cells[5], f["iou_gt"], 3) and _same(cells[6], f["true_iou_gt"], 3)
        assert _same(cells[7], f["chamfer_m"], 4)
        assert 0.5 <= float(f["true_iou_gt"]) <= 1.0  # the SQs explain the ground truth
    paper = _report_table(report, "### SuperQ-GRASP (paper: SuperQ-GRASP)")
    by_slot = {c[-1]: c for c in paper}
    ours = {r["object"]: r for r in rows if r["method"] == "SuperQ-GRASP"}
    assert by_slot["box_1"][1] == "18.32"  # the paper's Box 1 mRD, beside our box_1
    assert _same(by_slot["box_1"][7], ours["box_1"]["mNum"])
    assert "different objects" in report and "signed" in report


def test_a_mesh_file_runs_and_the_run_repeats(tmp_path: Path) -> None:
    mesh = tmp_path / "crate.obj"
    # A 6 cm-thick board (centimetres in the file): graspable across its thickness.
    trimesh.creation.box(extents=[60.0, 6.0, 50.0]).export(mesh)
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        assert (
            main(
                [
                    "eval",
                    "--out",
                    str(out),
                    "--quick",
                    "--objects",
                    str(mesh),
                    "--scale",
                    "0.01",
                    "--variant",
                    "original",
                    "--resolution",
                    "40",
                    "--no-pictures",
                ]
            )
            == 0
        )
    rows = _rows(outs[0] / "results.csv")
    assert [r["object"] for r in rows] == ["crate"] * 3
    assert {r["variant"] for r in rows} == {"original"}
    assert _rows(outs[0] / "fidelity.csv")[0]["diagonal_m"].startswith(
        "0.78"
    )  # sqrt(.6^2+.06^2+.5^2)
    for name in ("results.csv", "views.csv", "fidelity.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes()
    assert not (outs[0] / "pictures").exists()
