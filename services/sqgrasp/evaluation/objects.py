"""Procedural large objects at real-world scale, in the paper's categories.

Every builder takes a ``numpy.random.Generator`` and returns a polygon soup of watertight
parts (boxes, cylinders, tori) that overlap where they touch, as downloaded furniture models
do. Frame: metres, z up, the floor at z = 0, the footprint centred on the z axis.
Proportions and details (legs, rails, slats, handles, rims, wheels) vary with the seed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
from numpy.typing import ArrayLike

Rng = np.random.Generator
Builder = Callable[[Rng], trimesh.Trimesh]


def _box(extents: ArrayLike, centre: ArrayLike) -> trimesh.Trimesh:
    return trimesh.creation.box(
        extents=np.asarray(extents, dtype=float),
        transform=trimesh.transformations.translation_matrix(np.asarray(centre, dtype=float)),
    )


def _rod(p0: ArrayLike, p1: ArrayLike, radius: float, sections: int = 16) -> trimesh.Trimesh:
    """Cylinder of ``radius`` [m] from point p0 to point p1."""
    seg = np.array([p0, p1], dtype=float)
    return trimesh.creation.cylinder(radius=radius, segment=seg, sections=sections)


def _ring(centre: ArrayLike, major: float, minor: float) -> trimesh.Trimesh:
    """Horizontal torus (a rim) centred at ``centre``."""
    return trimesh.creation.torus(
        major,
        minor,
        major_sections=48,
        minor_sections=10,
        transform=trimesh.transformations.translation_matrix(np.asarray(centre, dtype=float)),
    )


def _wheel(centre: ArrayLike, radius: float, width: float, axis: ArrayLike) -> trimesh.Trimesh:
    c = np.asarray(centre, dtype=float)
    a = np.asarray(axis, dtype=float) * width / 2
    return _rod(c - a, c + a, radius, sections=24)


def _armrests(
    rest: list[float], y: float, z_seat: float, z_arm: float, x_post: float, r_post: float
) -> list[trimesh.Trimesh]:
    """A chair's two armrests at +-y [m]: boxes of extents ``rest`` centred at x = 0, z_arm,
    each on a post of radius r_post at x_post from the seat (z_seat) up to them."""
    out = []
    for sy in (-1, 1):
        out.append(_box(rest, [0.0, sy * y, z_arm]))
        out.append(_rod([x_post, sy * y, z_seat], [x_post, sy * y, z_arm], r_post))
    return out


def _uniforms(rng: Rng, *ranges: tuple[float, float]) -> list[float]:
    """One ``rng.uniform(low, high)`` per (low, high) range, drawn in the order given."""
    return [rng.uniform(low, high) for low, high in ranges]


def _join(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """The soup of the parts; ``metadata["solids"]`` keeps the watertight parts themselves,
    whose union is the object's true occupancy (``evaluation.shape_set.solid_occupancy``)."""
    m = trimesh.util.concatenate(parts)
    out = trimesh.Trimesh(vertices=m.vertices, faces=m.faces, process=False)
    out.metadata["solids"] = [trimesh.Trimesh(p.vertices, p.faces, process=False) for p in parts]
    return out


def _legs(
    rng: Rng,
    half_x: float,
    half_y: float,
    height: float,
    round_legs: bool,
    size: float,
    splay: float = 0.0,
) -> list[trimesh.Trimesh]:
    parts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            top = np.array([sx * (half_x - size), sy * (half_y - size), height])
            foot = top + np.array([sx * splay, sy * splay, -height])
            if round_legs:
                parts.append(_rod(foot, top, size / 2))
            else:
                parts.append(_box([size, size, height], (top + foot) / 2))
    return parts


