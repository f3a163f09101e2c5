"""The object's pixels in views of a textured scene, without masks: a bounded region and the
floor.

A capture walks around one object: every camera looks at it. So, with the camera poses,
the SfM points (``poses.estimate_poses``) and the floor under the object
(``poses.ground_plane``):

1. **The region.** The point nearest every optical axis is where the cameras look; the
   largest sphere about it that every view sees whole bounds what the capture is of. The SfM
   points inside that sphere and clearly above the floor are the object's (the walls and the
   rest of the room lie outside it, the floor's points on the plane); their bounds, grown by
   a margin and clipped to the sphere, are the region across; upward it reaches the sphere's
   top (a thin upper part holds few SfM points). Too few such points: no object.
2. **The floor test.** A pixel whose ray meets the floor (within the floor's SfM extent)
   before anything else shows the floor at that point, so the nearest other views that see
   the point show the same colour there (the floor is matte: its colour does not depend on
   the view); a pixel that shows the object in front of the floor does not, since the views
   around it see the floor point from elsewhere (or another part of the object). A pixel is
   floor when at least ``BACKGROUND_AGREEMENT`` of those views agree within
   ``COLOUR_TOLERANCE``. The walls found among the SfM points (``scene_planes``) are tested
   the same way: a pixel is tested on the first scene plane its ray crosses.
3. **The hull.** Voxels of the region above the floor that (almost) no view sees as floor:
   whatever a view sees of the floor beyond a voxel says the voxel is empty. The views that
   see a wall behind the object (the low rings look over it) cannot carve, the others do.
4. **The masks.** A view's object pixels are those whose ray meets the hull and that do not
   show the floor; the usual masked build follows (``build.build_model``), with the floor as
   the bound below (nothing under it is meshed).

Errors: ``FailedPrecondition`` when no floor is found, when too few SfM points lie in the
region (no object the cameras look at), or when the hull comes back empty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ..core.errors import FailedPrecondition
from .camera import Intrinsics, camera_rays, look_at_point
from .coarse_to_fine import _project
from .poses import ransac_plane

MIN_OBJECT_POINTS = 30  # SfM points in the region below which there is no object to isolate
BACKGROUND_AGREEMENT = 0.3  # share of the compared views that agree on a background pixel
MAX_WALLS = 6  # scene planes besides the floor
WALL_SHARE = 0.1  # of the SfM points off the floor and the object, the fewest a wall holds
COLOUR_TOLERANCE = 16.0  # max channel difference [levels of 255] of agreeing colours
COMPARED_VIEWS = 12  # nearest other views each pixel's floor point is looked up in
HULL_CELLS = 64  # hull grid cells along the region's longest side
# A voxel stays in the hull unless more than this share of the views that see it see floor
# through it: a per-pixel test errs now and then (a colour that happens to match).
CARVE_SHARE = 0.05
CONTACT_VOXELS = 8  # hull layers above the floor whose footprint voids the floor test
REGION_MARGIN = 0.15  # the region's growth beyond its points, as a share of its extent


def seen_sphere(
    poses: list[NDArray[np.float64]], intr: Intrinsics
) -> tuple[NDArray[np.float64], float]:
    """The point nearest every optical axis (3,) and the radius of the largest sphere about
    it that every view (world_from_camera (4, 4), the poses' frame and units) sees whole."""
    centre = look_at_point(poses)
    half_fov = np.arctan(0.5 * min(intr.height / intr.fy, intr.width / intr.fx))
    radius = min(float(np.linalg.norm(p[:3, 3] - centre)) for p in poses) * np.sin(half_fov)
    return centre, float(radius)


def _in_plane_axes(normal: NDArray[np.float64]) -> NDArray[np.float64]:
    """(2, 3) orthonormal axes of the plane with unit ``normal`` (3,)."""
    axes: NDArray[np.float64] = np.linalg.svd(np.eye(3) - np.outer(normal, normal))[0][:, :2].T
    return axes


def _voxel_pixels(intr: Intrinsics, voxel: float, z: NDArray[np.float64], ok: NDArray) -> int:
    """Half the pixels a ``voxel`` [units] spans at the nearest visible depth ``z[ok]``."""
    return int(np.ceil(0.5 * intr.fx * voxel / max(float(z[ok].min(initial=np.inf)), 1e-9)))


@dataclass(frozen=True)
class Isolation:
    """What ``isolate_object`` found. masks : per view (h, w) bool, the object's pixels.
    lower, upper : the region box (3,) [world units] in the frame ``world_from_region``
    (4, 4), which stands on the floor (z up, the floor z = 0). object_points : SfM points in
    the region. background_share : per view, share of the region's pixels found to show the floor."""

    masks: list[NDArray[np.bool_]]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    world_from_region: NDArray[np.float64]
    object_points: int
    background_share: list[float]

    def floor_plane(self, metres_per_unit: float) -> NDArray[np.float64]:
        """(4,) the floor (a, b, c, d) in the built mesh's frame [m]: a x + b y + c z + d = 0,
        (a, b, c) the unit normal up, towards the object (the region's z)."""
        normal = self.world_from_region[:3, 2]
        on_floor = self.world_from_region[:3, 3] * metres_per_unit
        return np.append(normal, -float(normal @ on_floor))

    def summary(self, metres_per_unit: float) -> dict[str, object]:
        """JSON-able record for the build artifact (lengths in metres)."""
        corner = self.world_from_region[:3, :3] @ self.lower + self.world_from_region[:3, 3]
        return {
            "method": "region: SfM points the cameras look at, floor plane removed",
            "object_points": self.object_points,
            "region_size": ((self.upper - self.lower) * metres_per_unit).tolist(),
            "region_corner": (corner * metres_per_unit).tolist(),
            "region_axes": self.world_from_region[:3, :3].T.tolist(),
            # a x + b y + c z + d = 0 in the mesh's frame [m], (a, b, c) up: where the object
            # stands (a grasp planner can refuse fingers below it).
            "floor_plane": self.floor_plane(metres_per_unit).tolist(),
            "mask_share_mean": float(np.mean([m.mean() for m in self.masks])),
            "background_share_mean": float(np.mean(self.background_share)),
        }


def object_region(
    points: NDArray[np.float64],
    poses: list[NDArray[np.float64]],
    intr: Intrinsics,
    ground: tuple[NDArray[np.float64], float],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]:
    """The region of the object the cameras look at (step 1 of the module docstring): its
    box (lower, upper (3,)) in a frame standing on the floor, that frame's world_from_region
    (4, 4: z up the floor's normal, x along a side of the points' smallest footprint
    rectangle, origin on the floor below the look-at point) and how many of the (m, 3) SfM points are
    the object's. A box upright on the floor fits the object far tighter than one aligned
    with SfM's arbitrary axes."""
    centre, radius = seen_sphere(poses, intr)
    normal, offset = ground
    if not centre @ normal + offset > 0:
        raise FailedPrecondition(
            "cannot isolate the object: the point the cameras look at is below the floor "
            "found in the SfM points (give masks)"
        )
    height = points @ normal + offset
    near = np.linalg.norm(points - centre, axis=1) < radius
    mine = points[near & (height > 0.03 * radius)]
    if len(mine) >= 8:
        # Lone points (mismatches) would stretch the bounds: keep those with neighbours.
        from scipy.spatial import cKDTree

        gap = cKDTree(mine).query(mine, k=5)[0][:, -1]
        mine = mine[gap <= 3.0 * float(np.median(gap))]
    if len(mine) < MIN_OBJECT_POINTS:
        raise FailedPrecondition(
            f"cannot isolate the object: {len(mine)} of {len(points)} SfM points lie within "
            f"{radius:.3g} units of the point the cameras look at and above the floor (need "
            f"{MIN_OBJECT_POINTS}): no textured object in the middle of the views (give masks)"
        )
    # x: the heading of the smallest footprint rectangle of the points (1 deg steps).
    e1 = _in_plane_axes(normal)[0]
    e2 = np.cross(normal, e1)
    flat = np.column_stack([mine @ e1, mine @ e2])
    turns = np.radians(np.arange(90.0))
    area = [
        np.prod(np.ptp(flat @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]), axis=0))
        for a in turns
    ]
    a = turns[int(np.argmin(area))]
    x = np.cos(a) * e1 + np.sin(a) * e2
    world_from_region = np.eye(4)
    world_from_region[:3, 0], world_from_region[:3, 1] = x, np.cross(normal, x)
    world_from_region[:3, 2] = normal
    world_from_region[:3, 3] = centre - (centre @ normal + offset) * normal
    local = (mine - world_from_region[:3, 3]) @ world_from_region[:3, :3]
    lo, hi = local.min(axis=0), local.max(axis=0)
    grow = REGION_MARGIN * float((hi - lo).max())
    lo, hi = lo - grow, hi + grow
    # Down to the floor (the object's lowest points stand on it), and no further.
    lo[2] = -0.02 * float((hi - lo).max())
    # ... and no further out than the sphere every view sees.
    local_centre = np.array([0.0, 0.0, centre @ normal + offset])
    lo = np.maximum(lo, local_centre - radius)
    hi = np.minimum(hi, local_centre + radius)
    # Up to the top of that sphere, whatever the points say: a thin upper part (a chair's
    # back) holds few SfM points, and the neighbour filter drops them (chair_1 lost its back
    # above 0.61 m of 0.88). The space above the object is carved later all the same: the
    # upper rings see the floor through it.
    hi[2] = local_centre[2] + radius
    return lo, hi, world_from_region, len(mine)


