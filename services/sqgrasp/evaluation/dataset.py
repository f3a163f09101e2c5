"""The evaluation dataset: procedural objects, the shared real chairs, registry meshes, user files.

Every object is placed the same way: metres, z up, the floor at z = 0 and the footprint
centred on the z axis, so the viewpoint generator can look at its bounding-box centre.
"""

from __future__ import annotations

import importlib.util
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..core.errors import InvalidInput
from ..core.mesh_io import load_mesh
from .objects import BUILDERS, PAPER_COUNTS
from .urdf import load_urdf_visuals

log = logging.getLogger(__name__)

# The shared real chairs travel with the repository (tests/data, MIT licence beside them).
SHARED_DATA = Path(__file__).resolve().parents[3] / "tests" / "data"

# The Marching Primitives chairs come y-up in model units; real chairs are ~0.9 m tall.
REAL_CHAIRS: dict[str, tuple[str, float]] = {
    "mp_chair2": ("mp-chair2.obj", 0.9),
    "mp_chair6": ("mp-chair6.obj", 0.9),
}
# Furniture that the pybullet wheel ships in pybullet_data (URDF assemblies, already metres).
REGISTRY_URDFS: dict[str, str] = {
    "pybullet_table": "table/table.urdf",
    "pybullet_table_square": "table_square/table_square.urdf",
}
#: Small objects of the ``--quick`` run (few faces, fast to decompose).
QUICK_OBJECTS: tuple[str, ...] = ("box_1", "table_1", "mp_chair6")


@dataclass(frozen=True)
class EvalObject:
    """One object: ``mesh`` is the ground truth [m] that judges every grasp."""

    name: str
    category: str
    source: str  # "procedural", "shared", "registry" or "file"
    mesh: trimesh.Trimesh


def place_on_floor(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Copy of ``mesh`` translated so its footprint is centred on z and its bottom is z = 0."""
    lo, hi = mesh.bounds
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    out = mesh.copy()
    out.apply_translation(shift)
    return out


def synthetic_names() -> list[str]:
    """``<category>_<k>`` for the paper's 15 synthetic objects (3 chairs, 3 carts, ...)."""
    return [f"{cat}_{k}" for cat, n in PAPER_COUNTS.items() for k in range(1, n + 1)]


def registry_available() -> bool:
    return importlib.util.find_spec("pybullet_data") is not None


def dataset_names(include_registry: bool | None = None) -> list[str]:
    """Every dataset object name; registry meshes only when their package is installed."""
    names = synthetic_names() + list(REAL_CHAIRS)
    if include_registry if include_registry is not None else registry_available():
        names += list(REGISTRY_URDFS)
    return names


def _synthetic(name: str, seed: int) -> EvalObject:
    cat, _, k = name.rpartition("_")
    if cat not in BUILDERS or not k.isdigit() or int(k) < 1:
        raise InvalidInput(
            f"unknown synthetic object {name!r}; known categories {sorted(BUILDERS)}"
        )
    cat_index = sorted(BUILDERS).index(cat)
    rng = np.random.default_rng([seed, cat_index, int(k)])
    return EvalObject(name, cat, "procedural", place_on_floor(BUILDERS[cat](rng)))


def _real_chair(name: str) -> EvalObject:
    fname, height = REAL_CHAIRS[name]
    path = SHARED_DATA / fname
    if not path.exists():
        raise InvalidInput(f"{name}: shared mesh {path} is missing")
    m = load_mesh(path)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # y-up -> z-up
    m.apply_scale(height / float(m.extents[2]))
    return EvalObject(name, "chair", "shared", place_on_floor(m))


def _registry(name: str) -> EvalObject:
    if not registry_available():
        raise InvalidInput(
            f"{name} needs the pybullet package (pybullet_data); it is not installed"
        )
    import pybullet_data

    m = load_urdf_visuals(Path(pybullet_data.getDataPath()) / REGISTRY_URDFS[name])
    return EvalObject(name, "table", "registry", place_on_floor(m))


def load_object(name_or_path: str, scale: float = 1.0, seed: int = 0) -> EvalObject:
    """A dataset object by name, or a mesh file (``scale`` = metres per file unit).

    A file is placed on the floor like the dataset objects and assumed to be z-up.
    """
    if name_or_path in REAL_CHAIRS:
        return _real_chair(name_or_path)
    if name_or_path in REGISTRY_URDFS:
        return _registry(name_or_path)
    p = Path(name_or_path)
    if p.suffix and p.exists():
        return EvalObject(p.stem, "file", "file", place_on_floor(load_mesh(p, scale=scale)))
    if p.suffix:
        raise InvalidInput(f"mesh file {name_or_path!r} does not exist")
    return _synthetic(name_or_path, seed)
