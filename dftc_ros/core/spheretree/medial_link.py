"""Linking levels: children to parents (at most ``branching`` each), parents refitted; gaps.

Part of the adaptive medial-axis builder (see :mod:`medial`).
"""

from typing import List, Tuple

from dftc_ros.core.spheretree.cover import coverage_gaps
from dftc_ros.core.spheretree.medial_axis import Context
from dftc_ros.core.spheretree.medial_refit import optimise_center
from numba import njit
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import ConvexHull, QhullError


@njit(cache=True)
def growth_matrix(points, child_start, child_members, parent_c, parent_r):
    """out[j, i] = distance from parent i's centre to child j's farthest point - r_i.

    child_start / child_members: CSR lists of each child's points (indices into points).
    """
    m = child_start.shape[0] - 1
    k = parent_c.shape[0]
    out = np.empty((m, k))
    for j in range(m):
        for i in range(k):
            far = 0.0
            for t in range(child_start[j], child_start[j + 1]):
                p = child_members[t]
                d = ((points[p, 0] - parent_c[i, 0]) ** 2 + (points[p, 1] - parent_c[i, 1]) ** 2
                     + (points[p, 2] - parent_c[i, 2]) ** 2)
                if d > far:
                    far = d
            out[j, i] = np.sqrt(far) - parent_r[i]
    return out


def hull_members(points: np.ndarray, members: np.ndarray) -> np.ndarray:
    """Return the members that are vertices of their convex hull (all of them if it is flat).

    The farthest member from any centre is a hull vertex, so cover radii and growths
    computed over these are those of all members.
    """
    if members.shape[0] <= 16:
        return members
    try:
        return members[np.sort(ConvexHull(points[members]).vertices)]
    except QhullError:   # flat or degenerate: keep every point
        return members


def _csr(lists: List[np.ndarray]):
    start = np.zeros(len(lists) + 1, dtype=np.int64)
    start[1:] = np.cumsum([v.shape[0] for v in lists])
    flat = np.concatenate(lists) if lists else np.zeros(0, dtype=np.int64)
    return start, np.ascontiguousarray(flat, dtype=np.int64)


def link_children(ctx: Context, parent_c: np.ndarray, parent_r: np.ndarray,
                  child_c: np.ndarray, child_owned: List[np.ndarray],
                  branching: int, child_lists=None) -> np.ndarray:
    """Give every child sphere to a parent, at most ``branching`` per parent.

    A capacitated assignment (each parent offers ``branching`` slots; Hungarian method) that
    minimises the sum over children of the squared growth the parent needs to cover the
    child's points (plus a small pull towards the nearest parent centre, so that children
    that need no growth still go to the parent around them). child_lists: optional CSR
    (start, members) of the children's points or of their hull vertices (the same growths).
    Returns (children,) int64.
    """
    m = child_c.shape[0]
    k = parent_c.shape[0]
    if m > k * branching:
        raise ValueError(f'{m} children do not fit into {k} parents of {branching} slots')
    start, flat = child_lists if child_lists is not None else _csr(child_owned)
    growth = growth_matrix(ctx.points, start, flat, np.ascontiguousarray(parent_c),
                           np.ascontiguousarray(parent_r))
    scale = max(float(np.median(parent_r)), 1e-12)
    pull = ((child_c[:, None, :] - parent_c[None, :, :]) ** 2).sum(axis=2)
    cost = (np.maximum(growth, 0.0) / scale) ** 2 + 1e-3 * pull / scale ** 2
    rows, cols = linear_sum_assignment(np.repeat(cost, branching, axis=1))
    parent = np.empty(m, dtype=np.int64)
    parent[rows] = cols // branching
    return parent


def fit_parents(ctx: Context, parent_c: np.ndarray, parent_r: np.ndarray, parent: np.ndarray,
                child_owned: List[np.ndarray], child_hulls=None):
    """Refit each parent to the union of its children's points.

    Parents without children keep their sphere (they may get children in a later round);
    their owned list is empty and their error -1. child_hulls: optional per child the hull
    vertices of its points (:func:`hull_members`; the same fit, fewer points to scan).
    Returns centres, radii, owned, errors.
    """
    o = ctx.options
    hulls = child_owned if child_hulls is None else child_hulls
    centers = parent_c.copy()
    radii = parent_r.copy()
    owned = [np.zeros(0, dtype=np.int64)] * parent_c.shape[0]
    err = np.full(parent_c.shape[0], -1.0)
    for i in np.unique(parent):
        kids = np.nonzero(parent == i)[0]
        members = np.concatenate([child_owned[j] for j in kids])
        scan = np.concatenate([hulls[j] for j in kids])
        c, r, e = optimise_center(ctx.q, ctx.g, ctx.fine_dirs, ctx.points, scan,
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
    hulls = [hull_members(ctx.points, v) for v in child_owned]
    lists = _csr(hulls)
    for pc, pr in seed_sets:
        for _ in range(max(1, rounds)):
            parent = link_children(ctx, pc, pr, child_c, child_owned, branching, lists)
            pc, pr, powned, perr = fit_parents(ctx, pc, pr, parent, child_owned, hulls)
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
                    kids = np.nonzero(trial == parent_id)[0]
                    members = np.concatenate([child_owned[t] for t in kids])
                    scan = np.concatenate([hulls[t] for t in kids])
                    fitted.append((members,) + optimise_center(
                        ctx.q, ctx.g, ctx.fine_dirs, ctx.points, scan,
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