def _rays_meet_box(
    o: NDArray[np.float64], d: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray
) -> NDArray[np.bool_]:
    inv = 1.0 / np.where(np.abs(d) < 1e-12, 1e-12, d)
    t0, t1 = (lower - o) * inv, (upper - o) * inv
    return np.minimum(t0, t1).max(axis=1).clip(min=0.0) < np.maximum(t0, t1).min(axis=1)


@dataclass(frozen=True)
class Plane:
    """A plane of the scene behind the object (floor, wall), in the region's frame: unit
    normal (3,) towards the cameras, ``offset`` (height above it = ``x @ normal + offset``),
    and where its SfM points lie on it: in-plane axes (2, 3) and the 2nd-98th percentile
    rectangle (lo (2,), hi (2,)) of their coordinates along them (beyond it the plane may not
    be there: a room's floor ends at its walls)."""

    normal: NDArray[np.float64]
    offset: float
    axes: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]


def _plane(normal: NDArray[np.float64], offset: float, on: NDArray[np.float64]) -> Plane:
    """The ``Plane`` of (normal, offset) spanned by its (m, 3) inlier points ``on``."""
    axes = _in_plane_axes(normal)
    coords = on @ axes.T
    return Plane(normal, offset, axes, *np.percentile(coords, [2.0, 98.0], axis=0))