def chair(rng: Rng) -> trimesh.Trimesh:
    """Dining chair: 4 legs, seat, stretchers, a backrest of slats or a panel, maybe arms."""
    w, d = rng.uniform(0.40, 0.52), rng.uniform(0.40, 0.50)
    h_seat, t_seat = rng.uniform(0.42, 0.48), rng.uniform(0.025, 0.045)
    leg = rng.uniform(0.03, 0.045)
    round_legs = bool(rng.random() < 0.5)
    parts = _legs(rng, w / 2, d / 2, h_seat - t_seat, round_legs, leg, splay=rng.uniform(0, 0.03))
    parts.append(_box([w, d, t_seat], [0, 0, h_seat - t_seat / 2]))
    z_st = rng.uniform(0.12, 0.2)
    for sy in (-1, 1):  # side stretchers
        parts.append(
            _rod(
                [-w / 2 + leg, sy * (d / 2 - leg), z_st],
                [w / 2 - leg, sy * (d / 2 - leg), z_st],
                0.01,
            )
        )
    back_h = rng.uniform(0.35, 0.5)
    x_back = -w / 2 + leg / 2
    for sy in (-1, 1):  # back posts continue the rear legs
        parts.append(_box([leg, leg, back_h], [x_back, sy * (d / 2 - leg), h_seat + back_h / 2]))
    parts.append(_box([leg, d, rng.uniform(0.05, 0.09)], [x_back, 0, h_seat + back_h]))  # top rail
    if rng.random() < 0.5:
        n = int(rng.integers(2, 5))
        for y in np.linspace(-d / 2 + 2 * leg, d / 2 - 2 * leg, n):
            parts.append(_box([0.018, 0.03, back_h], [x_back, y, h_seat + back_h / 2]))
    else:
        parts.append(_box([0.02, d - 2 * leg, back_h * 0.6], [x_back, 0, h_seat + back_h * 0.55]))
    if rng.random() < 0.4:  # armrests
        z_arm = h_seat + rng.uniform(0.18, 0.25)
        parts += _armrests(
            [w * 0.9, 0.05, 0.025], d / 2 - leg / 2, h_seat, z_arm, w / 2 - leg, 0.012
        )
    return _join(parts)


def folding_chair(rng: Rng) -> trimesh.Trimesh:
    """Folding chair: X-crossed tube legs, thin seat, tube back with a panel."""
    w, d = rng.uniform(0.40, 0.46), rng.uniform(0.40, 0.46)
    h_seat = rng.uniform(0.43, 0.47)
    r = rng.uniform(0.010, 0.014)
    parts = []
    for sy in (-1, 1):
        y = sy * (w / 2)
        parts.append(_rod([-d / 2, y, 0], [d / 2, y, h_seat], r))  # the X
        parts.append(_rod([d / 2, y, 0], [-d / 2 - 0.05, y, h_seat + rng.uniform(0.4, 0.45)], r))
    parts.append(_rod([-d / 2, -w / 2, 0.02], [-d / 2, w / 2, 0.02], r))  # feet bars
    parts.append(_rod([d / 2, -w / 2, 0.02], [d / 2, w / 2, 0.02], r))
    parts.append(_box([d, w - 0.01, 0.02], [0, 0, h_seat]))
    parts.append(_box([0.015, w, 0.16], [-d / 2 - 0.03, 0, h_seat + 0.3]))
    return _join(parts)


