"""Expand: a level solved on its own as a set cover at an error budget.

Each candidate grows to the radius its error table allows at budget e; a lazy greedy set cover
picks candidates until every cover point is held; e is bisected to the smallest budget that
needs no more spheres than allowed. Adaptive rounds add Voronoi samples where points are hard to
cover (see :mod:`medial`).
"""

import heapq
from typing import NamedTuple

from dftc_ros.core.spheretree.medial_axis import Candidates, Context, ensure_tables, \
    FIRST_BUDGET, inner_poles, join_candidates, make_candidates, radius_for_budget, \
    row_radius_for_budget
from numba import njit
import numpy as np
from scipy.spatial import cKDTree


@njit(cache=True)
def lazy_greedy_ranges(first, last, members, n, limit):
    """Greedy set cover of n points by candidate c's points ``members[first[c]:last[c]]``.

    Lazy evaluation: gains only shrink, so a popped candidate whose recomputed gain still
    beats the next one is taken. Returns (chosen (limit,) padded with -1, count); count is
    limit + 1 when more sets are needed or some point is in no set.
    """
    covered = np.zeros(n, dtype=np.bool_)
    k = first.shape[0]
    heap = [(-(last[c] - first[c]), c) for c in range(k) if last[c] > first[c]]
    heapq.heapify(heap)   # (empty sets could never be picked: they are left out)
    chosen = np.full(limit, -1, dtype=np.int64)
    count = 0
    left = n
    while left > 0 and len(heap) > 0:
        item = heapq.heappop(heap)
        c = item[1]
        gain = 0
        for t in range(first[c], last[c]):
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
        for t in range(first[c], last[c]):
            if not covered[members[t]]:
                covered[members[t]] = True
                left -= 1
    if left > 0:
        return chosen, limit + 1
    return chosen, count


@njit(cache=True)
def lazy_greedy_cover(start, members, n, limit):
    """Greedy set cover of n points by candidate lists (CSR ``start`` / ``members``).

    See :func:`lazy_greedy_ranges` (candidate c holds ``members[start[c]:start[c + 1]]``).
    """
    return lazy_greedy_ranges(start[:-1], start[1:], members, n, limit)


@njit(cache=True)
def member_distances(points, centers, start, members):
    """Squared distance of every listed point to its candidate's centre (CSR lists)."""
    d2 = np.empty(members.shape[0])
    for c in range(start.shape[0] - 1):
        for t in range(start[c], start[c + 1]):
            p = members[t]
            dx = points[p, 0] - centers[c, 0]
            dy = points[p, 1] - centers[c, 1]
            dz = points[p, 2] - centers[c, 2]
            d2[t] = dx * dx + dy * dy + dz * dz
    return d2


@njit(cache=True)
def filter_members(start, members, d2, radii):
    """CSR lists of the listed points within radii[c] of their centre (r <= 0: none).

    A ball inside a stored bigger one holds exactly the stored points passing this test,
    in the same order -- the lists :func:`ball_members` would return, without walking the
    grid again.
    """
    k = start.shape[0] - 1
    out_start = np.zeros(k + 1, dtype=np.int64)
    out = np.empty(members.shape[0], dtype=np.int64)
    count = 0
    for c in range(k):
        r = radii[c]
        if r > 0.0:
            r2 = r * r
            for t in range(start[c], start[c + 1]):
                if d2[t] <= r2:
                    out[count] = members[t]
                    count += 1
        out_start[c + 1] = count
    return out_start, out[:count]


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


@njit(cache=True)
def radius_for_budget_rows(radii, errors, rows, budget, out):
    """:func:`radius_for_budget` of the table rows ``rows`` only (out[i] for row rows[i])."""
    for i in range(rows.shape[0]):
        out[i] = row_radius_for_budget(radii, errors, rows[i], budget)