def _wall_like(
    n: NDArray[np.float64], a: NDArray[np.float64], cameras: NDArray[np.float64], tol: float
) -> bool:
    """Whether the plane through ``a`` with unit normal ``n`` may be a wall: within 30 deg of
    vertical (walls stand on the floor; a level plane through rows of their features, a
    texture's grid, would hide the floor) and with every camera (n, 3) on one side (a plane
    between the cameras is no wall behind the object)."""
    if abs(n[2]) > np.sin(np.radians(30.0)):
        return False
    side = (cameras - a) @ n
    return bool(np.all(side > tol) or np.all(side < -tol))


def scene_planes(
    points: NDArray[np.float64],
    cameras: NDArray[np.float64],
    centre: NDArray[np.float64],
    radius: float,
    seed: int = 0,
) -> list[Plane]:
    """The floor (z = 0 of the region's frame) and up to ``MAX_WALLS`` more planes of the
    (m, 3) SfM points outside the sphere (``centre``, ``radius``) about the object, found in
    turn by seeded RANSAC: walls, within 30 deg of vertical, each with at least
    ``WALL_SHARE`` of those points within 3 % of the points' spread, spread over an area
    rather than a line, every camera (n, 3) on one side of it."""
    rng = np.random.default_rng(seed)
    tol = 0.01 * float(np.median(np.linalg.norm(points - np.median(points, axis=0), axis=1)))
    planes = [_plane(np.array([0.0, 0.0, 1.0]), 0.0, points[np.abs(points[:, 2]) < tol])]
    on_floor = np.abs(points[:, 2]) < 3.0 * tol
    rest = points[~on_floor & (np.linalg.norm(points - centre, axis=1) > radius)]
    fewest = max(30, WALL_SHARE * len(rest))
    # Walls stand further from the cameras than the floor below the object: their points
    # scatter more (measured in the textured room: 3x the floor's tolerance holds 2.5x the
    # points of one wall).
    tol *= 3.0
    for _ in range(MAX_WALLS):
        if len(rest) < fewest:
            break
        best = ransac_plane(rest, tol, rng, 300, lambda n, a: _wall_like(n, a, cameras, tol))
        if best is None or best.sum() < fewest:
            break
        on = rest[best]
        n = np.linalg.svd(on - on.mean(axis=0))[2][2]
        n = n if (cameras[0] - on.mean(axis=0)) @ n > 0 else -n
        coords = on @ _in_plane_axes(n).T
        extent = np.linalg.svd(coords - coords.mean(axis=0), compute_uv=False)
        if extent[1] < 0.2 * extent[0]:
            break  # the points lie along a line, not over a wall
        planes.append(_plane(n, float(-(n @ on.mean(axis=0))), on))
        rest = rest[~best]
    return planes