def cart(rng: Rng) -> trimesh.Trimesh:
    """Utility cart: two shelves on four posts, four wheels, a push handle."""
    ln, wd = rng.uniform(0.6, 0.9), rng.uniform(0.40, 0.55)
    r_wheel = rng.uniform(0.05, 0.08)
    z0 = 2 * r_wheel + 0.03
    n_shelf = int(rng.integers(1, 3))
    shelf_t = rng.uniform(0.02, 0.04)
    h_top = z0 + rng.uniform(0.45, 0.7) * (n_shelf > 1)
    post = rng.uniform(0.02, 0.03)
    parts = []
    for z in np.linspace(z0, h_top, n_shelf):
        parts.append(_box([ln, wd, shelf_t], [0, 0, z]))
        if rng.random() < 0.7:  # a lip around the shelf
            for sy in (-1, 1):
                parts.append(_box([ln, 0.015, 0.05], [0, sy * (wd / 2 - 0.0075), z + 0.025]))
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (ln / 2 - post), sy * (wd / 2 - post)
            if n_shelf > 1:
                parts.append(_rod([x, y, z0], [x, y, h_top], post / 2))
            parts.append(_wheel([x, y, r_wheel], r_wheel, 0.035, [0, 1, 0]))
            parts.append(_box([0.03, 0.04, z0 - r_wheel], [x, y, (z0 + r_wheel) / 2]))
    h_handle = rng.uniform(0.85, 1.0)
    xh = -ln / 2 + 0.02
    for sy in (-1, 1):
        parts.append(
            _rod([xh, sy * (wd / 2 - 0.03), z0], [xh - 0.05, sy * (wd / 2 - 0.03), h_handle], 0.013)
        )
    parts.append(
        _rod(
            [xh - 0.05, -wd / 2, h_handle], [xh - 0.05, wd / 2, h_handle], rng.uniform(0.013, 0.02)
        )
    )
    return _join(parts)


def bucket(rng: Rng) -> trimesh.Trimesh:
    """Large bucket: a tapered wall of stacked annulus rings, a rim and a bail handle."""
    r_bot, r_top = rng.uniform(0.13, 0.17), rng.uniform(0.17, 0.22)
    h = rng.uniform(0.30, 0.42)
    wall = rng.uniform(0.006, 0.012)
    n_ring = 8
    parts = [
        trimesh.creation.cylinder(
            radius=r_bot,
            height=0.01,
            transform=trimesh.transformations.translation_matrix([0, 0, 0.005]),
        )
    ]
    zs = np.linspace(0, h, n_ring + 1)
    for z0, z1 in zip(zs[:-1], zs[1:], strict=True):
        r = r_bot + (r_top - r_bot) * (z0 + z1) / (2 * h)
        parts.append(
            trimesh.creation.annulus(
                r - wall,
                r,
                height=z1 - z0 + 0.002,
                sections=48,
                transform=trimesh.transformations.translation_matrix([0, 0, (z0 + z1) / 2]),
            )
        )
    parts.append(_ring([0, 0, h], r_top, rng.uniform(0.008, 0.015)))
    if rng.random() < 0.8:  # bail handle: an arc of rods over the top
        arc = np.linspace(0, np.pi, 9)
        hr = r_top + 0.01
        pts = np.stack(
            [np.zeros_like(arc), hr * np.cos(arc), h + 0.02 + rng.uniform(0.12, 0.2) * np.sin(arc)],
            1,
        )
        parts += [_rod(a, b, 0.005) for a, b in zip(pts[:-1], pts[1:], strict=True)]
    else:  # two side grips
        for sy in (-1, 1):
            parts.append(_box([0.1, 0.03, 0.025], [0, sy * (r_top + 0.01), h - 0.04]))
    return _join(parts)


def box(rng: Rng) -> trimesh.Trimesh:
    """Storage box: a closed body with a lid overhang and side handles, or an open crate."""
    ln, wd, ht = rng.uniform(0.4, 0.7), rng.uniform(0.3, 0.5), rng.uniform(0.25, 0.45)
    parts = []
    if rng.random() < 0.5:
        parts.append(_box([ln, wd, ht], [0, 0, ht / 2]))
        lid = rng.uniform(0.02, 0.04)
        parts.append(_box([ln + 0.03, wd + 0.03, lid], [0, 0, ht + lid / 2]))
    else:
        t = rng.uniform(0.012, 0.02)
        parts.append(_box([ln, wd, t], [0, 0, t / 2]))
        for sx in (-1, 1):
            parts.append(_box([t, wd, ht], [sx * (ln / 2 - t / 2), 0, ht / 2]))
        for sy in (-1, 1):
            parts.append(_box([ln, t, ht], [0, sy * (wd / 2 - t / 2), ht / 2]))
    for sx in (-1, 1):  # handles on the short sides
        x = sx * (ln / 2 + 0.025)
        z = ht * rng.uniform(0.7, 0.85)
        parts.append(_rod([x, -0.06, z], [x, 0.06, z], 0.011))
        for sy in (-1, 1):
            parts.append(_rod([sx * ln / 2, sy * 0.06, z], [x, sy * 0.06, z], 0.009))
    return _join(parts)


