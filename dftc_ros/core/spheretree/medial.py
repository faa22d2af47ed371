"""Adaptive medial-axis sphere trees (after Bradshaw and O'Sullivan, ACM TOG 2004).

Vocabulary:

- *cover points*: dense samples of the surface (and its vertices) that every level must
  contain. Each sphere owns a subset; a parent owns the union of its children's points, so
  the hierarchy is *wrapped* (children are fitted to their own points and need not lie inside
  their parent, but every parent covers everything its children cover).
- *medial candidates*: sphere centres on an approximation of the medial axis, the inner poles
  of a Voronoi diagram of surface samples (Amenta et al.): for each sample, the vertex of its
  Voronoi cell farthest from it that lies inside the object. A candidate's *medial radius* is
  its exact distance to the surface. A deep centre reaches the surface it covers with little of
  the sphere sticking out.
- *error* of a sphere: the toolkit's measure, the largest distance to the surface of a point of
  the sphere lying outside the object (sampled on the sphere; the builder reads distances from
  the lazy grid of :mod:`distance_field`).

Every level is first solved on its own, as a cover of the whole surface by at most its
sphere budget (``branching ** level``) with the smallest worst error:

- ``expand`` (Bradshaw's *expand*, with a set-cover selection): each candidate grows until its
  error reaches a budget e (looked up in a per-candidate table of error against radius); a
  lazy greedy set cover picks candidates until every point is covered; e is bisected to the
  smallest budget that needs no more spheres than allowed;
- ``merge``: start from the leaf-sized expand solution and repeatedly merge the adjacent pair
  (spheres owning neighbouring points) whose merged sphere has the least error;
- ``burst``: start the same way and repeatedly remove the sphere whose points its neighbours
  absorb with the least error;
- ``best``: all three, keeping the lowest (worst, mean) error.

The *adaptive* medial axis: points that no candidate can cover within e / ``error_reduction``
(the toolkit's erFact) mark where the approximation is too coarse; the cover points around
them join the Voronoi samples, new poles are added and the level is solved again.

Each solution is *refitted*: points are reassigned to the sphere they sit deepest in and every
centre is moved by a pattern search minimising its error while covering its points; unused
budget is spent splitting the worst spheres. Levels are then linked bottom-up: each sphere is
given to the parent (of the level above) that needs to grow least to cover it, with at most
``branching`` children per parent, and parents are refitted to their children's points.
"""

import heapq
from typing import List, NamedTuple, Tuple

from dftc_ros.core.spheretree.cover import coverage_gaps
from dftc_ros.core.spheretree.distance_field import DistanceGrid, grid_sphere_error, \
    grid_sphere_error_refined
from dftc_ros.core.spheretree.enclosing import enclosing_sphere
from dftc_ros.core.spheretree.mesh_query import MeshQuery, signed_distance
from numba import njit
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree, QhullError, Voronoi

REDUCTIONS = ('expand', 'merge', 'burst', 'best')
REFINE_STEP = 0.15   # radians: first step of the local search for a sphere's error peak
REFINE_ROUNDS = 4


class MedialOptions(NamedTuple):
    """Knobs of the medial builder (documented on :class:`build.TreeParams`)."""

    reduction: str = 'expand'
    initial_samples: int = 4000
    adaptive_rounds: int = 3
    adaptive_samples: int = 4000
    error_reduction: float = 2.0
    table_columns: int = 28
    bisect_steps: int = 7
    level_points: int = 6000
    level_candidates: int = 2500
    refit_rounds: int = 3
    refit_evals: int = 60
    tie: float = 1e-3
    link_rounds: int = 4
    link_swaps: int = 40
    link_restarts: int = 12


class Candidates(NamedTuple):
    """Medial sphere centres and their error tables.

    centers: (C, 3) float64, metres. medial_radius: (C,) float64, metres (distance to the
    surface). table_r, table_e: (C, J) float64, metres -- error of sphere (centre, table_r)
    is table_e, non-decreasing along J.
    """

    centers: np.ndarray
    medial_radius: np.ndarray
    table_r: np.ndarray
    table_e: np.ndarray


class Context(NamedTuple):
    """What every step of the builder reads.

    q: exact mesh query; g: lazy distance grid; coarse_dirs (42, 3) and fine_dirs (162, 3):
    sphere sample directions for tables and refits; points: (P, 3) cover points, metres;
    key: (P,) random floats (deterministic subsets and orders); spacing: typical distance
    between neighbouring cover points, metres; extent: largest side of the bounding box.
    """

    q: MeshQuery
    g: DistanceGrid
    coarse_dirs: np.ndarray
    fine_dirs: np.ndarray
    points: np.ndarray
    key: np.ndarray
    spacing: float
    extent: float
    options: MedialOptions


# --------------------------------------------------------------------------------------------
# medial candidates