def background_pixels(
    images: list[NDArray[np.uint8]],
    poses: list[NDArray[np.float64]],
    intr: Intrinsics,
    planes: list[Plane],
    candidates: list[NDArray[np.bool_]],
) -> tuple[list[NDArray[np.bool_]], list[NDArray[np.float64]]]:
    """Per view (h, w) True where the pixel shows a scene plane (step 2 of the module
    docstring), tested among the ``candidates`` (h, w) only: the first plane the pixel's ray
    crosses (in a room seen from inside it, the one it shows unless the object is in the
    way), where that plane's points are. Also per view (h, w, 2) the x, y where the ray
    meets the floor (``planes[0]``, z = 0) when that is the plane tested, else nan."""
    cams = np.array([p[:3, 3] for p in poses])
    out, on_floor = [], []
    for i, (im, pose) in enumerate(zip(images, poses, strict=True)):
        flat = np.flatnonzero(candidates[i].ravel())
        o, d = camera_rays(intr, pose, flat)
        first = np.full(len(flat), np.inf)
        x = np.zeros((len(flat), 3))
        test = np.zeros(len(flat), dtype=bool)
        floor_first = np.zeros(len(flat), dtype=bool)
        for k, pl in enumerate(planes):
            nd = d @ pl.normal
            toward = nd < -1e-9  # the normal faces the cameras: a ray meets the plane head on
            t = np.where(toward, -(o @ pl.normal + pl.offset) / np.where(toward, nd, -1.0), np.inf)
            nearer = toward & (t < first)
            hit = o + np.where(nearer, t, 0.0)[:, None] * d
            coords = hit @ pl.axes.T
            within = np.all((coords >= pl.lo) & (coords <= pl.hi), axis=1)
            first = np.where(nearer, t, first)
            x = np.where(nearer[:, None], hit, x)
            test = np.where(nearer, within, test)
            floor_first = np.where(nearer, k == 0, floor_first)
        colour = im.reshape(-1, 3)[flat].astype(np.int16)
        agree = np.zeros(len(flat))
        seen = np.zeros(len(flat))
        order = np.argsort(np.linalg.norm(cams - cams[i], axis=1))
        for j in [k for k in order if k != i][:COMPARED_VIEWS]:
            u, v, ok, _ = _project(x, poses[j], intr)
            ok &= test & (u >= 1) & (u < intr.width - 1) & (v >= 1) & (v < intr.height - 1)
            ui = np.where(ok, u, 1).astype(np.int64)
            vi = np.where(ok, v, 1).astype(np.int64)
            other = images[j].astype(np.int16)
            # The best of the 3 x 3 pixels around the point: the poses and the planes are
            # only good to about a pixel.
            best = np.full(len(flat), 1 << 14, dtype=np.int16)
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    diff = np.abs(other[vi + dy, ui + dx] - colour).max(axis=1)
                    best = np.minimum(best, diff)
            agree += ok & (best < COLOUR_TOLERANCE)
            seen += ok
        is_bg = np.zeros(intr.height * intr.width, dtype=bool)
        is_bg[flat] = (seen > 0) & (agree >= BACKGROUND_AGREEMENT * np.maximum(seen, 1))
        out.append(is_bg.reshape(intr.height, intr.width))
        xy = np.full((intr.height * intr.width, 2), np.nan)
        xy[flat[floor_first & test]] = x[floor_first & test, :2]
        on_floor.append(xy.reshape(intr.height, intr.width, 2))
    return out, on_floor


