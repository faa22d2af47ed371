"""Refit: reassign cover points to spheres, move centres, spend unused budget by splitting.

Part of the adaptive medial-axis builder (see :mod:`medial`).
"""

import heapq

from dftc_ros.core.spheretree.distance_field import grid_sphere_error_bounded, \
    grid_sphere_error_refined
from dftc_ros.core.spheretree.enclosing import enclosing_sphere
from dftc_ros.core.spheretree.medial_axis import candidate_key, Candidates, Context, \
    REFINE_ROUNDS, REFINE_STEP
from dftc_ros.core.spheretree.medial_cover import expand_cover
from numba import njit
import numpy as np
from scipy.spatial import cKDTree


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
    (metres, builder estimate). A trial is scored only as far as it can still win
    (:func:`grid_sphere_error_bounded`, scanning from the current peak direction): the
    search takes the same steps as with every error in full (up to exact ties of the peak).
    """
    c = center.copy()
    r = _cover_radius(points, members, c[0], c[1], c[2])
    e, peak, _ = grid_sphere_error_bounded(q, g, directions, c[0], c[1], c[2], r, REFINE_STEP,
                                           REFINE_ROUNDS, 0, 0.0, np.inf)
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
                evals += 1
                extra = tie * rr
                if extra >= best:   # the error is >= 0: this trial cannot win
                    continue
                ee, at, stopped = grid_sphere_error_bounded(
                    q, g, directions, trial[0], trial[1], trial[2], rr, REFINE_STEP,
                    REFINE_ROUNDS, peak, extra, best)
                if not stopped and ee + extra < best:
                    best = ee + extra
                    c = trial
                    r = rr
                    e = ee
                    peak = at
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


# A split tries the candidates within 1.5 radii of the sphere. On smooth shapes every Voronoi
# pole lies near the middle: a sphere's ball query returned the whole pool (~32000 on the
# sphere and the blob, each split a cover problem of that size, hundreds of splits per leaf
# level). Levels of more than SPLIT_THIN_ABOVE spheres try a subset of SPLIT_CANDIDATES of
# them, picked by candidate key (uniform thinning). At default settings the biggest ball of
# bunny-5000, dragon-5000, the torus and the capsule held 6535: their trees (and the box's)
# are unchanged; the few splits of the top levels are cheap and keep every candidate.
SPLIT_CANDIDATES = 8000
SPLIT_THIN_ABOVE = 16


def thin_candidates(rows: np.ndarray, key: np.ndarray, cap: int) -> np.ndarray:
    """Return rows (candidate indices) as they are when <= cap, else the cap of smallest key.

    The kept rows are sorted (the candidates' order is kept).
    """
    if rows.shape[0] <= cap:
        return rows
    return np.sort(rows[np.argpartition(key[rows], cap - 1)[:cap]])


def split_worst(ctx: Context, cand: Candidates, centers, radii, owned, err, limit: int,
                force: bool = False):
    """Spend unused budget: split the worst spheres in two while both halves are better.

    Spheres are tried worst first, each once; the halves of a kept split are tried again, so
    the level fills its budget unless no sphere can be split for the better. With ``force`` every
    sphere may be tried (the biggest first) and a split is kept even if it is worse: the
    level must reach ``limit`` spheres to hold the level below. Levels of more than
    SPLIT_THIN_ABOVE spheres try at most SPLIT_CANDIDATES candidates per split (see there).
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
    key = candidate_key(cand.centers) if limit > SPLIT_THIN_ABOVE else None
    if force:
        order = [int(v) for v in np.argsort([-len(v) for v in owned])]
    else:   # worst first; the halves of a kept split queue again, so the budget fills up
        heap = [(-float(e), int(s)) for s, e in enumerate(err)]
        heapq.heapify(heap)
        order = heap
    while order:
        s = order.pop(0) if force else heapq.heappop(order)[1]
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
        near = np.asarray(cand_tree.query_ball_point(centers[s], 1.5 * radii[s]),
                          dtype=np.int64)
        if near.shape[0] < 2:
            continue
        if key is not None:
            near = thin_candidates(near, key, SPLIT_CANDIDATES)
        chosen = members
        if chosen.shape[0] > 800:
            chosen = np.sort(chosen[np.argsort(ctx.key[chosen])[:800]])
        try:
            # the candidates near the sphere, their tables read in place (no copy)
            cover = expand_cover(ctx, cand, chosen, 2, 0.25 * float(err[s]), 5, near)
        except RuntimeError:
            continue
        if cover.centers.shape[0] < 2:
            continue
        c2, r2, o2, e2 = refit_level(ctx, members, cover.centers, cover.radii, 1)
        if len(r2) < 2 or max(e2) >= err[s]:
            continue
        split(s, c2, r2, o2, e2)
        heapq.heappush(order, (-float(e2[0]), s))
        heapq.heappush(order, (-float(e2[1]), len(centers) - 1))
    return np.asarray(centers), np.asarray(radii), owned, np.asarray(err)
