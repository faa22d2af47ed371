"""A lazily filled signed-distance grid: fast approximate distances for the tree builder.

Grid nodes are computed exactly (:mod:`mesh_query`) the first time a query needs them and kept;
a query interpolates its cell's eight nodes trilinearly. Points outside the grid get the exact
signed distance. The builder evaluates millions of points on candidate spheres, almost all
near the surface, so only a thin shell of nodes is ever computed. The final fit evaluation
(:mod:`fit_error`) uses exact distances, never this grid.
"""

from typing import NamedTuple

from dftc_ros.core.spheretree.mesh_query import closest_on_triangle, closest_point_query, \
    MeshQuery, winding_number
from numba import njit
import numpy as np


class DistanceGrid(NamedTuple):
    """Lazy signed-distance grids: a fine one near the surface inside a coarse one.

    frame: (9,) float64 -- fine origin x, y, z and spacing h, then the coarse origin and
        spacing, then the *far* distance beyond which the coarse grid answers (metres).
    dims: (6,) int64 -- nodes along x, y, z of the fine grid, then of the coarse grid.
    fine, coarse: flat float64 node values, metres -- signed distance, NaN until computed.
    fine_tri, coarse_tri: flat int32, the closest triangle (mesh-query tree order) of each
        computed node, -1 until computed (it bounds the neighbours' searches).
    """

    frame: np.ndarray
    dims: np.ndarray
    fine: np.ndarray
    coarse: np.ndarray
    fine_tri: np.ndarray
    coarse_tri: np.ndarray


def make_distance_grid(vertices: np.ndarray, cells: int = 128, padding: float = 0.15,
                       coarse_cells: int = 32, coarse_padding: float = 1.0,
                       far_cells: float = 2.0) -> DistanceGrid:
    """Make empty fine and coarse grids around a surface.

    The fine grid spans the bounding box grown by ``padding`` x the largest extent, the coarse
    grid (``coarse_cells`` cells along the largest extent) the box grown by
    ``coarse_padding``.

    vertices: (N, 3) float, metres. cells: fine cells along the largest extent (8..512).
    Points farther than ``far_cells`` coarse cells from the surface take the coarse grid's
    value (the distance is smooth there and only big upper-level spheres reach so far; deep
    inside only the sign matters), so fine nodes are computed in a shell around the surface
    only; beyond the coarse grid distances are exact.
    """
    if not 8 <= cells <= 512:
        raise ValueError(f'distance grid cells {cells} outside [8, 512]')
    vertices = np.asarray(vertices, dtype=np.float64)
    lo = vertices.min(axis=0)
    hi = vertices.max(axis=0)
    extent = float((hi - lo).max())
    frame = np.empty(9)
    dims = np.empty(6, dtype=np.int64)
    for slot, n, pad in ((0, cells, padding), (1, coarse_cells, coarse_padding)):
        h = extent / n
        a = lo - pad * extent
        b = hi + pad * extent
        frame[4 * slot:4 * slot + 3] = a
        frame[4 * slot + 3] = h
        dims[3 * slot:3 * slot + 3] = np.floor((b - a) / h).astype(np.int64) + 2
    frame[8] = far_cells * extent / coarse_cells
    fine_n, coarse_n = int(np.prod(dims[:3])), int(np.prod(dims[3:]))
    return DistanceGrid(frame, dims, np.full(fine_n, np.nan), np.full(coarse_n, np.nan),
                        np.full(fine_n, -1, dtype=np.int32),
                        np.full(coarse_n, -1, dtype=np.int32))


# Hot paths take plain arrays only: passing the mesh-query tuple into a helper per point costs
# far more than the lookup itself, so the tuple appears only in calls made on a miss.


@njit(cache=True, inline='always')
def _cached(values, frame, dims, slot, x, y, z):
    """Interpolate one grid trilinearly at (x, y, z).

    Returns (value, 0), or (0, 1) if a node is missing, or (0, 2) if the point is outside
    that grid.
    """
    h = frame[4 * slot + 3]
    fx = (x - frame[4 * slot]) / h
    fy = (y - frame[4 * slot + 1]) / h
    fz = (z - frame[4 * slot + 2]) / h
    i = int(np.floor(fx))
    j = int(np.floor(fy))
    k = int(np.floor(fz))
    ny = dims[3 * slot + 1]
    nz = dims[3 * slot + 2]
    if i < 0 or j < 0 or k < 0 or i >= dims[3 * slot] - 1 or j >= ny - 1 or k >= nz - 1:
        return 0.0, 2
    base = (i * ny + j) * nz + k
    v000 = values[base]
    v001 = values[base + 1]
    v010 = values[base + nz]
    v011 = values[base + nz + 1]
    v100 = values[base + ny * nz]
    v101 = values[base + ny * nz + 1]
    v110 = values[base + ny * nz + nz]
    v111 = values[base + ny * nz + nz + 1]
    total = v000 + v001 + v010 + v011 + v100 + v101 + v110 + v111
    if total != total:  # NaN: some node not computed yet
        return 0.0, 1
    tx = fx - i
    ty = fy - j
    tz = fz - k
    c00 = v000 * (1 - tz) + v001 * tz
    c01 = v010 * (1 - tz) + v011 * tz
    c10 = v100 * (1 - tz) + v101 * tz
    c11 = v110 * (1 - tz) + v111 * tz
    c0 = c00 * (1 - ty) + c01 * ty
    c1 = c10 * (1 - ty) + c11 * ty
    return c0 * (1 - tx) + c1 * tx, 0


