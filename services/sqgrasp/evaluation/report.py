"""Write an evaluation's figures: CSV files, PNG pictures and ``report.md``.

Files in the output folder:

- ``results.csv``: one row per (object, method): ``object, method, mNum, mTD, mRD, views_ok``
  and the rest of the summary (no timings, so two runs with one seed give the same file);
- ``views.csv``: one row per (object, method, view): the view, grasps returned and valid,
  the chosen grasp's TD, RD and folded Euler angles;
- ``fidelity.csv``: one row per object: SQ count, IoU, Chamfer distances, how far the
  mesh the methods saw (reconstructed or built) is from the ground truth, and the floor
  SuperQ-GRASP's validation was given (its source, height error and tilt);
- ``timings.csv``: ``object, stage, seconds`` (the built variant's ``build`` and its
  ``build_*`` stages too: seconds stay out of the other CSVs so that they repeat);
- ``best_views.csv``: one row per (object, method): on how many views the method's chosen
  grasp has the least TD, the least RD, and both (ties count for each);
- ``gt_validity.csv``: one row per (object, method): grasps returned over all views, how many
  the ground truth accepts and the judge's reasons for the others (``fairness``);
- ``shared_views.csv``: one row per (object, baseline): SuperQ-GRASP's and the baseline's
  mean TD over the views where both have a valid grasp, and the object's mTD floor;
- ``weights.csv`` (when the run sweeps SuperQ-GRASP's rotation weight): one row per (object,
  weight) with its summary, and ``charts/rotation_weight.png``;
- ``pictures/<object>.png``, ``pictures/<object>_worst.png`` (SuperQ-GRASP's chosen grasp
  against the gripper at its worst view) and ``charts/{mNum,mTD,mRD}.png``;
- ``report.md``, which shows the same numbers as the CSVs, rounded.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from string import Template

import numpy as np

from .fairness import FAIL_REASONS, gt_validity_rows, paired_mtd_best, shared_view_rows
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
    "build_capture",
    "build_views",
    "registered",
    "isolation",
    "scale_source",
    "align_rms_m",
    "align_scale",
    "floor_source",
    "floor_error_m",
    "floor_tilt_deg",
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
#: report.md: the prose, with ``$name`` where write_report puts figures and tables.
REPORT_TEMPLATE = Template((Path(__file__).parent / "report_template.md").read_text())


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
                "build_capture": f.build_capture,
                "build_views": f.build_views,
                "registered": f.registered,
                "isolation": f.isolation,
                "scale_source": f.scale_source,
                "align_rms_m": f.align_rms_m,
                "align_scale": f.align_scale,
                "floor_source": f.floor_source,
                "floor_error_m": f.floor_error_m,
                "floor_tilt_deg": f.floor_tilt_deg,
                "candidates": f.candidates,
                "candidates_valid": f.candidates_valid,
                "error": f.error,
            }
        )
    return rows


def _block(lines: list[str]) -> str:
    """Markdown lines as one block for the template (its blank line after is the template's)."""
    return "\n".join(lines[:-1] if lines and lines[-1] == "" else lines)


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
    """Objects on which each method is best (ties count for each): mNum high, mTD / mRD low;
    "both": best on mTD and on mRD."""
    out = {m: {"mNum": 0, "mTD": 0, "mRD": 0, "both": 0} for m in METHODS}
    for r in results:
        best_on: dict[str, set[str]] = {}
        for metric, sign in (("mNum", -1.0), ("mTD", 1.0), ("mRD", 1.0)):
            vals = {m: getattr(r.methods[m].summary, metric) for m in METHODS}
            best_on[metric] = _best(vals, sign, skip_zero=metric == "mNum")
            for m in best_on[metric]:
                out[m][metric] += 1
        for m in best_on["mTD"] & best_on["mRD"]:
            out[m]["both"] += 1
    return out


def _best(vals: dict[str, float], sign: float, skip_zero: bool = False) -> set[str]:
    """The methods of the best finite value (lowest of sign * value); none if none is finite
    (or, with ``skip_zero``, if the best is 0)."""
    vals = {m: v for m, v in vals.items() if np.isfinite(v)}
    if not vals or (skip_zero and max(vals.values()) == 0):
        return set()
    best = min(sign * v for v in vals.values())
    return {m for m, v in vals.items() if sign * v == best}


def view_wins(results: list[ObjectResult]) -> list[dict[str, object]]:
    """Per (object, method): views where its chosen grasp has the least TD, the least RD, and
    both, among the methods with a valid grasp at that view (ties count for each)."""
    rows = []
    for r in results:
        count = {m: {"TD": 0, "RD": 0, "both": 0} for m in METHODS}
        n_views = len(r.methods[METHODS[0]].views)
        for i in range(n_views):
            res = {m: r.methods[m].views[i].result for m in METHODS}
            td = _best({m: v.translation for m, v in res.items()}, 1.0)
            rd = _best({m: v.rotation_deg for m, v in res.items()}, 1.0)
            for m in METHODS:
                count[m]["TD"] += m in td
                count[m]["RD"] += m in rd
                count[m]["both"] += m in td and m in rd
        rows += [
            {
                "object": r.name,
                "method": m,
                "views": n_views,
                **{f"best_{k}": v for k, v in count[m].items()},
            }
            for m in METHODS
        ]
    return rows


def _sweep_rows(results: list[ObjectResult]) -> list[dict[str, object]]:
    return [
        {
            "object": r.name,
            "rotation_weight": w,
            "mTD": s.mTD,
            "mRD": s.mRD,
            "views_ok": s.views_ok,
        }
        for r in results
        for w, s in r.methods[METHODS[0]].sweep.items()
    ]


def sweep_means(results: list[ObjectResult]) -> dict[float, dict[str, float]]:
    """Rotation weight -> SuperQ-GRASP's mean mTD / mRD over objects (with a valid view) and
    the objects on which it would be best on mTD / mRD against the other methods."""
    weights = sorted({w for r in results for w in r.methods[METHODS[0]].sweep})
    out = {}
    for w in weights:
        s = [r.methods[METHODS[0]].sweep[w] for r in results]
        ok = [x for x in s if x.views_ok > 0]
        best = {"mTD": 0, "mRD": 0}
        for r, x in zip(results, s, strict=True):
            for metric in best:
                vals = {m: getattr(r.methods[m].summary, metric) for m in METHODS[1:]}
                vals[METHODS[0]] = getattr(x, metric)
                best[metric] += METHODS[0] in _best(vals, 1.0)
        out[w] = {
            "mTD": float(np.mean([x.mTD for x in ok])) if ok else float("nan"),
            "mRD": float(np.mean([x.mRD for x in ok])) if ok else float("nan"),
            "best_mTD": float(best["mTD"]),
            "best_mRD": float(best["mRD"]),
        }
    return out


def _paper_tables(results: list[ObjectResult]) -> list[str]:
    """Table I of the paper beside our figures, one table per method."""
    by_name = {r.name: r for r in results}
    lines: list[str] = []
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


def _best_views_section(results: list[ObjectResult]) -> list[str]:
    rows = view_wins(results)
    by = {(r["object"], r["method"]): r for r in rows}
    lines = [
        "## Best per view",
        "",
        "Per object, the views on which each method's chosen grasp has the least TD, the least "
        "RD, and both (`TD / RD / both`, of the views; ties count for each; `best_views.csv`).",
        "",
    ]
    return lines + _table(
        ["object", "views", *METHODS],
        [
            [
                r.name,
                str(len(r.views)),
                *("{best_TD} / {best_RD} / {best_both}".format(**by[(r.name, m)]) for m in METHODS),
            ]
            for r in results
        ],
    )


def _gt_validity_section(rows: list[dict[str, object]]) -> list[str]:
    by = {(r["object"], r["method"]): r for r in rows}
    objects = list(dict.fromkeys(str(r["object"]) for r in rows))

    def cell(r: dict[str, object]) -> str:
        why = ", ".join(f"{k} {r[k]}" for k in FAIL_REASONS if r[k])
        return f"{r['valid_gt']}/{r['returned']} ({fmt(100 * float(str(r['fraction'])), 1)}%)" + (
            f": {why}" if why else ""
        )

    total = []
    for m in METHODS:
        ret = sum(int(str(by[(o, m)]["returned"])) for o in objects)
        ok = sum(int(str(by[(o, m)]["valid_gt"])) for o in objects)
        total.append(f"{ok}/{ret} ({fmt(100 * ok / ret if ret else math.nan, 1)}%)")
    lines = [
        "## Returned grasps valid on the ground truth",
        "",
        "Of the grasps each method returned over all views, how many the ground-truth judge "
        "accepts, and its reasons for the others (`gt_validity.csv`).",
        "",
    ]
    return lines + _table(
        ["object", *METHODS],
        [[o, *(cell(by[(o, m)]) for m in METHODS)] for o in objects] + [["all", *total]],
    )


def _shared_views_section(rows: list[dict[str, object]]) -> list[str]:
    by = {(r["object"], r["baseline"]): r for r in rows}
    objects = list(dict.fromkeys(str(r["object"]) for r in rows))
    baselines = METHODS[1:]

    def cell(r: dict[str, object]) -> str:
        below = float(str(r["baseline_mTD"])) < float(str(r["mTD_floor"]))
        return (
            f"{fmt(r['superq_TD'])} / {fmt(r['baseline_TD'])} ({r['shared_views']}); "
            f"mTD {fmt(r['baseline_mTD'])} over {r['baseline_views_ok']}"
            + (" < floor" if below else "")
        )

    wins = {
        b: sum(
            float(str(by[(o, b)]["superq_TD"])) <= float(str(by[(o, b)]["baseline_TD"]))
            for o in objects
            if int(str(by[(o, b)]["shared_views"]))
        )
        for b in baselines
    }
    shared = {b: sum(int(str(by[(o, b)]["shared_views"])) > 0 for o in objects) for b in baselines}
    lines = [
        "## mTD on shared views, and its floor",
        "",
        "mTD is the mean over a method's own views with a valid grasp, so a method that has "
        "grasps only from the near views averages shorter distances. Per baseline: "
        "`SuperQ-GRASP TD / baseline TD (views both have a valid grasp)`, then the baseline's "
        "own mTD and views. The floor is the least mTD any method with a valid grasp from "
        "every view can have (the gripper's distance to the true surface minus the closing "
        "region's reach, averaged over the views; `fairness`); '< floor' marks a baseline "
        "mTD no such method can beat. SuperQ-GRASP's TD is at most the baseline's on the "
        "shared views of "
        + ", ".join(f"{wins[b]} of {shared[b]} objects against {b}" for b in baselines)
        + " (`shared_views.csv`). Against every baseline at once (a baseline with no valid "
        f"grasp from any view counts as beaten): {len(paired_mtd_best(rows))} of "
        f"{len(objects)} objects.",
        "",
    ]
    return lines + _table(
        ["object", "SuperQ-GRASP mTD", "mTD floor", *baselines],
        [
            [
                o,
                fmt(by[(o, baselines[0])]["superq_mTD"]),
                fmt(by[(o, baselines[0])]["mTD_floor"]),
                *(cell(by[(o, b)]) for b in baselines),
            ]
            for o in objects
        ],
    )


def _sweep_section(sweep: dict[float, dict[str, float]], cfg: EvalConfig) -> list[str]:
    if not sweep:
        return []
    lines = [
        "## SuperQ-GRASP's rotation weight",
        "",
        "The same grasp sets queried with each rotation weight [m/rad] (score = translation + "
        f"weight x angle, top {cfg.top_k}), judged alike (`weights.csv`, "
        "`charts/rotation_weight.png`); objects best: against the other methods' figures above.",
        "",
    ]
    return lines + _table(
        ["weight [m/rad]", "mean mTD [m]", "mean mRD [deg]", "best mTD", "best mRD"],
        [
            [
                f"{w:g}",
                fmt(s["mTD"], 3),
                fmt(s["mRD"], 1),
                str(int(s["best_mTD"])),
                str(int(s["best_mRD"])),
            ]
            for w, s in sweep.items()
        ],
    )


VARIANT_TEXT = {
    "reconstructed": "the methods see a NeRF-like reconstruction of each object "
    "(`degrade.reconstruct_like_nerf`: marching cubes of a noisy coarse density, "
    "floaters, pinholes, Taubin smoothing)",
    "built": "the methods see the mesh that this project's model builder "
    "(`model_builder.build.build_model`) makes from rendered views of each object",
    "original": "the methods see each object's ground-truth mesh itself",
}


#: The built variant's capture, in words (``built.CAPTURES``).
CAPTURE_TEXT = {
    "plain": "on a plain background, with known poses",
    "room": "standing in a textured room, without poses or masks (pycolmap's poses, the "
    "object isolated by the region the cameras look at, the scale from a known distance "
    "between two cameras; the mesh brought into the object's frame by the rigid motion of "
    "the recovered camera centres onto the true ones)",
}


def _variant_text(cfg: EvalConfig) -> str:
    text = VARIANT_TEXT[cfg.variant]
    return f"{text} {CAPTURE_TEXT[cfg.build.capture]}" if cfg.variant == "built" else text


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
            f" ({b.capture} capture, {b.n_views} views of {intr.width}x{intr.height} px at elevations "
            f"{', '.join(f'{e:g}' for e in b.elevations_deg)} deg, field grid {b.resolution}^3, "
            f"{b.iterations} steps, {b.samples_per_ray} samples/ray, {b.rays_per_batch} rays/step, "
            f"device {b.device}, {b.threads} torch threads)"
        )
    return ""


