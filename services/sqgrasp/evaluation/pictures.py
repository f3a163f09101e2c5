"""PNG pictures of an evaluation: per object the SQs, grasps and gripper; bar charts per metric.

matplotlib with the Agg backend (no display). The object render shows, for one view, one
panel per method: the ground-truth mesh (grey), the superquadrics (translucent colours, in
the SuperQ-GRASP panel), every returned grasp drawn as a parallel-jaw outline (green valid,
red invalid on the ground truth), the current gripper pose (blue) and a dotted line from it
to the chosen grasp. ``worst_view_picture`` draws one method's chosen grasp against the
gripper at the view where it needs the largest rotation.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from ..core.gripper import GripperSpec  # noqa: E402
from ..core.shapes import superquadric_mesh  # noqa: E402
from ..core.transforms import transform_points  # noqa: E402

if TYPE_CHECKING:
    from .harness import ObjectResult

MAX_DRAWN_FACES = 6000  # beyond this the mesh is drawn as sampled surface points
METHOD_COLOURS = {
    "SuperQ-GRASP": "tab:blue",
    "Sampler+Mesh": "tab:orange",
    "Sampler+Depth": "tab:green",
}


def gripper_segments(object_from_grasp: np.ndarray, gripper: GripperSpec) -> np.ndarray:
    """Outline (n * 4, 2, 3) [m] of parallel-jaw grippers: two fingers, the palm bar, a stem.

    ``object_from_grasp`` is (n, 4, 4) or (4, 4), in the grasp frame (+x approach,
    z closing, origin at the finger bases).
    """
    w, ll = gripper.opening / 2, gripper.finger_length
    back = gripper.palm_depth + gripper.wrist_length
    local = np.array(
        [
            [[0, 0, -w], [ll, 0, -w]],
            [[0, 0, w], [ll, 0, w]],  # fingers
            [[0, 0, -w], [0, 0, w]],  # palm bar
            [[0, 0, 0], [-back, 0, 0]],  # stem toward the wrist
        ],
        dtype=float,
    )
    poses = np.asarray(object_from_grasp, dtype=float).reshape(-1, 4, 4)
    out = [transform_points(p, local.reshape(-1, 3)).reshape(-1, 2, 3) for p in poses]
    return np.concatenate(out) if out else np.zeros((0, 2, 3))


def _draw_mesh(ax: plt.Axes, mesh: trimesh.Trimesh) -> None:
    if len(mesh.faces) <= MAX_DRAWN_FACES:
        ax.add_collection3d(
            Poly3DCollection(mesh.triangles, facecolor="0.75", edgecolor="none", alpha=0.35)
        )
    else:
        pts, _ = trimesh.sample.sample_surface(mesh, 4000, seed=0)
        ax.scatter(*np.asarray(pts).T, s=0.5, c="0.5", alpha=0.5)


def _set_limits(ax: plt.Axes, points: np.ndarray) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))


def object_picture(
    res: ObjectResult, gripper: GripperSpec, path: Path, view_index: int = 0
) -> Path:
    """One PNG: a panel per method at view ``view_index`` (see the module docstring)."""
    view = res.views[view_index]
    fig = plt.figure(figsize=(15, 5.4))
    gripper_pos = view.object_from_gripper[:3, 3]
    for k, (name, m) in enumerate(res.methods.items()):
        ax = fig.add_subplot(1, len(res.methods), k + 1, projection="3d")
        _draw_mesh(ax, res.gt)
        if name == "SuperQ-GRASP":
            cmap = plt.get_cmap("tab20")
            for i, sq in enumerate(res.superquadrics):
                sm = superquadric_mesh(sq, 10, 20)
                ax.add_collection3d(
                    Poly3DCollection(
                        sm.triangles, facecolor=cmap(i % 20), edgecolor="none", alpha=0.25
                    )
                )
        mv = m.views[view_index]
        for valid, colour in ((False, "red"), (True, "green")):
            sel = mv.valid == valid
            if sel.any():
                ax.add_collection3d(
                    Line3DCollection(
                        gripper_segments(mv.object_from_grasp[sel], gripper),
                        colors=colour,
                        linewidths=0.8,
                    )
                )
        ax.add_collection3d(
            Line3DCollection(
                gripper_segments(view.object_from_gripper, gripper), colors="blue", linewidths=2.0
            )
        )
        if mv.result.chosen is not None:
            target = mv.object_from_grasp[mv.result.chosen, :3, 3]
            ax.plot(*np.stack([gripper_pos, target]).T, ":", color="black", linewidth=1.0)
        _set_limits(ax, np.vstack([res.gt.bounds, gripper_pos[None]]))
        ax.view_init(elev=25, azim=np.degrees(view.azimuth) + 60)
        ax.set_title(
            f"{name}: {mv.result.n_valid} valid of {mv.result.n_returned}"
            + (f"\n{m.error}" if m.error else ""),
            fontsize=9,
        )
        ax.tick_params(labelsize=6)
    fig.suptitle(
        f"{res.name} ({res.variant} model; view {view.index}, {view.hemisphere} "
        f"r = {view.radius:.2f} m, el {np.degrees(view.elevation):.0f} deg, "
        f"az {np.degrees(view.azimuth):.0f} deg). Green valid, red invalid on the "
        f"ground truth, blue the gripper",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def worst_view(res: ObjectResult, method: str = "SuperQ-GRASP") -> int | None:
    """Index of the view where ``method``'s chosen grasp needs the largest rotation (ties:
    the larger translation, then the lower index); None when no view has a valid grasp."""
    ok = [
        (v.result.rotation_deg, v.result.translation, -i)
        for i, v in enumerate(res.methods[method].views)
        if v.result.chosen is not None
    ]
    return -max(ok)[2] if ok else None


def worst_view_picture(
    res: ObjectResult, gripper: GripperSpec, path: Path, method: str = "SuperQ-GRASP"
) -> Path | None:
    """One PNG: ``method``'s chosen grasp (green) against the gripper (blue) at its worst
    view (:func:`worst_view`), both with their approach (x, solid) and closing (z, dashed)
    axes; None when the method has no valid grasp at any view."""
    i = worst_view(res, method)
    if i is None:
        return None
    view, mv = res.views[i], res.methods[method].views[i]
    grasp = mv.object_from_grasp[mv.result.chosen]
    fig = plt.figure(figsize=(7.0, 5.6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    _draw_mesh(ax, res.gt)
    arrow = 0.6 * gripper.finger_length + gripper.opening
    for pose, colour in ((view.object_from_gripper, "blue"), (grasp, "green")):
        ax.add_collection3d(
            Line3DCollection(gripper_segments(pose, gripper), colors=colour, linewidths=2.0)
        )
        for axis, style in ((0, "-"), (2, "--")):
            tip = pose[:3, 3] + arrow * pose[:3, axis]
            ax.plot(*np.stack([pose[:3, 3], tip]).T, style, color=colour, linewidth=1.2)
    ax.plot(*np.stack([view.object_from_gripper[:3, 3], grasp[:3, 3]]).T, ":", color="black")
    _set_limits(ax, np.vstack([res.gt.bounds, view.object_from_gripper[:3, 3][None]]))
    ax.view_init(elev=25, azim=np.degrees(view.azimuth) + 60)
    ax.tick_params(labelsize=6)
    ax.set_title(
        f"{res.name}, {method}, worst view {view.index} (el {np.degrees(view.elevation):.0f}, "
        f"az {np.degrees(view.azimuth):.0f} deg):\nTD {mv.result.translation:.2f} m, "
        f"RD {mv.result.rotation_deg:.0f} deg. Blue the gripper, green the chosen grasp; "
        "solid approach, dashed closing axis",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def weight_chart(
    sweep: dict[float, dict[str, float]], means: dict[str, dict[str, float]], path: Path
) -> Path:
    """SuperQ-GRASP's mean mTD and mRD against the rotation weight (``report.sweep_means``),
    the other methods' means as horizontal lines and the default weight marked."""
    from ..core.ranking import DEFAULT_ROTATION_WEIGHT_M_PER_RAD

    w = np.array(list(sweep))
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.0))
    for ax, metric, unit in ((axes[0], "mTD", "m"), (axes[1], "mRD", "deg")):
        ax.plot(w, [s[metric] for s in sweep.values()], "o-", color=METHOD_COLOURS["SuperQ-GRASP"])
        for name, m in means.items():
            if name != "SuperQ-GRASP":
                ax.axhline(m[metric], color=METHOD_COLOURS.get(name), ls="--", lw=1, label=name)
        ax.axvline(DEFAULT_ROTATION_WEIGHT_M_PER_RAD, color="0.4", ls=":", lw=1, label="default")
        ax.set_xscale("symlog", linthresh=0.05)
        ax.set_xlabel("rotation weight [m/rad]")
        ax.set_ylabel(f"mean {metric} [{unit}]")
        ax.tick_params(labelsize=7)
    axes[1].legend(fontsize=7)
    fig.suptitle("SuperQ-GRASP (dots) against the rotation weight; lower is better", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def bar_chart(
    objects: list[str], values: dict[str, list[float]], metric: str, unit: str, path: Path
) -> Path:
    """Grouped bars: one group per object, one bar per method (``values[method][i]``)."""
    n_methods = max(len(values), 1)
    x = np.arange(len(objects))
    width = 0.8 / n_methods
    fig, ax = plt.subplots(figsize=(max(6.0, 0.6 * len(objects) + 2), 3.6))
    for k, (method, vals) in enumerate(values.items()):
        v = np.nan_to_num(
            np.asarray(vals, dtype=float), nan=0.0
        )  # a method with no valid view: 0 height
        ax.bar(
            x + (k - (n_methods - 1) / 2) * width,
            v,
            width,
            label=method,
            color=METHOD_COLOURS.get(method),
        )
    ax.set_xticks(x, objects, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel(f"{metric} [{unit}]" if unit else metric)
    ax.set_title(f"{metric} per object and method")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
