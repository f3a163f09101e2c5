"""Write an evaluation's figures: CSV files, PNG pictures and ``report.md``.

Files in the output folder:

- ``results.csv``: one row per (object, method): ``object, method, mNum, mTD, mRD, views_ok``
  and the rest of the summary (no timings, so two runs with one seed give the same file);
- ``views.csv``: one row per (object, method, view): the view, grasps returned and valid,
  the chosen grasp's TD, RD and folded Euler angles;
- ``fidelity.csv``: one row per object: SQ count, IoU, Chamfer distances, and how far the
  mesh the methods saw (reconstructed or built) is from the ground truth;
- ``timings.csv``: ``object, stage, seconds`` (the built variant's ``build`` and its
  ``build_*`` stages too: seconds stay out of the other CSVs so that they repeat);
- ``pictures/<object>.png`` and ``charts/{mNum,mTD,mRD}.png``;
- ``report.md``, which shows the same numbers as the CSVs, rounded.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .harness import METHODS, EvalConfig, ObjectResult
from .paper_table import PAPER_METHOD, TABLE_I

RESULT_COLUMNS = (
    "object",
    "category",
    "source",
    "variant",
    "method",
    "mNum",
    "mTD",
    "mRD",
    "mRD_euler",
    "mRD_ref_signed",
    "views",
    "views_ok",
    "returned_mean",
    "error",
)
FIDELITY_COLUMNS = (
    "object",
    "category",
    "source",
    "variant",
    "faces",
    "diagonal_m",
    "n_sq",
    "iou_model",
    "iou_gt",
    "true_iou_gt",
    "chamfer_m",
    "chamfer_pct",
    "model_chamfer_m",
    "model_iou_gt",
    "candidates",
    "candidates_valid",
    "error",
)
VIEW_COLUMNS = (
    "object",
    "method",
    "view",
    "hemisphere",
    "radius_m",
    "elevation_deg",
    "azimuth_deg",
    "returned",
    "valid",
    "TD_m",
    "RD_deg",
    "euler_x_deg",
    "euler_y_deg",
    "euler_z_deg",
)
#: Stages shown in the report's timing table (all stages are in timings.csv).
REPORT_STAGES = (
    "degrade",
    "build",
    "superq_sdf",
    "superq_mp",
    "superq_plan",
    "superq_query",
    "sampler_mesh_sample",
    "sampler_depth_render",
    "sampler_depth_sample",
    "judge",
    "object_total",
)
CHART_METRICS = (("mNum", ""), ("mTD", "m"), ("mRD", "deg"))


def fmt(x: object, digits: int = 2) -> str:
    """A number as the report shows it; NaN (no view succeeded) as an en dash."""
    v = float(x)
    return "–" if math.isnan(v) else f"{v:.{digits}f}"


def _csv_value(x: object) -> object:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else repr(x)
    return x


def _write_csv(path: Path, columns: Sequence[str], rows: Iterable[dict[str, object]]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns))
        w.writeheader()
        for r in rows:
            w.writerow({k: _csv_value(r[k]) for k in columns})
    return path


def result_rows(results: list[ObjectResult]) -> list[dict[str, object]]:
    rows = []
    for r in results:
        for name in METHODS:
            m = r.methods[name]
            s = m.summary
            rows.append(
                {
                    "object": r.name,
                    "category": r.category,
                    "source": r.source,
                    "variant": r.variant,
                    "method": name,
                    "mNum": s.mNum,
                    "mTD": s.mTD,
                    "mRD": s.mRD,
                    "mRD_euler": s.mRD_euler,
                    "mRD_ref_signed": s.mRD_ref_signed,
                    "views": s.views,
                    "views_ok": s.views_ok,
                    "returned_mean": m.returned_mean,
                    "error": m.error,
                }
            )
    return rows


def _view_rows(results: list[ObjectResult]) -> Iterable[dict[str, object]]:
    for r in results:
        for name in METHODS:
            for view, mv in zip(r.views, r.methods[name].views, strict=True):
                v = mv.result
                yield {
                    "object": r.name,
                    "method": name,
                    "view": view.index,
                    "hemisphere": view.hemisphere,
                    "radius_m": view.radius,
                    "elevation_deg": float(np.degrees(view.elevation)),
                    "azimuth_deg": float(np.degrees(view.azimuth)),
                    "returned": v.n_returned,
                    "valid": v.n_valid,
                    "TD_m": v.translation,
                    "RD_deg": v.rotation_deg,
                    "euler_x_deg": float(v.euler_deg[0]),
                    "euler_y_deg": float(v.euler_deg[1]),
                    "euler_z_deg": float(v.euler_deg[2]),
                }


def _fidelity_rows(results: list[ObjectResult]) -> list[dict[str, object]]:
    rows = []
    for r in results:
        f = r.fidelity
        rows.append(
            {
                "object": r.name,
                "category": r.category,
                "source": r.source,
                "variant": r.variant,
                "faces": r.faces,
                "diagonal_m": r.diagonal,
                "n_sq": f.n_sq,
                "iou_model": f.iou_model,
                "iou_gt": f.iou_gt,
                "true_iou_gt": f.true_iou_gt,
                "chamfer_m": f.chamfer_m,
                "chamfer_pct": f.chamfer_pct,
                "model_chamfer_m": f.model_chamfer_m,
                "model_iou_gt": f.model_iou_gt,
                "candidates": f.candidates,
                "candidates_valid": f.candidates_valid,
                "error": f.error,
            }
        )
    return rows


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


def method_means(results: list[ObjectResult]) -> dict[str, dict[str, float]]:
    """Per method: mean over objects of mNum, and of mTD / mRD over objects with a valid view."""
    out = {}
    for name in METHODS:
        s = [r.methods[name].summary for r in results]
        finite = [x for x in s if x.views_ok > 0]
        out[name] = {
            "mNum": float(np.mean([x.mNum for x in s])) if s else float("nan"),
            "mTD": float(np.mean([x.mTD for x in finite])) if finite else float("nan"),
            "mRD": float(np.mean([x.mRD for x in finite])) if finite else float("nan"),
            "mRD_ref_signed": float(np.mean([x.mRD_ref_signed for x in finite]))
            if finite
            else float("nan"),
            "objects_ok": float(len(finite)),
        }
    return out


def wins(results: list[ObjectResult]) -> dict[str, dict[str, int]]:
    """Objects on which each method is best (ties count for each): mNum high, mTD / mRD low."""
    out = {m: {"mNum": 0, "mTD": 0, "mRD": 0} for m in METHODS}
    for r in results:
        for metric, sign in (("mNum", -1.0), ("mTD", 1.0), ("mRD", 1.0)):
            vals = {m: getattr(r.methods[m].summary, metric) for m in METHODS}
            vals = {m: v for m, v in vals.items() if np.isfinite(v)}
            if not vals or (metric == "mNum" and max(vals.values()) == 0):
                continue
            best = min(sign * v for v in vals.values())
            for m, v in vals.items():
                if sign * v == best:
                    out[m][metric] += 1
    return out


def _paper_section(results: list[ObjectResult]) -> list[str]:
    by_name = {r.name: r for r in results}
    lines = [
        "## Paper's Table I beside ours (different objects)",
        "",
        "The paper's numbers are for *its* objects (PartNet-Mobility models and real scans, "
        "NeRF-reconstructed) and its baselines are Contact-GraspNet; ours are our procedural "
        "objects in the same category slot and the geometric sampler. **A row compares two "
        "different objects that share a category and an index**, not a reproduction of that "
        "object. The paper's mRD is the reference code's signed-average formula, so the "
        "column beside it is our `mRD_ref_signed` (same formula); our headline mRD (mean "
        "absolute geodesic angle) follows. Real-world rows have no counterpart here.",
        "",
    ]
    for ours in METHODS:
        paper = PAPER_METHOD[ours]
        lines.append(f"### {ours} (paper: {paper})")
        lines.append("")
        rows = []
        for row in TABLE_I:
            p_rd, p_td, p_num = row.figures[paper]
            r = by_name.get(row.slot) if row.slot else None
            s = r.methods[ours].summary if r else None
            rows.append(
                [
                    row.object,
                    f"{p_rd:.2f}",
                    fmt(s.mRD_ref_signed) if s else "",
                    fmt(s.mRD) if s else "",
                    f"{p_td:.2f}",
                    fmt(s.mTD) if s else "",
                    f"{p_num:.2f}",
                    fmt(s.mNum) if s else "",
                    row.slot if r else "(not in this run)",
                ]
            )
        lines += _table(
            [
                "paper object",
                "paper mRD",
                "ours mRD (ref formula)",
                "ours mRD (geodesic)",
                "paper mTD [m]",
                "ours mTD [m]",
                "paper mNum",
                "ours mNum",
                "our object",
            ],
            rows,
        )
    return lines


VARIANT_TEXT = {
    "reconstructed": "the methods see a NeRF-like reconstruction of each object "
    "(`degrade.reconstruct_like_nerf`: marching cubes of a noisy coarse density, "
    "floaters, pinholes, Taubin smoothing)",
    "built": "the methods see the mesh that this project's model builder "
    "(`model_builder.build.build_model`) makes from rendered views of each object "
    "with known poses",
    "original": "the methods see each object's ground-truth mesh itself",
}


def _variant_config(cfg: EvalConfig) -> str:
    if cfg.variant == "reconstructed":
        d = cfg.degrade
        return (
            f" (degradation grid {d.resolution}, noise {d.noise}, {d.floaters} floaters, "
            f"{d.holes} holes of radius {d.hole_radius} voxel, Taubin {d.taubin_iterations})"
        )
    if cfg.variant == "built":
        b = cfg.build
        intr = b.intrinsics()
        return (
            f" ({b.n_views} views of {intr.width}x{intr.height} px at elevations "
            f"{', '.join(f'{e:g}' for e in b.elevations_deg)} deg, field grid {b.resolution}^3, "
            f"{b.iterations} steps, {b.samples_per_ray} samples/ray, {b.rays_per_batch} rays/step, "
            f"device {b.device}, {b.threads} torch threads)"
        )
    return ""


def write_report(
    results: list[ObjectResult], cfg: EvalConfig, out: Path, command: str, wall_seconds: float
) -> dict[str, Path]:
    """All files of the module docstring into ``out``; returns them by name."""
    from .pictures import bar_chart, object_picture

    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    rows = result_rows(results)
    files["results.csv"] = _write_csv(out / "results.csv", RESULT_COLUMNS, rows)
    files["views.csv"] = _write_csv(out / "views.csv", VIEW_COLUMNS, _view_rows(results))
    fid_rows = _fidelity_rows(results)
    files["fidelity.csv"] = _write_csv(out / "fidelity.csv", FIDELITY_COLUMNS, fid_rows)
    files["timings.csv"] = _write_csv(
        out / "timings.csv",
        ("object", "stage", "seconds"),
        (
            {"object": r.name, "stage": k, "seconds": v}
            for r in results
            for k, v in sorted(r.seconds.items())
        ),
    )

    pictures: list[Path] = []
    charts: list[Path] = []
    if cfg.pictures:
        (out / "pictures").mkdir(exist_ok=True)
        (out / "charts").mkdir(exist_ok=True)
        for r in results:
            pictures.append(object_picture(r, cfg.gripper, out / "pictures" / f"{r.name}.png"))
        names = [r.name for r in results]
        for metric, unit in CHART_METRICS:
            vals = {m: [getattr(r.methods[m].summary, metric) for r in results] for m in METHODS}
            charts.append(bar_chart(names, vals, metric, unit, out / "charts" / f"{metric}.png"))
    for p in pictures + charts:
        files[str(p.relative_to(out))] = p

    lines = [
        "# SuperQ-GRASP evaluation: Table I protocol",
        "",
        f"**Variant: `{cfg.variant}`**: {VARIANT_TEXT[cfg.variant]}; the ground-truth mesh "
        "judges every grasp.",
        "",
        f"Command: `{command}`  ",
        f"Wall time: {wall_seconds:.1f} s for {len(results)} objects.  ",
        f"Config: {cfg.n_views} views per object (half at r = {cfg.radius:.2f} m, half at 1.5 r), "
        f"top {cfg.top_k} grasps per method and view, SDF resolution {cfg.resolution}, "
        f"variant `{cfg.variant}`"
        + _variant_config(cfg)
        + f", sampler {cfg.sampler.n_samples} samples, gripper `{cfg.gripper.name}`, seed {cfg.seed}.",
        "",
        "Every method's grasps are judged by one `GraspValidator` on the object's ground-truth "
        "mesh (collision with clearance, antipodal contacts, width). Per view the chosen grasp "
        "is the valid one of least rotation from the current gripper pose. **mNum**: valid "
        "grasps per view over all views; **mTD** [m] and **mRD** [deg]: translation and "
        "rotation from the gripper to the chosen grasp, over the views with a valid grasp "
        "(`views_ok`). Lower mTD/mRD means a grasp on the near side; they are not errors "
        "against a ground truth.",
        "",
        "## Results per object",
        "",
    ]
    table_rows = [
        [
            str(r["object"]),
            str(r["method"]),
            fmt(r["mNum"]),
            fmt(r["mTD"]),
            fmt(r["mRD"]),
            fmt(r["mRD_euler"]),
            fmt(r["mRD_ref_signed"]),
            f"{r['views_ok']}/{r['views']}",
            fmt(r["returned_mean"], 1),
            str(r["error"]),
        ]
        for r in rows
    ]
    lines += _table(
        [
            "object",
            "method",
            "mNum",
            "mTD [m]",
            "mRD [deg]",
            "mRD Euler [deg]",
            "mRD ref-signed [deg]",
            "views_ok",
            "returned/view",
            "error",
        ],
        table_rows,
    )

    means, w = method_means(results), wins(results)
    lines += [
        "## Over all objects",
        "",
        "Means over objects (mTD, mRD over the objects with at least one valid view) and "
        "the number of objects on which each method is best (ties count for each), as the "
        "paper counts them.",
        "",
    ]
    lines += _table(
        [
            "method",
            "mean mNum",
            "mean mTD [m]",
            "mean mRD [deg]",
            "mean mRD ref-signed [deg]",
            "objects with a valid view",
            "best mNum",
            "best mTD",
            "best mRD",
        ],
        [
            [
                m,
                fmt(means[m]["mNum"]),
                fmt(means[m]["mTD"]),
                fmt(means[m]["mRD"]),
                fmt(means[m]["mRD_ref_signed"]),
                f"{int(means[m]['objects_ok'])}/{len(results)}",
                str(w[m]["mNum"]),
                str(w[m]["mTD"]),
                str(w[m]["mRD"]),
            ]
            for m in METHODS
        ],
    )
    lines += [
        "## How mRD is computed, and what the reference did",
        "",
        "- **mRD** (our headline): the geodesic angle of `R_cur^T R_grasp`, the minimum over "
        "the grasp and its 180-degree roll twin, averaged over views as an absolute value.",
        "- **mRD Euler** (the paper's variant): the relative rotation as extrinsic 'xyz' Euler "
        "angles with the roll folded into [-90, 90] deg; the mean of the absolute angles over "
        "views and the 3 components.",
        "- **mRD ref-signed**: what the reference code (`baseline_comparison.py`) printed: "
        "`mean_k |sum_views r_k / n_ok|`. It averages the *signed* Euler angles over the views "
        "before taking the absolute value, so a view needing +30 deg and one needing -30 deg "
        "about the same axis cancel to 0. The figure is therefore never larger than mRD Euler "
        "and can be much smaller than any single view's rotation (on one object's 8 views: "
        "14.0 deg from the reference code's formula against a mean |angle| of 35.2 deg). The "
        "paper's Table I used this formula; compare it with our ref-signed column, not with "
        "our mRD.",
        "",
        "## Decomposition fidelity",
        "",
        f"SQs from the mesh the methods see (variant `{cfg.variant}`: the reconstruction, the "
        "built model or the ground truth itself). "
        "IoU is the voxel IoU of the SQ union against the occupancy of the mesh it decomposed "
        "(model) and of the ground truth (gt), on the SDF grid; true IoU gt is the volume IoU "
        "against the ground truth at random points (a twice finer SDF of it), which does not "
        "depend on where the grid planes fall; Chamfer is the symmetric "
        "Chamfer distance between the SQ union's surface and the ground-truth surface, in "
        "metres and in % of the ground truth's bounding-box diagonal. The model-vs-gt columns "
        "compare the mesh the methods saw with the ground truth (Chamfer, and volume IoU on a "
        "64^3 grid): how far the reconstruction or the build itself is off."
        + (
            " The build's seconds are the `build` stage below (per stage in `timings.csv`)."
            if cfg.variant == "built"
            else ""
        ),
        "",
    ]
    lines += _table(
        [
            "object",
            "faces",
            "diagonal [m]",
            "SQs",
            "IoU model",
            "IoU gt",
            "true IoU gt",
            "Chamfer [m]",
            "Chamfer [% diag]",
            "model vs gt Chamfer [m]",
            "candidates valid/all",
            "model vs gt IoU",
            "error",
        ],
        [
            [
                str(f["object"]),
                str(f["faces"]),
                fmt(f["diagonal_m"]),
                str(f["n_sq"]),
                fmt(f["iou_model"], 3),
                fmt(f["iou_gt"], 3),
                fmt(f["true_iou_gt"], 3),
                fmt(f["chamfer_m"], 4),
                fmt(f["chamfer_pct"]),
                fmt(f["model_chamfer_m"], 4),
                f"{f['candidates_valid']}/{f['candidates']}",
                fmt(f["model_iou_gt"], 3),
                str(f["error"]),
            ]
            for f in fid_rows
        ],
    )
    lines += [
        "## Seconds per stage",
        "",
        "Totals per object over all views (query, render and sampling stages summed over "
        "the views; `judge` is the ground-truth validation of every method's grasps). "
        "All stages are in `timings.csv`.",
        "",
    ]
    lines += _table(
        ["object", *REPORT_STAGES],
        [[r.name, *(fmt(r.seconds.get(k, float("nan"))) for k in REPORT_STAGES)] for r in results],
    )
    lines += _paper_section(results)
    if charts or pictures:
        lines += ["## Pictures", ""]
        lines += [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in charts]
        lines += [""]
        for p in pictures:
            lines += [f"### {p.stem}", "", f"![{p.stem}]({p.relative_to(out).as_posix()})", ""]
    lines += [
        "## Protocol notes",
        "",
        "- Viewpoints: elevations 0/18/36/54 deg and azimuths in 15-degree steps as the "
        "reference, drawn without replacement from a seeded generator (the reference drew with "
        "replacement, unseeded, and ran only the first view). The gripper shares the camera's "
        "origin and approaches along its optical axis. The inner radius is raised to "
        "0.5 diagonal + 0.5 m for objects so large the camera would be inside them.",
        "- SuperQ-GRASP validates its candidates on the mesh it was given (the reconstruction), "
        "then returns the nearest valid grasps (`make_query_index(...).query(k=top_k)`); those "
        "are judged again on the ground truth here, so reconstruction errors show up as "
        "invalid grasps.",
        "- Sampler+Mesh samples the whole model (no approach filter), so its grasps do not depend "
        "on the view: every view judges the same grasps and only the chosen one differs.",
        "- Sampler+Depth ray-casts the ground-truth mesh at the Spot hand camera (640x480, "
        "f = 552 px), depth range 0.2-4 m (the reference's 2 m cut dropped most 2.4 m views), "
        "and keeps hands approaching from the camera's side.",
        "- The reconstructed variant (`degrade.reconstruct_like_nerf`) resamples the object by "
        "marching cubes on a coarse density grid with noise, floaters, holes and Taubin "
        "smoothing. Its holes are 2 voxels in radius; the core's SDF keeps the inside through "
        "them with its winding-number fallback (`core/sdf.py`).",
        "- The built variant (`evaluation.built`) renders the ground truth (textured, Lambert, "
        "white background) from rings of cameras above the bounding-box centre (never from "
        "below: the object stands on the floor), turned about the vertical by a seeded angle, "
        "and runs `build_model` with those known poses on a seeded CPU field; its mesh is in "
        "the object's frame, in metres. Parts thinner than about a field voxel come back "
        "thickened or missing, the underside stays as the visual hull leaves it.",
        "- The baselines stand in for Contact-GraspNet, whose weights cannot be downloaded here.",
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
    files["report.md"] = out / "report.md"
    return files