def suitcase(rng: Rng) -> trimesh.Trimesh:
    """Upright suitcase: body, telescopic handle, a top carry handle, wheels."""
    ln, wd, ht = rng.uniform(0.38, 0.48), rng.uniform(0.22, 0.30), rng.uniform(0.55, 0.75)
    r_w = rng.uniform(0.03, 0.045)
    z0 = 2 * r_w
    parts = [_box([ln, wd, ht], [0, 0, z0 + ht / 2])]
    parts.append(_box([ln + 0.01, wd + 0.01, 0.02], [0, 0, z0 + ht / 2]))  # zipper seam
    ext = rng.uniform(0.2, 0.4)
    xb = -ln / 2 + 0.06
    for sy in (-1, 1):
        parts.append(
            _rod([xb, sy * 0.07 + 0.0, z0 + ht - 0.05], [xb, sy * 0.07, z0 + ht + ext], 0.009)
        )
    parts.append(_box([0.03, 0.2, 0.03], [xb, 0, z0 + ht + ext]))
    zc = z0 + ht + 0.035
    parts.append(_rod([0.06, -0.07, zc], [0.06, 0.07, zc], 0.012))
    for sy in (-1, 1):
        parts.append(_box([0.02, 0.02, 0.04], [0.06, sy * 0.07, z0 + ht + 0.015]))
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(
                _wheel([sx * (ln / 2 - r_w), sy * (wd / 2 - 0.03), r_w], r_w, 0.025, [0, 1, 0])
            )
    return _join(parts)


def table(rng: Rng) -> trimesh.Trimesh:
    """Table: top, four legs (square or round), aprons, sometimes a lower shelf."""
    ln, wd, h, t, leg = _uniforms(
        rng, (0.8, 1.3), (0.6, 0.8), (0.70, 0.76), (0.025, 0.04), (0.04, 0.06)
    )
    parts = [_box([ln, wd, t], [0, 0, h - t / 2])]
    inset = rng.uniform(0.03, 0.08)
    parts += _legs(rng, ln / 2 - inset, wd / 2 - inset, h - t, bool(rng.random() < 0.5), leg)
    a_h = rng.uniform(0.06, 0.1)
    for sy in (-1, 1):
        parts.append(
            _box([ln - 2 * inset, 0.02, a_h], [0, sy * (wd / 2 - inset - leg / 2), h - t - a_h / 2])
        )
    for sx in (-1, 1):
        parts.append(
            _box([0.02, wd - 2 * inset, a_h], [sx * (ln / 2 - inset - leg / 2), 0, h - t - a_h / 2])
        )
    if rng.random() < 0.4:
        parts.append(_box([ln - 2 * inset, wd - 2 * inset, 0.02], [0, 0, rng.uniform(0.15, 0.25)]))
    return _join(parts)


#: category (the builder's own name) -> builder; the counts per category follow the paper's 15 synthetic objects.
BUILDERS: dict[str, Builder] = {
    b.__name__: b for b in (chair, cart, bucket, box, suitcase, table, folding_chair)
}
PAPER_COUNTS: dict[str, int] = {
    "chair": 3,
    "cart": 3,
    "bucket": 2,
    "box": 2,
    "suitcase": 2,
    "table": 2,
    "folding_chair": 1,
}