def expand_cover(ctx: Context, cand: Candidates, point_ids: np.ndarray, limit: int,
                 start_budget: float = 0.0, steps: int = -1, rows=None) -> CoverResult:
    """Smallest error budget whose greedy cover of ``point_ids`` needs <= limit spheres.

    The budget is bracketed upwards from ``start_budget`` (default 0.2 % of the extent) by
    doubling -- cheap, since memberships grow with the budget -- then bisected ``steps``
    times (default: options.bisect_steps). hard_points: the points (indices into
    ctx.points) that no candidate covers within budget / error_reduction, where the medial
    approximation should be refined. rows: optional candidate indices to select from (the
    tables are read in place; the result is that of the candidates ``cand[rows]``).
    """
    o = ctx.options
    steps = o.bisect_steps if steps < 0 else steps
    centres = cand.centers if rows is None else np.ascontiguousarray(cand.centers[rows])
    rows = None if rows is None else np.ascontiguousarray(rows, dtype=np.int64)
    pts = ctx.points[point_ids]
    n = pts.shape[0]
    # about one cell per ball radius: few points (a sphere being split) get coarse cells,
    # so a big ball does not walk thousands of empty ones
    cells = point_cells(pts, int(np.clip(0.8 * np.cbrt(n), 6, 48)))
    cells_points = np.ascontiguousarray(pts)
    radii = np.empty(centres.shape[0])

    stored = []   # memberships at the smallest feasible budget so far, with distances

    def attempt(budget):
        ensure_tables(ctx, cand, rows, budget)
        if rows is None:
            radius_for_budget(cand.table_r, cand.table_e, budget, radii)
        else:
            radius_for_budget_rows(cand.table_r, cand.table_e, rows, budget, radii)
        if stored and budget <= stored[0][0]:
            # every ball is inside the stored one: filter its points, no new ball query
            _, big_start, big_members, d2, outer = stored[0]
            start, members = filter_members(big_start, big_members, d2,
                                            np.minimum(radii, outer))
        else:
            start, members = _memberships(cells, centres, radii)
        chosen, count = lazy_greedy_cover(start, members, n, limit)
        if count <= limit and not (stored and budget <= stored[0][0]):
            d2 = member_distances(cells_points, centres, start, members)
            stored[:] = [(budget, start, members, d2, radii.copy())]
        return chosen, count, start, members

    def keep_only_reaching():
        """Drop the candidates that hold no point at the stored (feasible) budget.

        Every later attempt is at a budget at most the stored one, where their balls are
        inside the stored ones and so empty too: the greedy never saw them (empty sets are
        left out), and the survivors keep their order, so every choice is the same.
        """
        nonlocal centres, rows, radii
        budget_at, big_start, big_members, d2, outer = stored[0]
        keep = np.nonzero(big_start[1:] > big_start[:-1])[0]
        if keep.shape[0] == centres.shape[0]:
            return
        centres = np.ascontiguousarray(centres[keep])
        rows = keep if rows is None else np.ascontiguousarray(rows[keep])
        radii = np.empty(keep.shape[0])
        start = np.zeros(keep.shape[0] + 1, dtype=np.int64)
        start[1:] = np.cumsum(big_start[keep + 1] - big_start[keep])
        stored[:] = [(budget_at, start, big_members, d2, outer[keep])]

    budget = start_budget if start_budget > 0.0 else FIRST_BUDGET * ctx.extent
    lo = 0.0
    best = None
    for _ in range(40):
        chosen, count, _, _ = attempt(budget)
        if count <= limit:
            best = (centres[chosen[:count]].copy(), radii[chosen[:count]].copy(), budget)
            break
        lo = budget
        budget *= 2.0
    if best is None:
        raise RuntimeError('no candidate set covers the surface, even at huge error budgets')
    keep_only_reaching()
    hi = budget
    if lo == 0.0:
        lo = 0.5 * hi
        # the start was feasible: step down while it stays so
        for _ in range(20):
            chosen, count, _, _ = attempt(lo)
            if count > limit:
                break
            hi = lo
            best = (centres[chosen[:count]].copy(), radii[chosen[:count]].copy(), lo)
            lo *= 0.5
    for _ in range(steps):
        budget = np.sqrt(lo * hi)
        chosen, count, _, _ = attempt(budget)
        if count <= limit:
            hi = budget
            best = (centres[chosen[:count]].copy(), radii[chosen[:count]].copy(), budget)
        else:
            lo = budget
    best_centres, best_radii, budget = best
    _, _, _, members = attempt(budget / o.error_reduction)
    reached = np.zeros(n, dtype=bool)
    reached[members] = True
    return CoverResult(best_centres, best_radii, budget, point_ids[~reached])


