"""Assemble the visual geometry of a URDF into one mesh (for meshes that registry packages ship).

Only what static furniture models use: ``<visual>`` elements with ``<origin xyz rpy>`` and a
``<mesh filename scale>``, ``<box size>`` or ``<cylinder radius length>`` geometry, all in the
one link frame. Joints are ignored (the models read here have a single link).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..core.errors import InvalidInput


def _floats(text: str | None, n: int, default: float) -> np.ndarray:
    if not text:
        return np.full(n, default)
    vals = np.array([float(v) for v in text.split()])
    return vals if len(vals) == n else np.full(n, vals[0])


def _origin(visual: ET.Element) -> np.ndarray:
    """link_from_visual (4, 4): URDF rpy are fixed-axis roll, pitch, yaw (scipy 'xyz')."""
    o = visual.find("origin")
    xyz = _floats(o.get("xyz") if o is not None else None, 3, 0.0)
    rpy = _floats(o.get("rpy") if o is not None else None, 3, 0.0)
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    t[:3, 3] = xyz
    return t


def load_urdf_visuals(path: str | Path) -> trimesh.Trimesh:
    """One mesh [m] made of every visual of the URDF at ``path``."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (OSError, ET.ParseError) as err:
        raise InvalidInput(f"URDF {p} cannot be read: {err}") from None
    parts = []
    for visual in root.iter("visual"):
        geom = visual.find("geometry")
        if geom is None:
            continue
        link_from_visual = _origin(visual)
        if (m := geom.find("mesh")) is not None:
            part = trimesh.load(p.parent / m.get("filename", ""), force="mesh", process=False)
            part.apply_transform(np.diag(np.append(_floats(m.get("scale"), 3, 1.0), 1.0)))
        elif (b := geom.find("box")) is not None:
            part = trimesh.creation.box(extents=_floats(b.get("size"), 3, 0.0))
        elif (c := geom.find("cylinder")) is not None:
            part = trimesh.creation.cylinder(
                radius=float(c.get("radius", 0)), height=float(c.get("length", 0))
            )
        else:
            continue
        part.apply_transform(link_from_visual)
        parts.append(part)
    if not parts:
        raise InvalidInput(f"URDF {p} has no visual geometry")
    m = trimesh.util.concatenate(parts)
    return trimesh.Trimesh(vertices=m.vertices, faces=m.faces, process=False)