def _carve(
    grid: NDArray[np.float64],
    shape: tuple[int, ...],
    poses: list[NDArray[np.float64]],
    intr: Intrinsics,
    background: list[NDArray[np.bool_]],
    voxel: float,
) -> NDArray[np.bool_]:
    """The hull (``shape`` bool) on the (n, 3) region-frame ``grid`` vertices: above the
    floor and seen as background by at most ``CARVE_SHARE`` of the views that see it; parts
    under a tenth of the largest dropped (what no view carved far from the object, a corner
    only low views see against a wall, is a floater)."""
    carved = np.zeros(len(grid))
    seen = np.zeros(len(grid))
    for pose, bg in zip(poses, background, strict=True):
        u, v, ok, z = _project(grid, pose, intr)
        # A vertex carves only where the background covers its whole voxel's footprint: a
        # thin leg a voxel wide is missed by most vertex centres' pixels.
        grow = _voxel_pixels(intr, voxel, z, ok)
        if grow > 0:
            bg = ndimage.binary_erosion(bg, iterations=grow, border_value=1)
        carved += ok & bg[np.where(ok, v, 0).astype(np.int64), np.where(ok, u, 0).astype(np.int64)]
        seen += ok
    solid = ((carved <= CARVE_SHARE * seen) & (grid[:, 2] > 0.5 * voxel)).reshape(shape)
    labels, n_parts = ndimage.label(solid)
    if n_parts > 1:
        size = np.bincount(labels.ravel())[1:]
        solid = np.isin(labels, 1 + np.flatnonzero(size >= 0.1 * size.max()))
    return solid


def _under(
    base: NDArray[np.bool_], xy: NDArray[np.float64], lower: NDArray[np.float64], voxel: float
) -> NDArray[np.bool_]:
    """(h, w) True where a view's floor point ``xy`` (h, w, 2; nan: none) lies under the
    ``base`` (nx, ny) cells of the hull's lowest layers (region frame from ``lower``)."""
    ok = np.isfinite(xy).all(axis=2)
    ij = np.floor((np.where(ok[..., None], xy, lower[:2]) - lower[:2]) / voxel + 0.5).astype(int)
    inside = ok & (ij[..., 0] >= 0) & (ij[..., 0] < base.shape[0])
    inside &= (ij[..., 1] >= 0) & (ij[..., 1] < base.shape[1])
    out = np.zeros(ok.shape, dtype=bool)
    out[inside] = base[ij[..., 0][inside], ij[..., 1][inside]]
    return out