def _results_table(rows: list[dict[str, object]]) -> list[str]:
    """One row per object and method, as results.csv."""
    return _table(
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
        [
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
        ],
    )


def _means_table(results: list[ObjectResult]) -> list[str]:
    """Per method: means over objects and the objects on which it is best."""
    means, w = method_means(results), wins(results)
    return _table(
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
            "best mTD and mRD",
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
                str(w[m]["both"]),
            ]
            for m in METHODS
        ],
    )


def _fidelity_table(fid_rows: list[dict[str, object]]) -> list[str]:
    """One row per object: the decomposition and the model against the ground truth."""
    return _table(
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


def _capture_section(fid_rows: list[dict[str, object]]) -> list[str]:
    """The built variant's captures: one row per object (``fidelity.csv``'s build columns)."""
    lines = [
        "",
        "### The built models' captures",
        "",
        "Views registered (all, with known poses; pycolmap's count without), how the object was "
        "told from the rest of the views, where the metric scale came from, and (pose-free "
        "capture) the recovered camera centres against the true ones after the rigid "
        "alignment: RMS residual and the similarity's scale factor (1: the known distance's "
        "scale is right); the floor SuperQ-GRASP's validation was given (the build's own, or "
        "level at the ground truth's lowest z) and how far it lies above the true floor under "
        "the object and how far it is tilted.",
        "",
    ]
    return lines + _table(
        [header for header, _ in CAPTURE_COLUMNS],
        [[cell(f) for _, cell in CAPTURE_COLUMNS] for f in fid_rows],
    )


def _per_diagonal(row: dict[str, object]) -> str:
    return fmt(100 * float(str(row["model_chamfer_m"])) / float(str(row["diagonal_m"])))


#: The built variant's capture table: (header, cell of a fidelity row).
CAPTURE_COLUMNS: tuple[tuple[str, Callable[[dict[str, object]], str]], ...] = (
    ("object", lambda f: str(f["object"])),
    ("capture", lambda f: str(f["build_capture"])),
    ("registered/views", lambda f: f"{f['registered']}/{f['build_views']}"),
    ("isolation", lambda f: str(f["isolation"])),
    ("scale source", lambda f: str(f["scale_source"])),
    ("camera RMS [mm]", lambda f: fmt(1000 * float(str(f["align_rms_m"])), 1)),
    ("similarity scale", lambda f: fmt(f["align_scale"], 4)),
    ("floor", lambda f: str(f["floor_source"])),
    ("floor height error [mm]", lambda f: fmt(1000 * float(str(f["floor_error_m"])), 1)),
    ("floor tilt [deg]", lambda f: fmt(f["floor_tilt_deg"], 2)),
    ("model vs gt IoU", lambda f: fmt(f["model_iou_gt"], 3)),
    ("model vs gt Chamfer [% diag]", _per_diagonal),
    ("error", lambda f: str(f["error"])),
)


def _timings_table(results: list[ObjectResult]) -> list[str]:
    """Seconds of the report's stages per object."""
    return _table(
        ["object", *REPORT_STAGES],
        [[r.name, *(fmt(r.seconds.get(k, float("nan"))) for k in REPORT_STAGES)] for r in results],
    )


def _picture_lines(out: Path, charts: list[Path], pictures: list[Path]) -> list[str]:
    """The Pictures section (no lines without pictures)."""
    if not (charts or pictures):
        return []
    lines = ["## Pictures", ""]
    lines += [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in charts]
    lines += [""]
    for p in pictures:
        lines += [f"### {p.stem}", "", f"![{p.stem}]({p.relative_to(out).as_posix()})", ""]
    return lines


def write_report(
    results: list[ObjectResult], cfg: EvalConfig, out: Path, command: str, wall_seconds: float
) -> dict[str, Path]:
    """All files of the module docstring into ``out``; returns them by name."""
    from .pictures import bar_chart, object_picture, weight_chart, worst_view_picture

    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    rows = result_rows(results)
    files["results.csv"] = _write_csv(out / "results.csv", RESULT_COLUMNS, rows)
    files["views.csv"] = _write_csv(out / "views.csv", VIEW_COLUMNS, _view_rows(results))
    files["best_views.csv"] = _write_csv(
        out / "best_views.csv",
        ("object", "method", "views", "best_TD", "best_RD", "best_both"),
        view_wins(results),
    )
    gt_rows = gt_validity_rows(results)
    files["gt_validity.csv"] = _write_csv(
        out / "gt_validity.csv",
        ("object", "method", "returned", "valid_gt", "fraction", *FAIL_REASONS),
        gt_rows,
    )
    shared_rows = shared_view_rows(results, cfg.gripper)
    files["shared_views.csv"] = _write_csv(
        out / "shared_views.csv", tuple(shared_rows[0]) if shared_rows else (), shared_rows
    )
    sweep = sweep_means(results)
    if sweep:
        files["weights.csv"] = _write_csv(
            out / "weights.csv",
            ("object", "rotation_weight", "mTD", "mRD", "views_ok"),
            _sweep_rows(results),
        )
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
            worst = worst_view_picture(r, cfg.gripper, out / "pictures" / f"{r.name}_worst.png")
            pictures += [worst] if worst else []
        names = [r.name for r in results]
        for metric, unit in CHART_METRICS:
            vals = {m: [getattr(r.methods[m].summary, metric) for r in results] for m in METHODS}
            charts.append(bar_chart(names, vals, metric, unit, out / "charts" / f"{metric}.png"))
        if sweep:
            charts.append(
                weight_chart(sweep, method_means(results), out / "charts" / "rotation_weight.png")
            )
    for p in pictures + charts:
        files[str(p.relative_to(out))] = p

    picture_lines = _picture_lines(out, charts, pictures)
    text = REPORT_TEMPLATE.substitute(
        variant=cfg.variant,
        variant_text=_variant_text(cfg),
        command=command,
        wall_seconds=f"{wall_seconds:.1f}",
        n_objects=len(results),
        n_views=cfg.n_views,
        radius=f"{cfg.radius:.2f}",
        top_k=cfg.top_k,
        resolution=cfg.resolution,
        variant_config=_variant_config(cfg),
        sampler_samples=cfg.sampler.n_samples,
        gripper=cfg.gripper.name,
        seed=cfg.seed,
        build_note=(
            " The build's seconds are the `build` stage below (per stage in `timings.csv`)."
            if cfg.variant == "built"
            else ""
        ),
        results_table=_block(_results_table(rows)),
        means_table=_block(
            _means_table(results)
            + _best_views_section(results)
            + _shared_views_section(shared_rows)
            + _gt_validity_section(gt_rows)
            + _sweep_section(sweep, cfg)
        ),
        fidelity_table=_block(
            _fidelity_table(fid_rows)
            + (_capture_section(fid_rows) if cfg.variant == "built" else [])
        ),
        timings_table=_block(_timings_table(results)),
        paper_tables=_block(_paper_tables(results)),
        pictures="\n".join(picture_lines) + "\n" if picture_lines else "",
    )
    (out / "report.md").write_text(text)
    files["report.md"] = out / "report.md"
    return files