def adaptive_cover(ctx: Context, cand: Candidates, samples: np.ndarray, point_ids: np.ndarray,
                   limit: int, start_budget: float = 0.0, known=None, memo=None):
    """:func:`expand_cover`, refining the medial axis where points are hard to cover.

    samples: (S,) indices of the cover points used as Voronoi samples so far. known:
    optional candidates tabulated before (another level's): a new pole at one of their
    centres takes its table row instead of a new one. memo: the dict :func:`inner_poles`
    keeps its signed distances in (across rounds and levels). Returns the cover, the grown
    candidate set and the grown sample set.
    """
    o = ctx.options
    result = expand_cover(ctx, cand, point_ids, limit, start_budget)
    tol = 1e-9 * ctx.extent
    for _ in range(o.adaptive_rounds):
        hard = result.hard_points
        if hard.size == 0:
            break
        # the cover points around the hard ones join the Voronoi samples
        reach = float(np.median(result.radii))
        gap, _ = cKDTree(ctx.points[hard]).query(ctx.points, k=1,
                                                 distance_upper_bound=np.nextafter(reach,
                                                                                   np.inf))
        near = np.nonzero(np.isfinite(gap))[0]
        new = np.setdiff1d(near, samples)
        if new.size == 0:
            break
        if new.size > o.adaptive_samples:
            new = new[np.argsort(ctx.key[new])[:o.adaptive_samples]]
        samples = np.union1d(samples, new)
        centers, medial = inner_poles(ctx.q, ctx.points[samples], samples, memo)
        fresh = _new_rows(cand.centers, centers, tol)
        if not np.any(fresh):
            break
        # this level's budgets stay near result.budget: errors far past it select nothing,
        # so the new rows stop at fresh_table_cap x the budget (a cheap table on smooth
        # shapes, whose budgets are tiny and whose refinements add thousands of poles)
        cap = min(o.fresh_table_cap * result.budget / ctx.extent, o.table_cap)
        cand = join_candidates(cand, _tabulate_or_reuse(ctx, known, centers[fresh],
                                                        medial[fresh], cap, tol))
        trial = expand_cover(ctx, cand, point_ids, limit, 0.5 * result.budget)
        if trial.budget >= result.budget:
            result = trial._replace(hard_points=np.zeros(0, dtype=np.int64))
            break
        result = trial
    return result, cand, samples


def _tabulate_or_reuse(ctx: Context, known, centers: np.ndarray, medial: np.ndarray,
                       cap: float, tol: float) -> Candidates:
    """Candidates at centres (C, 3): rows of ``known`` where a centre is one of theirs.

    The other centres get new tables (reach 0.25 of the extent, errors up to ``cap``).
    """
    if known is None or known.centers.shape[0] == 0:
        return make_candidates(ctx, centers, medial, 0.25, cap)
    d, at = cKDTree(known.centers).query(centers, k=1)
    old = d <= tol
    if not np.any(old):
        return make_candidates(ctx, centers, medial, 0.25, cap)
    made = make_candidates(ctx, centers[~old], medial[~old], 0.25, cap)
    out = [np.empty((centers.shape[0],) + a.shape[1:]) for a in made]
    for mine, theirs in zip(out, made):
        mine[~old] = theirs
    for mine, theirs in zip(out, known):
        mine[old] = theirs[at[old]]
    return Candidates(*(np.ascontiguousarray(a) for a in out))


def _new_rows(old: np.ndarray, new: np.ndarray, tol: float) -> np.ndarray:
    """(len(new),) bool: rows of new with no row of old within tol."""
    if old.shape[0] == 0:
        return np.ones(new.shape[0], dtype=bool)
    d, _ = cKDTree(old).query(new, k=1)
    return d > tol
