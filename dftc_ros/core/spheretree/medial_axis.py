"""Medial candidates: inner Voronoi poles of surface samples and their error tables.

Part of the adaptive medial-axis builder (see :mod:`medial` for the vocabulary): the options
and context every step reads, the candidate centres with their medial radii, and per candidate
a table of sphere error against radius (so a budget maps to a radius without new samples).
"""

from typing import NamedTuple, Tuple

from dftc_ros.core.spheretree.distance_field import _signed_distance, DistanceGrid
from dftc_ros.core.spheretree.mesh_query import closest_point_query, MeshQuery, \
    winding_number
from numba import njit
import numpy as np
from scipy.spatial import Delaunay, QhullError

REDUCTIONS = ('expand', 'merge', 'burst', 'best')
REFINE_STEP = 0.15   # radians: first step of the local search for a sphere's error peak
REFINE_ROUNDS = 4
FIRST_BUDGET = 2e-3   # of the extent: where a level's budget search starts by default


class MedialOptions(NamedTuple):
    """Knobs of the medial builder (documented on :class:`build.TreeParams`).

    table_cap: leaf error tables stop at this error (fraction of the extent; inf = never).
    upper_table_cap: the same for the upper levels' tables (radii up to the extent). The
    first column past the cap is still evaluated, so every budget below the cap maps to
    the same radius as with a full table read from the same grid nodes (the lazy grid
    answers from its coarse or fine nodes by what is filled already, so skipped samples can
    shift later values by interpolation differences); only spheres protruding by more than
    half the extent (far outside the distance grids, each sample an exact query) are
    skipped. A budget past the cap that no capped table can meet falls back to full tables.
    Measured on bunny/dragon (CPU, doc/meshes.md): 20 columns, cap 0.1, 5 bisection steps,
    1500 upper-level candidates with 12000 surface / 3000 medial samples and 2 adaptive
    rounds cost about 30 % less than these defaults and keep the leaf worst error below the
    toolkit's, but raise the level-2 worst error up to 2.4x on bunny-1500: not the default.
    fresh_table_cap: the tables of poles an adaptive round adds stop at this multiple of the
    level's current error budget (the round then searches budgets below it). The trees of
    the procedural shapes and their fits were unchanged by it; on smooth shapes (tiny
    budgets, thousands of new poles per round) it cut those tables about 4x.
    """

    reduction: str = 'expand'
    initial_samples: int = 4000
    adaptive_rounds: int = 3
    adaptive_samples: int = 4000
    fresh_table_cap: float = 8.0
    error_reduction: float = 2.0
    table_columns: int = 28
    table_cap: float = np.inf
    upper_table_cap: float = 0.5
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