def inner_poles(q: MeshQuery, samples: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Inner Voronoi poles of surface samples (S, 3): centres (C, 3) and medial radii (C,).

    Samples whose Voronoi cell has no vertex inside the object contribute nothing; poles
    shared by several samples appear once.
    """
    if samples.shape[0] < 5:
        return np.zeros((0, 3)), np.zeros(0)
    try:
        vor = Voronoi(samples)
    except QhullError:
        vor = Voronoi(samples, qhull_options='QJ Qbb Qc')
    vertices = vor.vertices
    lo = samples.min(axis=0)
    hi = samples.max(axis=0)
    boxed = np.all((vertices >= lo) & (vertices <= hi), axis=1)   # outside the box: outside
    sd = np.full(vertices.shape[0], np.inf)
    sd[boxed] = signed_distance(q, vertices[boxed])
    inside = sd < 0.0
    # flatten the regions once, then take the farthest inside vertex per sample
    regions = vor.regions
    region_of = vor.point_region
    lengths = np.array([len(regions[r]) for r in region_of])
    flat = np.fromiter((v for r in region_of for v in regions[r]), dtype=np.int64,
                       count=int(lengths.sum()))
    owner = np.repeat(np.arange(samples.shape[0]), lengths)
    ok = flat >= 0
    ok[ok] = inside[flat[ok]]
    flat, owner = flat[ok], owner[ok]
    dist = np.sum((vertices[flat] - samples[owner]) ** 2, axis=1)
    order = np.lexsort((-dist, owner))
    first = np.ones(order.shape[0], dtype=bool)
    first[1:] = owner[order][1:] != owner[order][:-1]
    poles = np.unique(flat[order][first])
    return np.ascontiguousarray(vertices[poles]), -sd[poles]


@njit(cache=True)
def error_table(q, g, directions, centers, medial, step_low, step_high, columns):
    """Error of sphere (centre, r_j) for r_j = medial + step_low * ratio**j, j < columns.

    The increments grow geometrically from step_low to step_high (metres), so small spheres
    near the medial radius are resolved finely and upper-level sizes are still reached.
    Errors are made non-decreasing along j. Returns radii and errors, (C, columns) each.
    """
    k = centers.shape[0]
    radii = np.empty((k, columns))
    errors = np.empty((k, columns))
    ratio = (step_high / step_low) ** (1.0 / max(columns - 1, 1))
    for c in range(k):
        running = 0.0
        step = step_low
        for j in range(columns):
            r = medial[c] + step
            e = grid_sphere_error(q, g, directions, centers[c, 0], centers[c, 1], centers[c, 2],
                                  r)
            running = max(running, e)
            radii[c, j] = r
            errors[c, j] = running
            step *= ratio
    return radii, errors


@njit(cache=True)
def radius_for_budget(radii, errors, budget, out):
    """out[c] = largest radius whose tabulated error is within budget.

    Linear between table columns; -1 when even the smallest tabulated radius is over budget.
    """
    k, columns = radii.shape
    for c in range(k):
        if errors[c, 0] > budget:
            out[c] = -1.0
            continue
        j = 0
        while j + 1 < columns and errors[c, j + 1] <= budget:
            j += 1
        if j + 1 == columns:
            out[c] = radii[c, j]
            continue
        e0 = errors[c, j]
        e1 = errors[c, j + 1]
        t = (budget - e0) / (e1 - e0) if e1 > e0 else 0.0
        out[c] = radii[c, j] + t * (radii[c, j + 1] - radii[c, j])


def make_candidates(ctx: Context, centers: np.ndarray, medial: np.ndarray,
                    reach: float = 0.25) -> Candidates:
    """Tabulate the errors of candidate centres (C, 3) with medial radii (C,).

    Radii run from the medial radius + a quarter of the cover spacing to the medial radius +
    ``reach`` x the extent (small for the leaf levels, large for the top levels).
    """
    o = ctx.options
    centers = np.ascontiguousarray(centers, dtype=np.float64).reshape(-1, 3)
    medial = np.ascontiguousarray(medial, dtype=np.float64).reshape(-1)
    r, e = error_table(ctx.q, ctx.g, ctx.coarse_dirs, centers, medial, 0.25 * ctx.spacing,
                       reach * ctx.extent, o.table_columns)
    return Candidates(centers, medial, r, e)


def join_candidates(a: Candidates, b: Candidates) -> Candidates:
    """Concatenate two candidate sets."""
    return Candidates(*(np.concatenate([x, y]) for x, y in zip(a, b)))


# --------------------------------------------------------------------------------------------
# expand: set cover at an error budget


@njit(cache=True)
def lazy_greedy_cover(start, members, n, limit):
    """Greedy set cover of n points by candidate lists (CSR ``start`` / ``members``).

    Lazy evaluation: gains only shrink, so a popped candidate whose recomputed gain still
    beats the next one is taken. Returns (chosen (limit,) padded with -1, count); count is
    limit + 1 when more sets are needed or some point is in no set.
    """
    covered = np.zeros(n, dtype=np.bool_)
    k = start.shape[0] - 1
    heap = [(-(start[c + 1] - start[c]), c) for c in range(k)]
    heapq.heapify(heap)
    chosen = np.full(limit, -1, dtype=np.int64)
    count = 0
    left = n
    while left > 0 and len(heap) > 0:
        item = heapq.heappop(heap)
        c = item[1]
        gain = 0
        for t in range(start[c], start[c + 1]):
            if not covered[members[t]]:
                gain += 1
        if gain == 0:
            continue
        if len(heap) > 0 and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, c))
            continue
        if count == limit:
            return chosen, limit + 1
        chosen[count] = c
        count += 1
        for t in range(start[c], start[c + 1]):
            if not covered[members[t]]:
                covered[members[t]] = True
                left -= 1
    if left > 0:
        return chosen, limit + 1
    return chosen, count


@njit(cache=True)
def build_cells(points, origin, h, dims):
    """Counting-sort points (n, 3) into a uniform grid: (cell_start, cell_items)."""
    n = points.shape[0]
    ncell = dims[0] * dims[1] * dims[2]
    cell_of = np.empty(n, dtype=np.int64)
    counts = np.zeros(ncell + 1, dtype=np.int64)
    for t in range(n):
        i = min(max(int((points[t, 0] - origin[0]) / h), 0), dims[0] - 1)
        j = min(max(int((points[t, 1] - origin[1]) / h), 0), dims[1] - 1)
        k = min(max(int((points[t, 2] - origin[2]) / h), 0), dims[2] - 1)
        cell_of[t] = (i * dims[1] + j) * dims[2] + k
        counts[cell_of[t] + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    items = np.empty(n, dtype=np.int64)
    fill = counts[:-1].copy()
    for t in range(n):
        items[fill[cell_of[t]]] = t
        fill[cell_of[t]] += 1
    return counts, items


@njit(cache=True)
def _ball_pass(points, cell_start, cell_items, origin, h, dims, centers, radii, start,
               members, fill):
    """Count (fill=False: start[c + 1] = count) or write the points of every ball.

    points: (n, 3) sorted by cell (points[t] is original point cell_items[t]).
    """
    for c in range(centers.shape[0]):
        r = radii[c]
        if r <= 0.0:
            continue
        r2 = r * r
        cx = centers[c, 0]
        cy = centers[c, 1]
        cz = centers[c, 2]
        i0 = min(max(int((cx - r - origin[0]) / h), 0), dims[0] - 1)
        i1 = min(max(int((cx + r - origin[0]) / h), 0), dims[0] - 1)
        j0 = min(max(int((cy - r - origin[1]) / h), 0), dims[1] - 1)
        j1 = min(max(int((cy + r - origin[1]) / h), 0), dims[1] - 1)
        k0 = min(max(int((cz - r - origin[2]) / h), 0), dims[2] - 1)
        k1 = min(max(int((cz + r - origin[2]) / h), 0), dims[2] - 1)
        at = start[c]
        count = 0
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                row = (i * dims[1] + j) * dims[2]
                for t in range(cell_start[row + k0], cell_start[row + k1 + 1]):
                    dx = points[t, 0] - cx
                    dy = points[t, 1] - cy
                    dz = points[t, 2] - cz
                    if dx * dx + dy * dy + dz * dz <= r2:
                        if fill:
                            members[at + count] = cell_items[t]
                        count += 1
        if not fill:
            start[c + 1] = count


@njit(cache=True)
def ball_members(points, cell_start, cell_items, origin, h, dims, centers, radii):
    """CSR lists (start, members) of the points within radii[c] of centers[c] (r <= 0: none).

    Points are sorted by cell, so the cells of one grid row (fixed i, j) that a ball spans
    are one contiguous range.
    """
    k = centers.shape[0]
    start = np.zeros(k + 1, dtype=np.int64)
    members = np.empty(0, dtype=np.int64)
    _ball_pass(points, cell_start, cell_items, origin, h, dims, centers, radii, start,
               members, False)
    for c in range(k):
        start[c + 1] += start[c]
    members = np.empty(start[k], dtype=np.int64)
    _ball_pass(points, cell_start, cell_items, origin, h, dims, centers, radii, start,
               members, True)
    return start, members


class PointCells(NamedTuple):
    """A uniform grid over a point set for ball queries (see :func:`ball_members`).

    points are stored in cell order: points[t] is the original point cell_items[t].
    """

    points: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray
    origin: np.ndarray
    h: float
    dims: np.ndarray


def point_cells(points: np.ndarray, cells_per_side: int = 48) -> PointCells:
    """Index points (n, 3) in a grid of about ``cells_per_side`` cells along the longest side."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    lo = points.min(axis=0)
    span = np.ptp(points, axis=0)
    h = max(float(span.max()) / cells_per_side, 1e-12)
    dims = np.maximum(1, np.ceil(span / h).astype(np.int64) + 1)
    start, items = build_cells(points, lo, h, dims)
    return PointCells(np.ascontiguousarray(points[items]), start, items, lo, h, dims)


def _memberships(cells: PointCells, centers: np.ndarray, radii: np.ndarray):
    """CSR lists of the points within each radius (radius <= 0: empty)."""
    return ball_members(cells.points, cells.cell_start, cells.cell_items, cells.origin,
                        cells.h, cells.dims, centers, radii)


class CoverResult(NamedTuple):
    """A level solved on its own: spheres and the budget that produced them."""

    centers: np.ndarray
    radii: np.ndarray
    budget: float
    hard_points: np.ndarray


def expand_cover(ctx: Context, cand: Candidates, point_ids: np.ndarray, limit: int,
                 start_budget: float = 0.0, steps: int = -1) -> CoverResult:
    """Smallest error budget whose greedy cover of ``point_ids`` needs <= limit spheres.

    The budget is bracketed upwards from ``start_budget`` (default 0.2 % of the extent) by
    doubling -- cheap, since memberships grow with the budget -- then bisected ``steps``
    times (default: options.bisect_steps). hard_points: the points (indices into
    ctx.points) that no candidate covers within budget / error_reduction, where the medial
    approximation should be refined.
    """
    o = ctx.options
    steps = o.bisect_steps if steps < 0 else steps
    pts = ctx.points[point_ids]
    cells = point_cells(pts)
    radii = np.empty(cand.centers.shape[0])
    n = pts.shape[0]

    def attempt(budget):
        radius_for_budget(cand.table_r, cand.table_e, budget, radii)
        start, members = _memberships(cells, cand.centers, radii)
        chosen, count = lazy_greedy_cover(start, members, n, limit)
        return chosen, count, start, members

    budget = start_budget if start_budget > 0.0 else 2e-3 * ctx.extent
    lo = 0.0
    best = None
    for _ in range(40):
        chosen, count, _, _ = attempt(budget)
        if count <= limit:
            best = (chosen[:count].copy(), radii.copy(), budget)
            break
        lo = budget
        budget *= 2.0
    if best is None:
        raise RuntimeError('no candidate set covers the surface, even at huge error budgets')
    hi = budget
    if lo == 0.0:
        lo = 0.5 * hi
        # the start was feasible: step down while it stays so
        for _ in range(20):
            chosen, count, _, _ = attempt(lo)
            if count > limit:
                break
            hi = lo
            best = (chosen[:count].copy(), radii.copy(), lo)
            lo *= 0.5
    for _ in range(steps):
        budget = np.sqrt(lo * hi)
        chosen, count, _, _ = attempt(budget)
        if count <= limit:
            hi = budget
            best = (chosen[:count].copy(), radii.copy(), budget)
        else:
            lo = budget
    ids, r, budget = best
    _, _, start, members = attempt(budget / o.error_reduction)
    reached = np.zeros(n, dtype=bool)
    reached[members] = True
    return CoverResult(cand.centers[ids].copy(), r[ids].copy(), budget,
                       point_ids[~reached])


def adaptive_cover(ctx: Context, cand: Candidates, samples: np.ndarray, point_ids: np.ndarray,
                   limit: int, start_budget: float = 0.0):
    """:func:`expand_cover`, refining the medial axis where points are hard to cover.

    samples: (S,) indices of the cover points used as Voronoi samples so far. Returns the
    cover, the grown candidate set and the grown sample set.
    """
    o = ctx.options
    result = expand_cover(ctx, cand, point_ids, limit, start_budget)
    for _ in range(o.adaptive_rounds):
        hard = result.hard_points
        if hard.size == 0:
            break
        # the cover points around the hard ones join the Voronoi samples
        reach = float(np.median(result.radii))
        tree = cKDTree(ctx.points)
        lists = tree.query_ball_point(ctx.points[hard], reach)
        near = np.unique(np.fromiter((i for v in lists for i in v), dtype=np.int64))
        new = np.setdiff1d(near, samples)
        if new.size == 0:
            break
        if new.size > o.adaptive_samples:
            new = new[np.argsort(ctx.key[new])[:o.adaptive_samples]]
        samples = np.union1d(samples, new)
        centers, medial = inner_poles(ctx.q, ctx.points[samples])
        fresh = _new_rows(cand.centers, centers, 1e-9 * ctx.extent)
        if not np.any(fresh):
            break
        cand = join_candidates(cand, make_candidates(ctx, centers[fresh], medial[fresh]))
        trial = expand_cover(ctx, cand, point_ids, limit, 0.5 * result.budget)
        if trial.budget >= result.budget:
            result = trial._replace(hard_points=np.zeros(0, dtype=np.int64))
            break
        result = trial
    return result, cand, samples


def _new_rows(old: np.ndarray, new: np.ndarray, tol: float) -> np.ndarray:
    """(len(new),) bool: rows of new with no row of old within tol."""
    if old.shape[0] == 0:
        return np.ones(new.shape[0], dtype=bool)
    d, _ = cKDTree(old).query(new, k=1)
    return d > tol


# --------------------------------------------------------------------------------------------
# refit: reassign points, move centres


@njit(cache=True)
def _cover_radius(points, idx, cx, cy, cz):
    r2 = 0.0
    for t in range(idx.shape[0]):
        p = idx[t]
        d = (points[p, 0] - cx) ** 2 + (points[p, 1] - cy) ** 2 + (points[p, 2] - cz) ** 2
        if d > r2:
            r2 = d
    return np.sqrt(r2)


@njit(cache=True)
def assign_points(points, idx, centers, radii, owner):
    """owner[t] = the sphere point idx[t] sits deepest in (argmin |p - c| - r; r < 0: unused).

    (Assigning by the centres' depth below the surface instead of r was tried: it raised
    the certified leaf errors of dragon-1500 from 40.1 / 17.5 to 43.0 / 19.4.)
    """
    for t in range(idx.shape[0]):
        p = idx[t]
        best = np.inf
        for s in range(centers.shape[0]):
            if radii[s] < 0.0:
                continue
            d = np.sqrt((points[p, 0] - centers[s, 0]) ** 2 + (points[p, 1] - centers[s, 1]) ** 2
                        + (points[p, 2] - centers[s, 2]) ** 2) - radii[s]
            if d < best:
                best = d
                owner[t] = s


@njit(cache=True)
def optimise_center(q, g, directions, points, members, center, max_evals, tie):
    """Pattern search on the centre minimising error(c, cover radius(c)) + tie * radius.

    members: (m,) cover points the sphere must contain. Returns centre (3,), radius, error
    (metres, builder estimate).
    """
    c = center.copy()
    r = _cover_radius(points, members, c[0], c[1], c[2])
    e = grid_sphere_error_refined(q, g, directions, c[0], c[1], c[2], r, REFINE_STEP,
                                  REFINE_ROUNDS)
    best = e + tie * r
    step = 0.25 * r + 1e-12
    min_step = 2e-3 * r
    evals = 1
    while step > min_step and evals < max_evals:
        improved = False
        for axis in range(3):
            for sign in (-1.0, 1.0):
                trial = c.copy()
                trial[axis] += sign * step
                rr = _cover_radius(points, members, trial[0], trial[1], trial[2])
                ee = grid_sphere_error_refined(q, g, directions, trial[0], trial[1], trial[2],
                                               rr, REFINE_STEP, REFINE_ROUNDS)
                evals += 1
                if ee + tie * rr < best:
                    best = ee + tie * rr
                    c = trial
                    r = rr
                    e = ee
                    improved = True
        if not improved:
            step *= 0.5
    return c, r, e


@njit(cache=True)
def _members_of(owner, idx, s):
    count = 0
    for t in range(owner.shape[0]):
        if owner[t] == s:
            count += 1
    members = np.empty(count, dtype=np.int64)
    count = 0
    for t in range(owner.shape[0]):
        if owner[t] == s:
            members[count] = idx[t]
            count += 1
    return members


@njit(cache=True)
def refit_spheres(q, g, directions, points, idx, centers, radii, rounds, max_evals, tie):
    """Alternate point assignment and centre optimisation; keep the best round.

    Rounds are compared by (worst error, mean error). Returns centres, radii, owner (n,)
    and errors; spheres that end up owning no point get radius -1 and error -1.
    """
    c = centers.copy()
    r = radii.copy()
    n = idx.shape[0]
    m = c.shape[0]
    owner = np.zeros(n, dtype=np.int64)
    best_c = c.copy()
    best_r = r.copy()
    best_owner = owner.copy()
    best_err = np.full(m, -1.0)
    best_key0 = np.inf
    best_key1 = np.inf
    for _ in range(rounds + 1):
        assign_points(points, idx, c, r, owner)
        err = np.full(m, -1.0)
        worst = 0.0
        total = 0.0
        used = 0
        for s in range(m):
            members = _members_of(owner, idx, s)
            if members.shape[0] == 0:
                r[s] = -1.0
                continue
            # radius of the current centre first: that is the configuration being scored
            r[s] = _cover_radius(points, members, c[s, 0], c[s, 1], c[s, 2])
            err[s] = grid_sphere_error_refined(q, g, directions, c[s, 0], c[s, 1], c[s, 2],
                                               r[s], REFINE_STEP, REFINE_ROUNDS)
            worst = max(worst, err[s])
            total += err[s]
            used += 1
        mean = total / max(used, 1)
        if worst < best_key0 or (worst == best_key0 and mean < best_key1):
            best_key0 = worst
            best_key1 = mean
            best_c[:] = c
            best_r[:] = r
            best_owner[:] = owner
            best_err[:] = err
        # move every centre for its current points
        for s in range(m):
            if r[s] < 0.0:
                continue
            members = _members_of(owner, idx, s)
            nc, nr, ne = optimise_center(q, g, directions, points, members, c[s], max_evals,
                                         tie)
            c[s] = nc
            r[s] = nr
    return best_c, best_r, best_owner, best_err


def refit_level(ctx: Context, point_ids: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                rounds: int):
    """Refit a level's spheres to ``point_ids``; drops spheres left without points.

    Returns centres (m, 3), radii (m,), owned point lists (m arrays of indices into
    ctx.points) and builder errors (m,), metres.
    """
    o = ctx.options
    c, r, owner, err = refit_spheres(ctx.q, ctx.g, ctx.fine_dirs, ctx.points,
                                     np.ascontiguousarray(point_ids, dtype=np.int64),
                                     np.ascontiguousarray(centers, dtype=np.float64),
                                     np.ascontiguousarray(radii, dtype=np.float64), rounds,
                                     o.refit_evals, o.tie)
    keep = r >= 0.0
    remap = np.cumsum(keep) - 1
    owner = remap[owner]
    order = np.argsort(owner, kind='stable')
    bounds = np.searchsorted(owner[order], np.arange(int(keep.sum()) + 1))
    owned = [point_ids[order[bounds[s]:bounds[s + 1]]] for s in range(int(keep.sum()))]
    return c[keep], r[keep], owned, err[keep]


def _halve(ctx: Context, members: np.ndarray):
    """Split a sphere's points in two by k-means and fit a sphere to each half."""
    from dftc_ros.core.spheretree.baselines import kmeans_split

    o = ctx.options
    label = kmeans_split(ctx.points[members], 2, seed=int(members[0]))
    centers, radii, owned, err = [], [], [], []
    for k in (0, 1):
        part = members[label == k]
        if part.shape[0] == 0:
            continue
        c0, _ = enclosing_sphere(ctx.points, part, ctx.key)
        c, r, e = optimise_center(ctx.q, ctx.g, ctx.fine_dirs, ctx.points, part, c0,
                                  o.refit_evals, o.tie)
        centers.append(c)
        radii.append(r)
        owned.append(part)
        err.append(e)
    return centers, radii, owned, err


def split_worst(ctx: Context, cand: Candidates, centers, radii, owned, err, limit: int,
                force: bool = False):
    """Spend unused budget: split the worst spheres in two while both halves are better.

    At most ``2 * (limit - count)`` spheres are tried, worst first. With ``force`` every
    sphere may be tried (the biggest first) and a split is kept even if it is worse: the
    level must reach ``limit`` spheres to hold the level below.
    """
    centers, radii, owned, err = list(centers), list(radii), list(owned), list(err)

    def split(s, c2, r2, o2, e2):  # sphere s becomes the first half, the second is appended
        centers[s], radii[s], owned[s], err[s] = c2[0], r2[0], o2[0], e2[0]
        centers.append(c2[1])
        radii.append(r2[1])
        owned.append(o2[1])
        err.append(e2[1])

    free = limit - len(centers)
    if free <= 0:
        return np.asarray(centers), np.asarray(radii), owned, np.asarray(err)
    cand_tree = cKDTree(cand.centers)
    if force:
        order = [int(v) for v in np.argsort([-len(v) for v in owned])]
    else:
        order = [int(v) for v in np.argsort(-np.asarray(err))[:2 * free]]
    while order:
        s = order.pop(0)
        if len(centers) >= limit:
            break
        members = owned[s]
        if members.shape[0] < 4:
            continue
        if force:  # any split will do: halve the points by k-means, fit each half
            c2, r2, o2, e2 = _halve(ctx, members)
            if len(r2) < 2:
                continue
            split(s, c2, r2, o2, e2)
            order = [int(v) for v in np.argsort([-len(v) for v in owned])]
            continue
        near = cand_tree.query_ball_point(centers[s], 1.5 * radii[s])
        if len(near) < 2:
            continue
        sub = Candidates(*(x[near] for x in cand))
        chosen = members
        if chosen.shape[0] > 800:
            chosen = np.sort(chosen[np.argsort(ctx.key[chosen])[:800]])
        try:
            cover = expand_cover(ctx, sub, chosen, 2, 0.25 * float(err[s]), 5)
        except RuntimeError:
            continue
        if cover.centers.shape[0] < 2:
            continue
        c2, r2, o2, e2 = refit_level(ctx, members, cover.centers, cover.radii, 1)
        if len(r2) < 2 or max(e2) >= err[s]:
            continue
        split(s, c2, r2, o2, e2)
    return np.asarray(centers), np.asarray(radii), owned, np.asarray(err)


# --------------------------------------------------------------------------------------------
# merge and burst: reduce a finer cover to the level's budget


def _neighbours(ctx: Context, owned: List[np.ndarray], k: int = 6):
    """Spheres whose points are neighbours on the surface: list of sets (kNN of points)."""
    n = ctx.points.shape[0]
    owner = np.full(n, -1, dtype=np.int64)
    for s, members in enumerate(owned):
        owner[members] = s
    ids = np.flatnonzero(owner >= 0)
    _, near = cKDTree(ctx.points[ids]).query(ctx.points[ids], k=min(k + 1, ids.shape[0]))
    a = np.repeat(owner[ids], near.shape[1] - 1)
    b = owner[ids[near[:, 1:]]].reshape(-1)
    keep = a != b
    pairs = np.unique(np.sort(np.column_stack([a[keep], b[keep]]), axis=1), axis=0)
    adjacent = [set() for _ in owned]
    for u, v in pairs:
        adjacent[u].add(int(v))
        adjacent[v].add(int(u))
    return adjacent


def _fit_union(ctx: Context, members: np.ndarray, starts) -> Tuple[np.ndarray, float, float]:
    """Pick the best of a few centres for a fixed point set: (centre, radius, error + tie)."""
    o = ctx.options
    best = None
    for c in starts:
        r = _cover_radius(ctx.points, members, c[0], c[1], c[2])
        e = grid_sphere_error(ctx.q, ctx.g, ctx.coarse_dirs, c[0], c[1], c[2], r) + o.tie * r
        if best is None or e < best[2]:
            best = (np.array(c, dtype=np.float64), r, e)
    return best


def _greedy_partition(ctx: Context, centers: np.ndarray, radii: np.ndarray):
    """Owned point lists of a greedy cover: each point to the first sphere that holds it.

    Points outside every sphere go to the sphere they are least outside of. Spheres left
    without points are dropped. Returns centres and owned lists.
    """
    n = ctx.points.shape[0]
    owner = np.full(n, -1, dtype=np.int64)
    tree = cKDTree(ctx.points)
    for s in range(centers.shape[0] - 1, -1, -1):
        owner[tree.query_ball_point(centers[s], radii[s])] = s
    lost = np.flatnonzero(owner < 0)
    if lost.size:
        gap = np.linalg.norm(ctx.points[lost][:, None, :] - centers[None], axis=2) - radii
        owner[lost] = np.argmin(gap, axis=1)
    used = np.unique(owner)
    return centers[used], [np.flatnonzero(owner == s) for s in used]


def merge_reduce(ctx: Context, centers, owned, limit: int):
    """Bradshaw's *merge*: merge the adjacent pair whose merged sphere has the least error.

    The merged sphere is the best of the two centres and the union's smallest enclosing
    sphere, grown to the union's points (the refit afterwards moves it properly). Returns
    centres (m, 3) and owned lists, m <= limit (fewer only if the cover falls apart into
    more than ``limit`` separate pieces -- then it stops at the pieces).
    """
    centers = [np.asarray(c, dtype=np.float64) for c in centers]
    owned = list(owned)
    alive = [True] * len(owned)
    version = [0] * len(owned)
    adjacent = _neighbours(ctx, owned)
    heap = []

    def push(a, b):
        union = np.concatenate([owned[a], owned[b]])
        meb, _ = enclosing_sphere(ctx.points, union, ctx.key)
        c, r, e = _fit_union(ctx, union, (centers[a], centers[b], meb))
        heapq.heappush(heap, (e, a, b, version[a], version[b], c))

    for a in range(len(owned)):
        for b in adjacent[a]:
            if a < b:
                push(a, b)
    count = len(owned)
    while count > limit and heap:
        e, a, b, va, vb, c = heapq.heappop(heap)
        if not (alive[a] and alive[b]) or version[a] != va or version[b] != vb:
            continue
        owned[a] = np.concatenate([owned[a], owned[b]])
        centers[a] = c
        alive[b] = False
        version[a] += 1
        adjacent[a] = (adjacent[a] | adjacent[b]) - {a, b}
        for t in adjacent[b]:
            adjacent[t].discard(b)
            if t != a:
                adjacent[t].add(a)
        count -= 1
        for t in adjacent[a]:
            if alive[t]:
                push(min(a, t), max(a, t))
    keep = [s for s in range(len(owned)) if alive[s]]
    return np.asarray([centers[s] for s in keep]), [owned[s] for s in keep]


def burst_reduce(ctx: Context, centers, owned, limit: int):
    """Bradshaw's *burst*: remove the sphere whose points its neighbours absorb best.

    Each point of the burst sphere goes to the neighbour that needs the least growth (centres
    fixed); the cost is the worst error among the grown neighbours. Returns centres (m, 3)
    and owned lists, m <= limit unless isolated spheres remain.
    """
    o = ctx.options
    centers = [np.asarray(c, dtype=np.float64) for c in centers]
    owned = list(owned)
    radii = [_cover_radius(ctx.points, m, c[0], c[1], c[2]) for c, m in zip(centers, owned)]
    alive = [True] * len(owned)
    version = [0] * len(owned)
    adjacent = _neighbours(ctx, owned)
    heap = []

    def plan(a):
        near = [t for t in adjacent[a] if alive[t]]
        if not near:
            return None
        pts = ctx.points[owned[a]]
        nc = np.asarray([centers[t] for t in near])
        nr = np.asarray([radii[t] for t in near])
        grow = np.linalg.norm(pts[:, None, :] - nc[None], axis=2) - nr[None]
        pick = np.argmin(grow, axis=1)
        worst = 0.0
        for slot, t in enumerate(near):
            mine = owned[a][pick == slot]
            if mine.shape[0] == 0:
                continue
            c = centers[t]
            r = max(radii[t], _cover_radius(ctx.points, mine, c[0], c[1], c[2]))
            worst = max(worst, grid_sphere_error(ctx.q, ctx.g, ctx.coarse_dirs, c[0], c[1],
                                                 c[2], r) + o.tie * r)
        return worst, near, pick

    def push(a):
        planned = plan(a)
        if planned is not None:
            stamp = tuple(version[t] for t in sorted(planned[1])) + (version[a],)
            heapq.heappush(heap, (planned[0], a, stamp))

    for a in range(len(owned)):
        push(a)
    count = len(owned)
    while count > limit and heap:
        cost, a, stamp = heapq.heappop(heap)
        if not alive[a]:
            continue
        planned = plan(a)
        if planned is None:
            continue
        now = tuple(version[t] for t in sorted(planned[1])) + (version[a],)
        if now != stamp:
            heapq.heappush(heap, (planned[0], a, now))
            continue
        _, near, pick = planned
        for slot, t in enumerate(near):
            mine = owned[a][pick == slot]
            if mine.shape[0] == 0:
                continue
            owned[t] = np.concatenate([owned[t], mine])
            c = centers[t]
            radii[t] = max(radii[t], _cover_radius(ctx.points, mine, c[0], c[1], c[2]))
            version[t] += 1
            adjacent[t] |= adjacent[a] - {t}
        for t in adjacent[a]:
            adjacent[t].discard(a)
        alive[a] = False
        count -= 1
        for t in set(near) | {u for t in near for u in adjacent[t]}:
            if alive[t]:
                push(t)
    keep = [s for s in range(len(owned)) if alive[s]]
    return np.asarray([centers[s] for s in keep]), [owned[s] for s in keep]


# --------------------------------------------------------------------------------------------
# linking levels


def link_children(ctx: Context, parent_c: np.ndarray, parent_r: np.ndarray,
                  child_c: np.ndarray, child_owned: List[np.ndarray],
                  branching: int) -> np.ndarray:
    """Give every child sphere to a parent, at most ``branching`` per parent.

    A capacitated assignment (each parent offers ``branching`` slots; Hungarian method) that
    minimises the sum over children of the squared growth the parent needs to cover the
    child's points (plus a small pull towards the nearest parent centre, so that children
    that need no growth still go to the parent around them). Returns (children,) int64.
    """
    pts = ctx.points
    m = child_c.shape[0]
    k = parent_c.shape[0]
    if m > k * branching:
        raise ValueError(f'{m} children do not fit into {k} parents of {branching} slots')
    growth = np.empty((m, k))
    for j, members in enumerate(child_owned):
        p = pts[members]
        d2 = np.max(((p[:, None, :] - parent_c[None, :, :]) ** 2).sum(axis=2), axis=0)
        growth[j] = np.sqrt(d2) - parent_r
    scale = max(float(np.median(parent_r)), 1e-12)
    pull = ((child_c[:, None, :] - parent_c[None, :, :]) ** 2).sum(axis=2)
    cost = (np.maximum(growth, 0.0) / scale) ** 2 + 1e-3 * pull / scale ** 2
    rows, cols = linear_sum_assignment(np.repeat(cost, branching, axis=1))
    parent = np.empty(m, dtype=np.int64)
    parent[rows] = cols // branching
    return parent


def fit_parents(ctx: Context, parent_c: np.ndarray, parent_r: np.ndarray, parent: np.ndarray,
                child_owned: List[np.ndarray]):
    """Refit each parent to the union of its children's points.

    Parents without children keep their sphere (they may get children in a later round);
    their owned list is empty and their error -1. Returns centres, radii, owned, errors.
    """
    o = ctx.options
    centers = parent_c.copy()
    radii = parent_r.copy()
    owned = [np.zeros(0, dtype=np.int64)] * parent_c.shape[0]
    err = np.full(parent_c.shape[0], -1.0)
    for i in np.unique(parent):
        members = np.concatenate([child_owned[j] for j in np.nonzero(parent == i)[0]])
        c, r, e = optimise_center(ctx.q, ctx.g, ctx.fine_dirs, ctx.points, members,
                                  np.ascontiguousarray(parent_c[i]), 2 * o.refit_evals, o.tie)
        centers[i], radii[i], owned[i], err[i] = c, r, members, e
    return centers, radii, owned, err


def _drop_unused(pc, pr, powned, perr, parent):
    used = np.unique(parent)
    remap = np.full(pc.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(used.shape[0])
    return pc[used], pr[used], [powned[i] for i in used], perr[used], remap[parent]


def _split_seeds(points: np.ndarray, weights: np.ndarray, k: int) -> np.ndarray:
    """Return k seed points from a weight-balanced recursive median split (k-d partition)."""
    groups = [np.arange(points.shape[0])]
    wanted = [k]
    seeds = []
    while groups:
        ids = groups.pop()
        want = wanted.pop()
        if want == 1:
            seeds.append(np.average(points[ids], axis=0, weights=weights[ids]))
            continue
        if ids.shape[0] <= want:  # fewer items than seeds wanted: one per item, then repeats
            seeds.extend(points[ids[t % ids.shape[0]]] for t in range(want))
            continue
        axis = int(np.argmax(np.ptp(points[ids], axis=0)))
        order = ids[np.argsort(points[ids, axis], kind='stable')]
        left_want = want // 2
        cut = np.searchsorted(np.cumsum(weights[order]), weights[ids].sum() * left_want / want)
        cut = min(max(int(cut), 1), order.shape[0] - 1)
        groups += [order[:cut], order[cut:]]
        wanted += [left_want, want - left_want]
    return np.asarray(seeds)


def _score(err: np.ndarray) -> Tuple[float, float]:
    return float(err.max()), float(err.mean())


def link_level(ctx: Context, seed_sets: List[Tuple[np.ndarray, np.ndarray]],
               child_c: np.ndarray, child_owned: List[np.ndarray], branching: int,
               rounds: int, swaps: int):
    """Group a level's spheres under parents, at most ``branching`` each, and fit the parents.

    Every seed set (parent centres and radii) is improved by alternating the capacitated
    assignment (:func:`link_children`) and the parent refit; the best result by (worst,
    mean) parent error is then improved by moving or swapping the worst parent's children.
    Returns parent centres, radii, owned points, errors and the children's parent index.
    """
    best = None
    for pc, pr in seed_sets:
        for _ in range(max(1, rounds)):
            parent = link_children(ctx, pc, pr, child_c, child_owned, branching)
            pc, pr, powned, perr = fit_parents(ctx, pc, pr, parent, child_owned)
            if best is None or _score(perr) < _score(best[3]):
                best = (pc, pr, powned, perr, parent)
    pc, pr, powned, perr, parent = _drop_unused(*best)
    # local search: relieve the worst parent
    o = ctx.options
    pc, pr, perr = pc.copy(), pr.copy(), perr.copy()
    powned = list(powned)
    for _ in range(swaps):
        w = int(np.argmax(perr))
        kids = np.nonzero(parent == w)[0]
        others = np.argsort(np.sum((pc - pc[w]) ** 2, axis=1))[1:4]
        improved = False
        far = sorted(kids, key=lambda j: -float(np.sum((child_c[j] - pc[w]) ** 2)))
        for j in far:
            for i in others:
                mine = np.nonzero(parent == i)[0]
                trial = parent.copy()
                trial[j] = i
                if mine.shape[0] >= branching:  # full: swap with i's child nearest to w
                    back = mine[int(np.argmin(np.sum((child_c[mine] - pc[w]) ** 2, axis=1)))]
                    trial[back] = w
                if not np.any(trial == w):
                    continue
                fitted = []
                for parent_id in (w, i):
                    members = np.concatenate([child_owned[t]
                                              for t in np.nonzero(trial == parent_id)[0]])
                    fitted.append((members,) + optimise_center(
                        ctx.q, ctx.g, ctx.fine_dirs, ctx.points, members,
                        np.ascontiguousarray(pc[parent_id]), 2 * o.refit_evals, o.tie))
                if max(fitted[0][3], fitted[1][3]) < perr[w]:
                    for parent_id, (members, c, r, e) in zip((w, i), fitted):
                        pc[parent_id], pr[parent_id], perr[parent_id] = c, r, e
                        powned[parent_id] = members
                    parent = trial
                    improved = True
                    break
            if improved:
                break
        if not improved:
            break
    return pc, pr, powned, perr, parent


def close_gaps(ctx: Context, vertices: np.ndarray, faces: np.ndarray, centers: np.ndarray,
               radii: np.ndarray, owned: List[np.ndarray], min_edge: float, rounds: int = 1,
               max_points: int = 20000):
    """Make a level cover the continuous surface between its cover points.

    The uncovered pieces of the triangles (:func:`cover.coverage_gaps`) become extra points
    of the sphere that needs the least growth to hold them, and that sphere's centre is
    optimised again -- cheaper in error than growing the radius alone. Returns new centres
    and radii; the caller still certifies (tiny gaps may remain).
    """
    o = ctx.options
    centers = np.array(centers, dtype=np.float64)
    radii = np.array(radii, dtype=np.float64)
    owned = list(owned)
    points = ctx.points
    for _ in range(rounds):
        gap_at, gap_sphere, count = coverage_gaps(vertices, faces, centers, radii, min_edge,
                                                  max_points)
        if count == 0:
            break
        base = points.shape[0]
        points = np.concatenate([points, gap_at])
        for s in np.unique(gap_sphere):
            members = np.concatenate([owned[s], base + np.nonzero(gap_sphere == s)[0]])
            c, r, _ = optimise_center(ctx.q, ctx.g, ctx.fine_dirs, points, members,
                                      np.ascontiguousarray(centers[s]), o.refit_evals, o.tie)
            centers[s], radii[s], owned[s] = c, r, members
    return centers, radii


# --------------------------------------------------------------------------------------------
# driver


class MedialLevels(NamedTuple):
    """Per-level results, root first.

    centers, radii: lists of (S_l, 3) / (S_l,) arrays, metres. parents: list of (S_l,) int64
    (index in the level above; -1 for the root). owned: list (per level) of lists of cover
    point index arrays. errors: list of (S_l,) builder errors, metres. budgets: per level the
    error budget of its stand-alone cover (metres; nan for the root).
    """

    centers: list
    radii: list
    parents: list
    owned: list
    errors: list
    budgets: list


def _candidate_key(cand: Candidates) -> np.ndarray:
    """Return a deterministic pseudo-random key per candidate (from its coordinates)."""
    c = cand.centers
    return np.mod(np.abs(c[:, 0] * 7.123e5 + c[:, 1] * 3.717e5 + c[:, 2] * 1.913e5), 1.0)


def solve_level(ctx: Context, cand: Candidates, samples: np.ndarray, limit: int,
                start_budget: float = 0.0):
    """Cover the whole surface with at most ``limit`` spheres (the configured reduction).

    Levels of fewer spheres are selected on a subset of the points (their spheres are big:
    thousands of points each) and of the candidates; the refit uses every point. Returns
    centres, radii, owned lists, errors, budget, grown candidates and samples.
    """
    o = ctx.options
    n = ctx.points.shape[0]
    all_ids = np.arange(n, dtype=np.int64)
    share = min(1.0, limit / 512.0)
    select_n = max(o.level_points, int(n * share))
    select_ids = all_ids if select_n >= n else np.sort(np.argsort(ctx.key)[:select_n])
    use = cand
    if limit < 512:  # big spheres: a subset of the candidates, tabulated to larger radii
        pick = np.sort(np.argsort(_candidate_key(cand))[:o.level_candidates])
        use = make_candidates(ctx, cand.centers[pick], cand.medial_radius[pick], 1.0)
    cover, grown, samples = adaptive_cover(ctx, use, samples, select_ids, limit, start_budget)
    if use is cand:
        cand = grown
    use = grown   # the candidates this level selected from, refined
    results = []
    if o.reduction in ('expand', 'best'):
        c, r, owned, err = refit_level(ctx, all_ids, cover.centers, cover.radii,
                                       o.refit_rounds)
        results.append(split_worst(ctx, cand, c, r, owned, err, limit))
    if o.reduction in ('merge', 'burst', 'best'):
        # a finer cover (three times the budget) to reduce from
        fine = expand_cover(ctx, use, select_ids, min(3 * limit, n), 0.5 * cover.budget)
        fc, fowned = _greedy_partition(ctx, fine.centers, fine.radii)
        for name, reduce in (('merge', merge_reduce), ('burst', burst_reduce)):
            if o.reduction not in (name, 'best'):
                continue
            rc, rowned = reduce(ctx, fc, fowned, limit)
            if len(rowned) > limit:  # separate pieces left over: this reduction failed
                continue
            rr = np.asarray([_cover_radius(ctx.points, m, x[0], x[1], x[2])
                             for x, m in zip(rc, rowned)])
            c, r, owned, err = refit_level(ctx, all_ids, rc, rr, o.refit_rounds)
            results.append(split_worst(ctx, cand, c, r, owned, err, limit))
    if not results:  # merge or burst alone failed: fall back to expand
        c, r, owned, err = refit_level(ctx, all_ids, cover.centers, cover.radii,
                                       o.refit_rounds)
        results.append(split_worst(ctx, cand, c, r, owned, err, limit))
    c, r, owned, err = min(results, key=lambda t: (float(np.max(t[3])), float(np.mean(t[3]))))
    return c, r, owned, err, cover.budget, cand, samples


def medial_levels(ctx: Context, branching: int, depth: int, budgets=None,
                  surface=None) -> MedialLevels:
    """Build every level of the tree (see the module docstring).

    budgets: spheres allowed per level 1..depth (default branching ** level); each must fit
    under the level above (<= branching x the previous budget). surface: optional
    (vertices, faces, min_edge) -- then every level is refitted to close the gaps between
    its cover points (:func:`close_gaps`).
    """
    o = ctx.options
    n = ctx.points.shape[0]
    samples = np.sort(np.argsort(ctx.key)[:min(o.initial_samples, n)])
    centers, medial = inner_poles(ctx.q, ctx.points[samples])
    cand = make_candidates(ctx, centers, medial)
    solved = []
    budget = 0.0
    if budgets is None:
        budgets = [branching ** level for level in range(1, depth + 1)]
    for level in range(depth, 0, -1):
        c, r, owned, err, budget, cand, samples = solve_level(ctx, cand, samples,
                                                              budgets[level - 1], 2.0 * budget)
        solved.append([c, r, owned, err, budget])
    solved.reverse()    # solved[l - 1] is level l
    # link bottom-up: children keep their spheres, parents are refitted to their children
    parents = [None] * (depth + 1)
    for level in range(depth, 1, -1):
        child_c, _, child_owned, _, _ = solved[level - 1]
        pc, pr, powned, perr, budget = solved[level - 2]
        need = -(-child_c.shape[0] // branching)
        if pc.shape[0] < need:  # the level above came out smaller: make room
            pc, pr, powned, perr = split_worst(ctx, cand, pc, pr, powned, perr, need, True)
            if pc.shape[0] < need:
                raise RuntimeError(f'{child_c.shape[0]} spheres on level {level} need '
                                   f'{need} parents, level {level - 1} has {pc.shape[0]}')
        weights = np.array([len(v) for v in child_owned], dtype=np.float64)
        seeds = [(pc, pr)]
        k = pc.shape[0]
        seeds.append((_split_seeds(child_c, weights, k), np.zeros(k)))
        if k <= 16:  # few parents: cheap to try more starts
            rng = np.random.default_rng(level)
            for _ in range(o.link_restarts):
                pick = rng.choice(child_c.shape[0], size=k, replace=False)
                seeds.append((child_c[pick].copy(), np.zeros(k)))
        pc, pr, powned, perr, parent = link_level(ctx, seeds, child_c, child_owned, branching,
                                                  o.link_rounds, o.link_swaps)
        solved[level - 2] = [pc, pr, powned, perr, budget]
        parents[level] = parent
    all_ids = np.arange(n, dtype=np.int64)
    c0, r0 = enclosing_sphere(ctx.points, all_ids, ctx.key)
    c0, r0, e0 = optimise_center(ctx.q, ctx.g, ctx.fine_dirs, ctx.points, all_ids, c0,
                                 2 * o.refit_evals, o.tie)
    parents[0] = np.full(1, -1, dtype=np.int64)
    parents[1] = np.zeros(solved[0][0].shape[0], dtype=np.int64) if depth else None
    if surface is not None:
        vertices, faces, min_edge = surface
        for entry in solved:
            entry[0], entry[1] = close_gaps(ctx, vertices, faces, entry[0], entry[1], entry[2],
                                            min_edge)
    return MedialLevels([c0[None]] + [s[0] for s in solved],
                        [np.array([r0])] + [s[1] for s in solved],
                        parents[:depth + 1],
                        [[all_ids]] + [s[2] for s in solved],
                        [np.array([e0])] + [s[3] for s in solved],
                        [float('nan')] + [s[4] for s in solved])
