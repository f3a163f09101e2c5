"""Procedural large objects made of thin parts (1-3 cm slats, rungs, tubes, sheets).

The decomposition's hard cases: at the default 100^3 grid a 1.5 cm slat of a 0.9 m chair
is 1.7 voxels thick. Like :mod:`.objects`, every builder takes a ``numpy.random.Generator``
and returns a polygon soup of watertight parts that overlap where they touch, with the parts
kept in ``metadata["solids"]`` (the true occupancy). Frame: metres, z up, floor at z = 0.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .objects import Builder, Rng, _armrests, _box, _join, _ring, _rod, _uniforms, _wheel


def slat_chair(rng: Rng) -> trimesh.Trimesh:
    """Chair of thin stock: 2.5 cm legs, a slatted seat and back (1.2-1.8 cm), rungs, armrests."""
    w, d = rng.uniform(0.42, 0.5), rng.uniform(0.40, 0.46)
    h_seat = rng.uniform(0.42, 0.46)
    leg = rng.uniform(0.022, 0.028)
    slat_t = rng.uniform(0.012, 0.018)
    parts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            top = h_seat + (0.45 if sx < 0 else 0.0)  # rear legs run up into the back
            parts.append(
                _box([leg, leg, top], [sx * (d / 2 - leg / 2), sy * (w / 2 - leg / 2), top / 2])
            )
    n_seat = int(rng.integers(4, 7))
    for x in np.linspace(-d / 2 + 0.04, d / 2 - 0.04, n_seat):  # seat slats across the frame
        parts.append(_box([0.05, w, slat_t], [x, 0, h_seat - slat_t / 2]))
    for sx in (-1, 1):  # seat rails under the slats
        parts.append(_box([leg, w, 0.05], [sx * (d / 2 - leg / 2), 0, h_seat - slat_t - 0.025]))
    r_rung = rng.uniform(0.006, 0.009)
    for sy in (-1, 1):
        y = sy * (w / 2 - leg / 2)
        parts.append(_rod([-d / 2 + leg, y, 0.15], [d / 2 - leg, y, 0.15], r_rung))
    n_back = int(rng.integers(3, 6))
    x_back = -d / 2 + leg / 2
    for y in np.linspace(-w / 2 + 0.06, w / 2 - 0.06, n_back):  # vertical back slats
        parts.append(_box([slat_t, 0.04, 0.35], [x_back, y, h_seat + 0.22]))
    parts.append(_box([leg, w, 0.05], [x_back, 0, h_seat + 0.42]))
    if rng.random() < 0.7:  # armrests 1.5 cm thick on thin posts
        z_arm = h_seat + rng.uniform(0.2, 0.24)
        parts += _armrests(
            [d * 0.85, 0.045, 0.015], w / 2 - leg / 2, h_seat, z_arm, d / 2 - leg, 0.01
        )
    return _join(parts)


def stool(rng: Rng) -> trimesh.Trimesh:
    """Bar stool: a round seat, three or four splayed 1.2 cm legs, a ring footrest."""
    h = rng.uniform(0.6, 0.75)
    r_seat = rng.uniform(0.16, 0.2)
    n_legs = int(rng.integers(3, 5))
    r_leg = rng.uniform(0.010, 0.014)
    parts = [
        trimesh.creation.cylinder(
            radius=r_seat,
            height=0.03,
            sections=48,
            transform=trimesh.transformations.translation_matrix([0, 0, h - 0.015]),
        )
    ]
    spread = r_seat + rng.uniform(0.05, 0.1)
    for k in range(n_legs):
        a = 2 * np.pi * k / n_legs
        top = np.array([0.7 * r_seat * np.cos(a), 0.7 * r_seat * np.sin(a), h - 0.03])
        foot = np.array([spread * np.cos(a), spread * np.sin(a), 0.0])
        parts.append(_rod(foot, top, r_leg))
    z_ring = rng.uniform(0.22, 0.3)
    frac = z_ring / h
    parts.append(_ring([0, 0, z_ring], spread + frac * (0.7 * r_seat - spread), 0.008))
    return _join(parts)


def ladder(rng: Rng) -> trimesh.Trimesh:
    """Ladder leaning frame: two 2 x 5 cm rails, 1.2-1.6 cm round rungs every 28 cm."""
    height = rng.uniform(1.4, 1.9)
    width = rng.uniform(0.36, 0.45)
    rail_t = rng.uniform(0.018, 0.025)
    r_rung = rng.uniform(0.006, 0.008)
    parts = []
    for sy in (-1, 1):
        parts.append(_box([0.05, rail_t, height], [0, sy * width / 2, height / 2]))
    for z in np.arange(0.25, height - 0.1, 0.28):
        parts.append(_rod([0, -width / 2, z], [0, width / 2, z], r_rung))
    return _join(parts)


def tube_rack(rng: Rng) -> trimesh.Trimesh:
    """Rack of 1.2-1.8 cm tubes: a box frame with two wire shelves of 1 cm boards, castors."""
    ln, wd, ht, r = _uniforms(rng, (0.7, 1.0), (0.35, 0.5), (0.9, 1.4), (0.006, 0.009))
    z0 = 0.1
    parts = []
    corners = [(sx * ln / 2, sy * wd / 2) for sx in (-1, 1) for sy in (-1, 1)]
    for x, y in corners:
        parts.append(_rod([x, y, z0], [x, y, z0 + ht], r))
        parts.append(_wheel([x, y, 0.04], 0.04, 0.02, [0, 1, 0]))
        parts.append(_box([0.02, 0.03, z0 - 0.04], [x, y, (z0 + 0.04) / 2 + 0.01]))
    for z in (z0, z0 + ht):
        for sy in (-1, 1):
            parts.append(_rod([-ln / 2, sy * wd / 2, z], [ln / 2, sy * wd / 2, z], r))
        for sx in (-1, 1):
            parts.append(_rod([sx * ln / 2, -wd / 2, z], [sx * ln / 2, wd / 2, z], r))
    for z in (z0 + 0.02, z0 + ht * rng.uniform(0.45, 0.6)):
        parts.append(_box([ln - 0.02, wd - 0.02, 0.01], [0, 0, z]))
    return _join(parts)


def apron_table(rng: Rng) -> trimesh.Trimesh:
    """Table with a 2 cm top, slender legs and 1.5 cm aprons."""
    ln, wd, h, t, leg = _uniforms(
        rng, (0.9, 1.4), (0.6, 0.8), (0.72, 0.76), (0.018, 0.022), (0.03, 0.04)
    )
    parts = [_box([ln, wd, t], [0, 0, h - t / 2])]
    inset = 0.04
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(
                _box([leg, leg, h - t], [sx * (ln / 2 - inset), sy * (wd / 2 - inset), (h - t) / 2])
            )
    a_t, a_h = rng.uniform(0.013, 0.017), rng.uniform(0.07, 0.1)
    for sy in (-1, 1):
        parts.append(_box([ln - 2 * inset, a_t, a_h], [0, sy * (wd / 2 - inset), h - t - a_h / 2]))
    for sx in (-1, 1):
        parts.append(_box([a_t, wd - 2 * inset, a_h], [sx * (ln / 2 - inset), 0, h - t - a_h / 2]))
    return _join(parts)


def bookshelf(rng: Rng) -> trimesh.Trimesh:
    """Bookshelf: 1.5 cm sides and shelves, a 3 mm back panel (a near-zero-thickness sheet)."""
    wd, dp, ht = rng.uniform(0.6, 0.9), rng.uniform(0.25, 0.35), rng.uniform(1.0, 1.6)
    t = rng.uniform(0.014, 0.018)
    parts = []
    for sx in (-1, 1):
        parts.append(_box([t, dp, ht], [sx * (wd / 2 - t / 2), 0, ht / 2]))
    n = int(rng.integers(3, 6))
    for z in np.linspace(t / 2 + 0.05, ht - t / 2, n):
        parts.append(_box([wd - 2 * t, dp, t], [0, 0, z]))
    parts.append(_box([wd, 0.003, ht], [0, -dp / 2 - 0.0015, ht / 2]))
    return _join(parts)


def sign_board(rng: Rng) -> trimesh.Trimesh:
    """A-frame sign: two 4 mm boards leaning together, hinged at the top by a rod."""
    wd, ht = rng.uniform(0.5, 0.7), rng.uniform(0.8, 1.1)
    lean = rng.uniform(0.2, 0.3)
    t = 0.004
    parts = []
    for s in (-1, 1):
        board = _box([t, wd, ht], [0, 0, 0])
        rot = trimesh.transformations.rotation_matrix(s * lean, [0, 1, 0])
        board.apply_transform(rot)
        board.apply_translation([s * np.sin(lean) * ht / 2, 0, np.cos(lean) * ht / 2])
        parts.append(board)
    parts.append(_rod([0, -wd / 2, np.cos(lean) * ht], [0, wd / 2, np.cos(lean) * ht], 0.008))
    return _join(parts)


def hand_truck(rng: Rng) -> trimesh.Trimesh:
    """Hand truck (dolly): two 1.5 cm tube uprights with cross bars, a 6 mm nose plate, wheels."""
    ht, wd, r = _uniforms(rng, (1.1, 1.3), (0.38, 0.45), (0.0075, 0.01))
    parts = []
    for sy in (-1, 1):
        parts.append(_rod([0, sy * wd / 2, 0.02], [-0.12, sy * wd / 2, ht], r))
    for f in (0.3, 0.6, 0.9):
        x, z = -0.12 * f, 0.02 + f * (ht - 0.02)
        parts.append(_rod([x, -wd / 2, z], [x, wd / 2, z], r * 0.8))
    parts.append(_box([0.22, wd + 0.02, 0.006], [0.11, 0, 0.003]))
    for sy in (-1, 1):
        parts.append(_wheel([-0.08, sy * (wd / 2 + 0.04), 0.12], 0.12, 0.06, [0, 1, 0]))
    parts.append(_rod([-0.08, -wd / 2 - 0.02, 0.12], [-0.08, wd / 2 + 0.02, 0.12], 0.009))
    return _join(parts)


def slat_crate(rng: Rng) -> trimesh.Trimesh:
    """Open crate of 1.2-1.6 cm slats with gaps between them, on corner posts."""
    ln, wd, ht, t = _uniforms(rng, (0.5, 0.7), (0.35, 0.45), (0.3, 0.4), (0.012, 0.016))
    post = 0.035
    parts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(
                _box([post, post, ht], [sx * (ln / 2 - post / 2), sy * (wd / 2 - post / 2), ht / 2])
            )
    n = int(rng.integers(3, 5))
    for z in np.linspace(0.04, ht - 0.04, n):
        for sy in (-1, 1):
            parts.append(_box([ln, t, 0.06], [0, sy * (wd / 2 - t / 2), z]))
        for sx in (-1, 1):
            parts.append(_box([t, wd, 0.06], [sx * (ln / 2 - t / 2), 0, z]))
    for x in np.linspace(-ln / 2 + 0.06, ln / 2 - 0.06, 5):
        parts.append(_box([0.07, wd, t], [x, 0, t / 2]))
    return _join(parts)


def clothes_rack(rng: Rng) -> trimesh.Trimesh:
    """Garment rack: two 1.2 cm tube uprights on H feet and a hanging rail."""
    wd, ht, r = _uniforms(rng, (0.8, 1.2), (1.3, 1.6), (0.006, 0.009))
    parts = []
    for sx in (-1, 1):
        x = sx * wd / 2
        parts.append(_rod([x, 0, 0.03], [x, 0, ht], r))
        parts.append(_rod([x, -0.22, 0.015], [x, 0.22, 0.015], 0.015))
    parts.append(_rod([-wd / 2 - 0.03, 0, ht], [wd / 2 + 0.03, 0, ht], r))
    parts.append(_rod([-wd / 2, 0, 0.2], [wd / 2, 0, 0.2], r))
    return _join(parts)


def _bent_board(radius: float, thick: float, angle: float, height: float) -> trimesh.Trimesh:
    """A board bent round the z axis (plywood, a chair's curved back): the ring sector of
    mid-radius ``radius``, thickness ``thick`` [m] over ``angle`` [rad] about +x, z from 0 to
    ``height``. Watertight, outward wound, 64 facets along the arc."""
    n = 65
    a = np.linspace(-angle / 2, angle / 2, n)
    strips = [
        np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, z)])
        for r in (radius + thick / 2, radius - thick / 2)
        for z in (0.0, height)
    ]
    ob, ot, ib, it = (np.arange(n) + k * n for k in range(4))
    i, j = np.arange(n - 1), np.arange(1, n)
    quads = [
        (ob[i], ob[j], ot[j], ot[i]),  # outer face
        (ib[j], ib[i], it[i], it[j]),  # inner face
        (ot[i], ot[j], it[j], it[i]),  # top edge
        (ib[i], ib[j], ob[j], ob[i]),  # bottom edge
    ]
    faces = [np.column_stack([q[0], q[1], q[2]]) for q in quads]
    faces += [np.column_stack([q[0], q[2], q[3]]) for q in quads]
    ends = np.array([[ob[0], ot[0], it[0]], [ob[0], it[0], ib[0]]])
    ends = np.vstack([ends, [[ob[-1], ib[-1], it[-1]], [ob[-1], it[-1], ot[-1]]]])
    board = trimesh.Trimesh(np.vstack(strips), np.vstack(faces + [ends]), process=True)
    trimesh.repair.fix_normals(board)
    return board


def bentwood_chair(rng: Rng) -> trimesh.Trimesh:
    """Chair with a bent plywood back (1.2-1.6 cm, bent on a 0.3-0.45 m radius): a thin
    *curved* sheet, as real chairs have and flat tiles fit worst; a 1.5 cm seat board and
    four splayed 1.2-1.6 cm round legs with a stretcher."""
    w, d, h_seat = _uniforms(rng, (0.40, 0.48), (0.38, 0.44), (0.42, 0.47))
    r_bend, t_back, h_back = _uniforms(rng, (0.30, 0.45), (0.012, 0.016), (0.18, 0.28))
    r_leg, t_seat = _uniforms(rng, (0.006, 0.008), (0.013, 0.017))
    parts = [_box([d, w, t_seat], [0, 0, h_seat - t_seat / 2])]
    z_top, z_str = h_seat - t_seat, 0.18
    for sx in (-1, 1):
        at_str = []
        for sy in (-1, 1):  # splayed legs: 1 cm out at the floor
            top = np.array([sx * (d / 2 - 0.04), sy * (w / 2 - 0.04), z_top])
            foot = np.array([sx * (d / 2 + 0.01), sy * (w / 2 + 0.01), 0.0])
            parts.append(_rod(top, foot, r_leg))
            at_str.append(foot + (z_str / z_top) * (top - foot))
        parts.append(_rod(at_str[0], at_str[1], 0.6 * r_leg))  # a stretcher across the width
    # The back wraps the sitter: the bend's centre in front of the back, the chord ~ the width.
    angle = 2.0 * np.arcsin(min(0.95, (w - 0.02) / (2.0 * r_bend)))
    back = _bent_board(r_bend, t_back, angle, h_back)
    back.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [0, 0, 1]))
    x_back = -d / 2 + 0.01
    back.apply_translation([x_back + r_bend, 0.0, h_seat + 0.12])
    parts.append(back)
    for sy in (-1, 1):  # two posts from the seat's rear to the back
        y = sy * (w / 2 - 0.06)
        x = x_back + r_bend - np.sqrt(r_bend**2 - y**2)
        parts.append(_rod([x, y, h_seat], [x, y, h_seat + 0.12 + 0.5 * h_back], 0.9 * r_leg))
    return _join(parts)


def pail(rng: Rng) -> trimesh.Trimesh:
    """Pail with a smooth tapered wall 6-10 mm thick (one surface of revolution, unlike the
    evaluation's bucket of stacked rings), an 8 mm bottom, a rolled rim and a bail handle."""
    r_bot, r_top, h, wall = _uniforms(rng, (0.12, 0.16), (0.16, 0.21), (0.28, 0.40), (0.006, 0.010))
    profile = np.array(
        [
            [0.0, 0.0],
            [r_bot, 0.0],
            [r_top, h],
            [r_top - wall, h],
            [r_bot - wall, 0.008],
            [0.0, 0.008],
        ]
    )
    parts = [trimesh.creation.revolve(profile, sections=96)]
    parts.append(_ring([0, 0, h], r_top - wall / 2, rng.uniform(0.006, 0.01)))
    arc = np.linspace(0, np.pi, 9)
    hr = r_top + 0.012
    lift = rng.uniform(0.1, 0.18)
    pts = np.stack([np.zeros_like(arc), hr * np.cos(arc), h + 0.02 + lift * np.sin(arc)], 1)
    parts += [_rod(a, b, 0.005) for a, b in zip(pts[:-1], pts[1:], strict=True)]
    return _join(parts)


#: Thin-part categories, by the builder's own name (kept apart from ``objects.BUILDERS``:
#: that dict's order seeds the evaluation's objects, which must not change).
THIN_BUILDERS: dict[str, Builder] = {
    b.__name__: b
    for b in (
        slat_chair,
        stool,
        ladder,
        tube_rack,
        apron_table,
        bookshelf,
        sign_board,
        hand_truck,
        slat_crate,
        clothes_rack,
        bentwood_chair,
        pail,
    )
}