def circumcenters(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Centres (T, 3) of the spheres through the four corners of each tetrahedron.

    Flat tetrahedra give non-finite or huge centres (callers drop them with a box test).
    """
    a = points[tets[:, 0]]
    u = points[tets[:, 1]] - a
    v = points[tets[:, 2]] - a
    w = points[tets[:, 3]] - a
    vw = np.cross(v, w)
    den = 2.0 * np.einsum('ij,ij->i', u, vw)
    num = (np.einsum('ij,ij->i', u, u)[:, None] * vw
           + np.einsum('ij,ij->i', v, v)[:, None] * np.cross(w, u)
           + np.einsum('ij,ij->i', w, w)[:, None] * np.cross(u, v))
    with np.errstate(divide='ignore', invalid='ignore'):
        return a + num / den[:, None]


@njit(cache=True)
def farthest_inside(q, centres, boxed, start, tets, sd, radius2):
    """Per sample, the first centre of its list (farthest first) that lies inside.

    start / tets: CSR lists of each sample's Voronoi vertices (Delaunay tetrahedra), sorted
    by distance descending. sd: (T,) signed distances, NaN until needed: +inf marks a
    vertex found outside (only its sign is needed, so no distance is computed), an inside
    vertex gets its exact negative distance -- searched within its circumradius
    (radius2, squared), which bounds it: the tetrahedron's corners are surface samples.
    Returns (S,) tetrahedron index or -1.
    """
    count = start.shape[0] - 1
    pole = np.full(count, -1, dtype=np.int64)
    for s in range(count):
        for t in range(start[s], start[s + 1]):
            k = tets[t]
            if not boxed[k]:
                continue
            if sd[k] != sd[k]:
                x = centres[k, 0]
                y = centres[k, 1]
                z = centres[k, 2]
                if winding_number(q, x, y, z) >= 1:
                    found = closest_point_query(q, x, y, z, radius2[k] * (1.0 + 1e-6) + 1e-300)
                    d2 = found[0]
                    if found[4] < 0:   # round-off put every triangle past the bound
                        d2 = closest_point_query(q, x, y, z, np.inf)[0]
                    sd[k] = -np.sqrt(d2)
                else:
                    sd[k] = np.inf
            if sd[k] < 0.0:
                pole[s] = k
                break
    return pole


_KEY = np.dtype([('low', '<i8'), ('high', '<i8')])


def _tet_keys(ids: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """One (low, high) key per tetrahedron from its corners' point ids (< 2**31, sorted)."""
    scale = np.int64(2 ** 31)
    corner = ids[tets]
    keys = np.empty(tets.shape[0], dtype=_KEY)
    keys['low'] = corner[:, 0] * scale + corner[:, 1]
    keys['high'] = corner[:, 2] * scale + corner[:, 3]
    return keys


def _recall(memo: dict, keys: np.ndarray, sd: np.ndarray) -> None:
    """Fill sd[t] from the memo's signed distances of tetrahedra with the same corners."""
    known = memo.get('keys')
    if known is None or known.shape[0] == 0:
        return
    at = np.minimum(np.searchsorted(known, keys), known.shape[0] - 1)
    same = known[at] == keys
    sd[same] = memo['sd'][at[same]]


def _remember(memo: dict, keys: np.ndarray, sd: np.ndarray) -> None:
    """Add the signed distances computed now (not NaN) to the memo, sorted by key."""
    done = sd == sd
    keys = np.concatenate([memo.get('keys', np.zeros(0, dtype=_KEY)), keys[done]])
    values = np.concatenate([memo.get('sd', np.zeros(0)), sd[done]])
    keys, first = np.unique(keys, return_index=True)
    memo['keys'] = keys
    memo['sd'] = values[first]


def inner_poles(q: MeshQuery, samples: np.ndarray, ids=None, memo=None,
                wanted=None) -> Tuple[np.ndarray, np.ndarray]:
    """Inner Voronoi poles of surface samples (S, 3): centres (C, 3) and medial radii (C,).

    The Voronoi vertices of a sample's cell are the circumcentres of the Delaunay
    tetrahedra around it, all as far from the sample as the tetrahedron's circumradius; the
    pole is the farthest one inside the object (exact signed distances are taken only of
    the vertices examined, farthest first). Samples whose cell has no vertex inside
    contribute nothing; poles shared by several samples appear once. Each tetrahedron's
    corners are taken in sample order, so its circumcentre is a function of its four
    samples alone. ids: optional (S,) increasing point ids of the samples, with memo (a
    dict kept across calls): the signed distance of a tetrahedron with the same four
    samples as one examined before is read from the memo, not computed again (adaptive
    rounds add samples locally: most tetrahedra persist). The result is the same.
    wanted: optional (S,) bool, the samples whose poles are returned (all samples still
    shape the Voronoi diagram); the others are not examined.
    """
    if samples.shape[0] < 5:
        return np.zeros((0, 3)), np.zeros(0)
    try:
        tets = Delaunay(samples).simplices
    except QhullError:
        tets = Delaunay(samples, qhull_options='QJ Qbb Qc').simplices
    tets = np.ascontiguousarray(np.sort(tets, axis=1), dtype=np.int64)
    centres = circumcenters(samples, tets)
    lo = samples.min(axis=0)
    hi = samples.max(axis=0)
    boxed = np.all((centres >= lo) & (centres <= hi), axis=1)   # outside the box: outside
    radius2 = np.sum((centres - samples[tets[:, 0]]) ** 2, axis=1)
    owner = tets.reshape(-1)
    tet_of = np.repeat(np.arange(tets.shape[0]), 4)
    if wanted is not None:   # the other samples' lists stay empty: no pole, nothing examined
        keep = np.asarray(wanted, dtype=bool)[owner]
        owner = owner[keep]
        tet_of = tet_of[keep]
    order = np.lexsort((-np.where(boxed, radius2, -1.0)[tet_of], owner))
    start = np.searchsorted(owner[order], np.arange(samples.shape[0] + 1))
    sd = np.full(tets.shape[0], np.nan)
    keys = None
    if memo is not None and ids is not None:
        keys = _tet_keys(np.asarray(ids, dtype=np.int64), tets)
        _recall(memo, keys, sd)
    pole = farthest_inside(q, np.ascontiguousarray(np.where(boxed[:, None], centres, 0.0)),
                           boxed, start, np.ascontiguousarray(tet_of[order]), sd, radius2)
    if keys is not None:
        _remember(memo, keys, sd)
    poles = np.unique(pole[pole >= 0])
    _, first = np.unique(centres[poles], axis=0, return_index=True)
    poles = poles[np.sort(first)]
    return np.ascontiguousarray(centres[poles]), -sd[poles]


# The grid's values are trilinear interpolants of exact signed distances, which are
# 1-Lipschitz: along each axis a cell's nodes differ by at most the spacing, so the interpolant
# changes by at most sqrt(3) x the distance moved. A table row moves each sample point of its
# sphere outwards by the radius increment, so a sample that was far below the row's running
# error cannot reach it for several columns: it is not looked up again until it could. (The
# bound holds within one grid; a sample passing from the coarse grid's answer to the fine
# one's can differ by their interpolation gap. The per-direction bound |u_x| + |u_y| + |u_z|
# was tried: tighter, and a test caught it missing such steps; with sqrt(3) the tables equal
# those of every sample looked up in that test.)
TABLE_LIPSCHITZ = np.sqrt(3.0) * (1.0 + 1e-9)


@njit(cache=True)
def _fill_row(q, g, directions, cx, cy, cz, radii, errors, c, j, running, cap, last_s,
              last_r):
    """Evaluate row c of a table from column j on while the error is within cap.

    radii[c] is filled already; running is the row's error before column j. The first
    column past the cap is still evaluated; the rest read +inf. last_s, last_r: (D,) scratch,
    the value of each direction's sample at the radius it was last looked up at (last_r < 0:
    never in this row). A sample whose bound last_s + TABLE_LIPSCHITZ * (r - last_r) is below
    the running error is skipped: it cannot raise the row's running maximum.
    """
    columns = radii.shape[1]
    count = directions.shape[0]
    for d in range(count):
        last_r[d] = -1.0
    fine = g.fine
    coarse = g.coarse
    frame = g.frame
    dims = g.dims
    while j < columns:
        if running > cap:
            errors[c, j] = np.inf
        else:
            r = radii[c, j]
            for d in range(count):
                if last_r[d] >= 0.0 and last_s[d] + TABLE_LIPSCHITZ * (r - last_r[d]) < running:
                    continue
                s = _signed_distance(q, g, fine, coarse, frame, dims,
                                     cx + r * directions[d, 0], cy + r * directions[d, 1],
                                     cz + r * directions[d, 2])
                last_s[d] = s
                last_r[d] = r
                if s > running:
                    running = s
            errors[c, j] = running
        j += 1


@njit(cache=True)
def error_table(q, g, directions, centers, medial, step_low, step_high, columns, cap):
    """Error of sphere (centre, r_j) for r_j = medial + step_low * ratio**j, j < columns.

    The increments grow geometrically from step_low to step_high (metres), so small spheres
    near the medial radius are resolved finely and upper-level sizes are still reached.
    Errors are made non-decreasing along j (each is the running maximum of the sampled
    spheres' errors up to j). Once the error passes ``cap`` (metres) the rest
    of the row is not evaluated and reads +inf (no budget up to cap selects those radii;
    :func:`extend_rows` evaluates more of it when a larger budget is asked).
    Returns radii and errors, (C, columns) each.
    """
    k = centers.shape[0]
    radii = np.empty((k, columns))
    errors = np.empty((k, columns))
    last_s = np.empty(directions.shape[0])
    last_r = np.empty(directions.shape[0])
    ratio = (step_high / step_low) ** (1.0 / max(columns - 1, 1))
    for c in range(k):
        step = step_low
        for j in range(columns):
            radii[c, j] = medial[c] + step
            step *= ratio
        _fill_row(q, g, directions, centers[c, 0], centers[c, 1], centers[c, 2], radii,
                  errors, c, 0, 0.0, cap, last_s, last_r)
    return radii, errors


@njit(cache=True)
def short_rows(errors, rows, every_row, budget):
    """Rows (all when every_row, else those listed) whose capped table stops within budget.

    A capped row is exact for budgets below its last evaluated error (the first past its
    cap); at or above it the skipped columns are needed.
    """
    count = errors.shape[0] if every_row else rows.shape[0]
    columns = errors.shape[1]
    out = np.empty(count, dtype=np.int64)
    found = 0
    for i in range(count):
        c = i if every_row else rows[i]
        if errors[c, columns - 1] != np.inf:
            continue
        j = 0   # the last evaluated column (column 0 always is): bisect for it
        past = columns - 1
        while past - j > 1:
            mid = (j + past) // 2
            if errors[c, mid] != np.inf:
                j = mid
            else:
                past = mid
        if errors[c, j] <= budget:
            out[found] = c
            found += 1
    return out[:found]


@njit(cache=True)
def extend_rows(q, g, directions, centers, radii, errors, rows, cap):
    """Evaluate the skipped columns of the listed table rows up to error ``cap`` (in place).

    The row then holds what :func:`error_table` with that cap would have computed.
    """
    columns = radii.shape[1]
    last_s = np.empty(directions.shape[0])
    last_r = np.empty(directions.shape[0])
    for i in range(rows.shape[0]):
        c = rows[i]
        j = 0
        while j < columns and errors[c, j] != np.inf:
            j += 1
        if j == columns:
            continue
        running = errors[c, j - 1] if j > 0 else 0.0
        _fill_row(q, g, directions, centers[c, 0], centers[c, 1], centers[c, 2], radii,
                  errors, c, j, running, cap, last_s, last_r)


@njit(cache=True, inline='always')
def row_radius_for_budget(radii, errors, c, budget):
    """Largest radius of table row c whose tabulated error is within budget.

    Linear between table columns; -1 when even the smallest tabulated radius is over budget.
    """
    columns = radii.shape[1]
    if errors[c, 0] > budget:
        return -1.0
    j = 0   # the last column within budget (rows are non-decreasing): bisect for it
    past = columns
    while past - j > 1:
        mid = (j + past) // 2
        if errors[c, mid] <= budget:
            j = mid
        else:
            past = mid
    if j + 1 == columns:
        return radii[c, j]
    e0 = errors[c, j]
    e1 = errors[c, j + 1]
    t = (budget - e0) / (e1 - e0) if e1 > e0 else 0.0
    return radii[c, j] + t * (radii[c, j + 1] - radii[c, j])


@njit(cache=True)
def radius_for_budget(radii, errors, budget, out):
    """out[c] = :func:`row_radius_for_budget` of every row c."""
    for c in range(radii.shape[0]):
        out[c] = row_radius_for_budget(radii, errors, c, budget)


def make_candidates(ctx: Context, centers: np.ndarray, medial: np.ndarray,
                    reach: float = 0.25, cap: float = -1.0) -> Candidates:
    """Tabulate the errors of candidate centres (C, 3) with medial radii (C,).

    Radii run from the medial radius + a quarter of the cover spacing to the medial radius +
    ``reach`` x the extent (small for the leaf levels, large for the top levels). Errors
    beyond ``cap`` x the extent are not evaluated (default: options.table_cap for the leaf
    tables, options.upper_table_cap for reach >= 1).
    """
    o = ctx.options
    if cap < 0.0:
        cap = o.table_cap if reach < 1.0 else o.upper_table_cap
    centers = np.ascontiguousarray(centers, dtype=np.float64).reshape(-1, 3)
    medial = np.ascontiguousarray(medial, dtype=np.float64).reshape(-1)
    r, e = error_table(ctx.q, ctx.g, ctx.coarse_dirs, centers, medial, 0.25 * ctx.spacing,
                       reach * ctx.extent, o.table_columns, cap * ctx.extent)
    return Candidates(centers, medial, r, e)


def ensure_tables(ctx: Context, cand: Candidates, rows, budget: float) -> None:
    """Extend in place the capped table rows (``rows``, or all) that stop within budget.

    They are evaluated on to fresh_table_cap x the budget, so every budget up to it reads
    the same radii as a full table would (tables start capped and grow as asked).
    """
    short = short_rows(cand.table_e, _NO_ROWS if rows is None else rows, rows is None,
                       budget)
    if short.shape[0]:
        extend_rows(ctx.q, ctx.g, ctx.coarse_dirs, cand.centers, cand.table_r, cand.table_e,
                    short, ctx.options.fresh_table_cap * budget)


_NO_ROWS = np.zeros(0, dtype=np.int64)


def candidate_key(centers: np.ndarray) -> np.ndarray:
    """Return a deterministic pseudo-random key in [0, 1) per centre (from its coordinates)."""
    c = centers
    return np.mod(np.abs(c[:, 0] * 7.123e5 + c[:, 1] * 3.717e5 + c[:, 2] * 1.913e5), 1.0)


def join_candidates(a: Candidates, b: Candidates) -> Candidates:
    """Concatenate two candidate sets."""
    return Candidates(*(np.concatenate([x, y]) for x, y in zip(a, b)))