def isolate_object(
    images: list[NDArray[np.uint8]],
    poses: list[NDArray[np.float64]],
    intr: Intrinsics,
    points: NDArray[np.float64],
    ground: tuple[NDArray[np.float64], float] | None,
    seed: int = 0,
) -> Isolation:
    """The object's pixels in (h, w, 3) uint8 views of a textured scene taken from
    world_from_camera (4, 4) ``poses``, from the (m, 3) SfM points and the floor (module
    docstring), all in the poses' frame and units. Raises FailedPrecondition (saying why)
    when there is no floor or no object to isolate."""
    if ground is None:
        raise FailedPrecondition(
            f"cannot isolate the object: no floor plane among the {len(points)} SfM points "
            "(the object must stand on a textured floor; or give masks)"
        )
    lower, upper, world_from_region, n_obj = object_region(points, poses, intr, ground)
    # Everything below in the region's frame: the floor is z = 0, the box axis-aligned.
    region_from_world = np.linalg.inv(world_from_region)
    poses = [region_from_world @ p for p in poses]
    points = (points - world_from_region[:3, 3]) @ world_from_region[:3, :3]
    centre, radius = seen_sphere(poses, intr)
    planes = scene_planes(points, np.array([p[:3, 3] for p in poses]), centre, radius, seed)
    inside = []
    for pose in poses:
        o, d = camera_rays(intr, pose)
        inside.append(_rays_meet_box(o, d, lower, upper).reshape(intr.height, intr.width))
    background, floor_xy = background_pixels(images, poses, intr, planes, inside)

    voxel = float((upper - lower).max()) / HULL_CELLS
    shape = tuple(int(k) for k in np.maximum(1, np.ceil((upper - lower) / voxel)) + 1)
    axes = [lower[k] + voxel * np.arange(shape[k]) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # A pixel low on the object agrees with the floor point its ray meets behind it when
    # that point lies under the object: no view sees it, they all show the object's own
    # colour near there. So the floor test is void where the first hull stands within
    # ``CONTACT_VOXELS`` of the floor, and the hull is carved again without those pixels.
    first = [ndimage.binary_opening(b) for b in background]
    solid = _carve(grid, shape, poses, intr, first, voxel)
    base = solid[:, :, axes[2] <= CONTACT_VOXELS * voxel].any(axis=2)
    background = [
        ndimage.binary_opening(bg & ~_under(base, xy, lower, voxel))
        for bg, xy in zip(background, floor_xy, strict=True)
    ]
    solid = _carve(grid, shape, poses, intr, background, voxel)
    hull = grid[solid.ravel()]
    if len(hull) == 0:
        raise FailedPrecondition(
            "cannot isolate the object: every view sees the floor or walls through the whole "
            f"region ({n_obj} SfM points there, but nothing solid above the floor; give masks)"
        )
    masks, background_share = [], []
    for pose, bg, ins in zip(poses, background, inside, strict=True):
        u, v, ok, z = _project(hull, pose, intr)
        hit = np.zeros((intr.height, intr.width), dtype=bool)
        hit[v[ok].astype(np.int64), u[ok].astype(np.int64)] = True
        # Each voxel covers about fx * voxel / z pixels: grow the splatted centres by that.
        grow = _voxel_pixels(intr, voxel, z, ok)
        if grow > 0:
            hit = ndimage.binary_dilation(hit, iterations=grow)
        masks.append(hit & ~bg & ins)
        background_share.append(float(bg[ins].mean()) if ins.any() else 0.0)
    empty = [i for i, m in enumerate(masks) if not m.any()]
    if empty:
        raise FailedPrecondition(
            f"cannot isolate the object: it shows in no pixel of view(s) {empty[:5]} (give masks)"
        )
    return Isolation(masks, lower, upper, world_from_region, n_obj, background_share)
