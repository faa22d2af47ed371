"""Bradshaw's merge and burst: reduce a finer cover to a level's sphere budget.

Part of the adaptive medial-axis builder (see :mod:`medial`).
"""

import heapq
from typing import List, Tuple

from dftc_ros.core.spheretree.distance_field import grid_sphere_error
from dftc_ros.core.spheretree.enclosing import enclosing_sphere
from dftc_ros.core.spheretree.medial_axis import Context
from dftc_ros.core.spheretree.medial_refit import _cover_radius
import numpy as np
from scipy.spatial import cKDTree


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