@njit(cache=True)
def _node_value(q, values, tri, frame, dims, slot, i, j, k):
    """Exact signed distance at grid node (i, j, k), helped by its computed neighbours.

    A computed face neighbour's closest triangle gives an upper bound of the node's squared
    distance, so the closest-point search prunes from the start. The distance is
    1-Lipschitz: a neighbour v (one spacing h away) with |v| > h fixes the node's sign (the
    segment between them stays |v| - h > 0 away from the surface, so the winding number
    cannot change) and the ray cast is skipped. The value is
    :func:`~dftc_ros.core.spheretree.mesh_query.signed_distance_point`'s; tri[node] is set.
    """
    h = frame[4 * slot + 3]
    nx = dims[3 * slot]
    ny = dims[3 * slot + 1]
    nz = dims[3 * slot + 2]
    x = frame[4 * slot] + i * h
    y = frame[4 * slot + 1] + j * h
    z = frame[4 * slot + 2] + k * h
    known = 0.0
    bound = np.inf
    corners = q.corners
    for axis in range(3):
        for sign in (-1, 1):
            a = i + sign if axis == 0 else i
            b = j + sign if axis == 1 else j
            c = k + sign if axis == 2 else k
            if a < 0 or b < 0 or c < 0 or a >= nx or b >= ny or c >= nz:
                continue
            index = (a * ny + b) * nz + c
            v = values[index]
            if v != v:
                continue
            if abs(v) > abs(known):
                known = v
            t = tri[index]
            if t >= 0:
                px, py, pz, _ = closest_on_triangle(x, y, z, corners, t)
                d2 = (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2
                if d2 < bound:
                    bound = d2
    d2, _, _, _, t, _ = closest_point_query(q, x, y, z, bound * (1.0 + 1e-9) + 1e-300)
    if t < 0:   # cannot happen (the bound is a triangle's distance); search without it
        d2, _, _, _, t, _ = closest_point_query(q, x, y, z, np.inf)
    tri[(i * ny + j) * nz + k] = t
    d = np.sqrt(d2)
    if abs(known) > h * (1.0 + 1e-9):
        return -d if known < 0.0 else d
    return -d if winding_number(q, x, y, z) >= 1 else d


@njit(cache=True)
def _fill_cell(q, values, tri, frame, dims, slot, x, y, z):
    """Compute the missing nodes of the cell holding (x, y, z) (inside the grid)."""
    h = frame[4 * slot + 3]
    i = int(np.floor((x - frame[4 * slot]) / h))
    j = int(np.floor((y - frame[4 * slot + 1]) / h))
    k = int(np.floor((z - frame[4 * slot + 2]) / h))
    ny = dims[3 * slot + 1]
    nz = dims[3 * slot + 2]
    for di in range(2):
        for dj in range(2):
            for dk in range(2):
                index = ((i + di) * ny + j + dj) * nz + k + dk
                if values[index] != values[index]:
                    values[index] = _node_value(q, values, tri, frame, dims, slot, i + di,
                                                j + dj, k + dk)


@njit(cache=True)
def slow_signed_distance(q, g, x, y, z):
    """Answer a point the cached nodes could not: compute the missing nodes, or go exact.

    Beyond the coarse grid (the surface's box grown by its padding) a point is outside the
    object, so its exact distance needs no ray cast for the sign.
    """
    far, status = _cached(g.coarse, g.frame, g.dims, 1, x, y, z)
    if status == 1:
        _fill_cell(q, g.coarse, g.coarse_tri, g.frame, g.dims, 1, x, y, z)
        far, status = _cached(g.coarse, g.frame, g.dims, 1, x, y, z)
    if status == 0 and abs(far) > g.frame[8]:
        return far
    v, fine_status = _cached(g.fine, g.frame, g.dims, 0, x, y, z)
    if fine_status == 1:
        _fill_cell(q, g.fine, g.fine_tri, g.frame, g.dims, 0, x, y, z)
        v, fine_status = _cached(g.fine, g.frame, g.dims, 0, x, y, z)
    if fine_status == 0:
        return v
    if status == 0:
        return far
    return np.sqrt(closest_point_query(q, x, y, z, np.inf)[0])


@njit(cache=True, inline='always')
def _lookup(fine, coarse, frame, dims, x, y, z):
    """(value, True) from cached nodes, or (0, False) when the slow path must run."""
    v, status = _cached(fine, frame, dims, 0, x, y, z)
    if status == 0:
        return v, True
    v, status = _cached(coarse, frame, dims, 1, x, y, z)
    if status == 0 and abs(v) > frame[8]:
        return v, True
    return 0.0, False


@njit(cache=True, inline='always')
def _signed_distance(q, g, fine, coarse, frame, dims, x, y, z):
    """Signed distance at (x, y, z) from the cached grid nodes, else by the slow path."""
    v, ok = _lookup(fine, coarse, frame, dims, x, y, z)
    if ok:
        return v
    return slow_signed_distance(q, g, x, y, z)


@njit(cache=True)
def grid_signed_distance(q, g, x, y, z):
    """Approximate signed distance at (x, y, z), metres (negative inside)."""
    return _signed_distance(q, g, g.fine, g.coarse, g.frame, g.dims, x, y, z)


@njit(cache=True)
def _worst_sample(q, g, directions, cx, cy, cz, r, first, extra, limit):
    """Largest signed distance over the sampled sphere (c, r) and its direction index.

    Directions are scanned from index ``first`` on (wrapping round), and the scan stops as
    soon as ``worst + extra >= limit`` (then worst is only a lower bound). Returns
    (worst, direction, stopped).
    """
    fine = g.fine
    coarse = g.coarse
    frame = g.frame
    dims = g.dims
    worst = -np.inf
    best = 0
    count = directions.shape[0]
    for t in range(count):
        d = first + t
        if d >= count:
            d -= count
        s = _signed_distance(q, g, fine, coarse, frame, dims, cx + r * directions[d, 0],
                             cy + r * directions[d, 1], cz + r * directions[d, 2])
        if s > worst:
            worst = s
            best = d
            if worst + extra >= limit:
                return worst, best, True
    return worst, best, False


@njit(cache=True)
def grid_sphere_error(q, g, directions, cx, cy, cz, r):
    """Largest outside distance of the sampled sphere (c, r), metres (0 if all inside)."""
    return max(_worst_sample(q, g, directions, cx, cy, cz, r, 0, 0.0, np.inf)[0], 0.0)


@njit(cache=True)
def grid_sphere_error_bounded(q, g, directions, cx, cy, cz, r, step, rounds, first, extra,
                              limit):
    """:func:`grid_sphere_error_refined` that gives up once the error cannot win.

    A search comparing ``error + extra`` with a best value ``limit`` needs no exact error of
    a loser: the scan (from direction ``first``, e.g. the peak of a nearby sphere, so a loser
    is found out after few samples) stops as soon as ``error + extra >= limit``. Returns
    (error, peak direction index, stopped); when stopped, error is a lower bound only.
    With ``first = 0`` and ``limit = inf`` the error is that of
    :func:`grid_sphere_error_refined`.
    """
    worst, best, stopped = _worst_sample(q, g, directions, cx, cy, cz, r, first, extra, limit)
    if stopped:
        return max(worst, 0.0), best, True
    if worst <= 0.0 or rounds == 0:
        return max(worst, 0.0), best, False
    ux, uy, uz = directions[best, 0], directions[best, 1], directions[best, 2]
    for _ in range(rounds):
        # tangent basis at u
        if abs(ux) < 0.9:
            ax, ay, az = 0.0, uz, -uy
        else:
            ax, ay, az = -uz, 0.0, ux
        n = np.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax / n, ay / n, az / n
        bx, by, bz = uy * az - uz * ay, uz * ax - ux * az, ux * ay - uy * ax
        nx, ny, nz = ux, uy, uz
        moved = False
        for k in range(6):
            angle = k * np.pi / 3.0
            tx = np.cos(angle) * ax + np.sin(angle) * bx
            ty = np.cos(angle) * ay + np.sin(angle) * by
            tz = np.cos(angle) * az + np.sin(angle) * bz
            vx = np.cos(step) * ux + np.sin(step) * tx
            vy = np.cos(step) * uy + np.sin(step) * ty
            vz = np.cos(step) * uz + np.sin(step) * tz
            x = cx + r * vx
            y = cy + r * vy
            z = cz + r * vz
            s, ok = _lookup(g.fine, g.coarse, g.frame, g.dims, x, y, z)
            if not ok:
                s = slow_signed_distance(q, g, x, y, z)
            if s > worst:
                worst = s
                nx, ny, nz = vx, vy, vz
                moved = True
                if worst + extra >= limit:
                    return worst, best, True
        if moved:
            ux, uy, uz = nx, ny, nz
        else:
            step *= 0.5
    return worst, best, False


@njit(cache=True)
def grid_sphere_error_refined(q, g, directions, cx, cy, cz, r, step, rounds):
    """:func:`grid_sphere_error`, then a local search around the worst sample direction.

    Sparse samples miss the peak of a big sphere's protrusion; ``rounds`` hill-climbing
    rounds on the sphere, starting at angular ``step`` (radians) and halving, find it.
    """
    return grid_sphere_error_bounded(q, g, directions, cx, cy, cz, r, step, rounds, 0, 0.0,
                                     np.inf)[0]


def grid_signed_distances(q: MeshQuery, g: DistanceGrid, points: np.ndarray) -> np.ndarray:
    """(P,) approximate signed distances of points (P, 3), metres (for tests and tools)."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    return _grid_many(q, g, points)


@njit(cache=True)
def _grid_many(q, g, points):
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        out[p] = grid_signed_distance(q, g, points[p, 0], points[p, 1], points[p, 2])
    return out
