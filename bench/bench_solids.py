"""Thick solids through ``decompose``: Marching Primitives' box start against the reference's
small start alone (``MPParams(box_start_fill=0)``), in the same run.

Each solid is one watertight part, so its known answer is one superquadric. Printed per solid
and per variant: SQs, the fitting-grid IoU ``decompose`` reports, the true volume IoU against
the solid (random points, ``evaluation.shape_set.true_volume_iou``) and the seconds of the
whole decomposition (SDF, MP, refinement, thin parts). Nothing is asserted.

    .venv/bin/python bench/bench_solids.py
"""

from __future__ import annotations

import time

import trimesh

from sqgrasp.core.marching_primitives import MPParams
from sqgrasp.core.pipeline import DecomposeParams, decompose
from sqgrasp.evaluation.shape_set import true_volume_iou

TURN = trimesh.transformations.euler_matrix(0.4, 0.3, 0.2)


def _suitcase() -> list[trimesh.Trimesh]:
    """A 0.45 x 0.25 x 0.65 m case with a 12 cm handle on two posts: four solids."""
    move = trimesh.transformations.translation_matrix
    return [
        trimesh.creation.box((0.45, 0.25, 0.65), transform=move([0, 0, 0.325])),
        trimesh.creation.box((0.12, 0.025, 0.025), transform=move([0, 0, 0.70])),
        *[
            trimesh.creation.box((0.02, 0.02, 0.06), transform=move([x, 0, 0.675]))
            for x in (-0.05, 0.05)
        ],
    ]


SOLIDS: dict[str, list[trimesh.Trimesh]] = {
    "cube 0.5 m": [trimesh.creation.box((0.5, 0.5, 0.5))],
    "box 0.6 x 0.4 x 0.45 m, turned": [trimesh.creation.box((0.6, 0.4, 0.45), transform=TURN)],
    "cylinder r 0.2 m, h 0.6 m": [trimesh.creation.cylinder(0.2, 0.6, sections=64)],
    "sphere r 0.3 m": [trimesh.creation.icosphere(4, 0.3)],
    "suitcase with a handle (4 parts)": _suitcase(),
}
VARIANTS = {
    "box start (default)": DecomposeParams(),
    "reference start only": DecomposeParams(mp=MPParams(box_start_fill=0.0)),
}


def main() -> None:
    print(f"{'solid':34s} {'variant':22s} {'SQs':>4s} {'grid IoU':>9s} {'true IoU':>9s} {'s':>7s}")
    for name, parts in SOLIDS.items():
        mesh = trimesh.util.concatenate(parts)
        for variant, params in VARIANTS.items():
            t0 = time.perf_counter()
            dec = decompose(mesh, params)
            seconds = time.perf_counter() - t0
            true = true_volume_iou(dec.superquadrics, parts)
            print(
                f"{name:34s} {variant:22s} {len(dec.superquadrics):4d} {dec.iou:9.3f} "
                f"{true:9.3f} {seconds:7.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
