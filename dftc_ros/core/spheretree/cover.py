"""Certify that a set of spheres covers every point of a triangle surface, fixing gaps.

A triangle lies inside a sphere when its three corners do (spheres are convex). Each face is
split recursively into four until every piece lies inside one sphere; a piece that is still
uncovered when its longest edge is below ``min_edge`` is closed by growing the sphere that
needs the least growth to hold its corners. So on return the union of the spheres contains the
whole surface -- not only sample points -- and no radius grew more than the true gap plus
``min_edge``.
"""

from typing import NamedTuple

from numba import njit
import numpy as np

STACK_PIECES = 256


class CoverReport(NamedTuple):
    """What a certification did: pieces tested, gaps closed, largest growth (metres)."""

    pieces: int
    fixes: int
    max_growth: float


@njit(cache=True)
def _candidate_spheres(corners, centers, radii):
    """CSR lists of the spheres that can touch each face (bounding-sphere overlap).

    A face that no sphere touches gets its nearest sphere (by surface distance).
    """
    f = corners.shape[0]
    s = centers.shape[0]
    counts = np.zeros(f + 1, dtype=np.int64)
    mid = np.empty((f, 3))
    reach = np.empty(f)
    for t in range(f):
        for a in range(3):
            mid[t, a] = (corners[t, 0, a] + corners[t, 1, a] + corners[t, 2, a]) / 3.0
        far = 0.0
        for k in range(3):
            d = 0.0
            for a in range(3):
                d += (corners[t, k, a] - mid[t, a]) ** 2
            far = max(far, np.sqrt(d))
        reach[t] = far
    for phase in range(2):
        if phase == 1:
            for t in range(f):
                counts[t + 1] += counts[t]
            lists = np.empty(counts[f], dtype=np.int64)
        for t in range(f):
            n = 0
            nearest = 0
            nearest_gap = np.inf
            for k in range(s):
                if radii[k] < 0.0:
                    continue
                d = np.sqrt((centers[k, 0] - mid[t, 0]) ** 2 + (centers[k, 1] - mid[t, 1]) ** 2
                            + (centers[k, 2] - mid[t, 2]) ** 2)
                if d <= radii[k] + reach[t]:
                    if phase == 1:
                        lists[counts[t] + n] = k
                    n += 1
                if d - radii[k] < nearest_gap:
                    nearest_gap = d - radii[k]
                    nearest = k
            if n == 0:
                if phase == 1:
                    lists[counts[t]] = nearest
                n = 1
            if phase == 0:
                counts[t + 1] = n
    return counts, lists


@njit(cache=True, inline='always')
def _inside(p, c, r2):
    return (p[0] - c[0]) ** 2 + (p[1] - c[1]) ** 2 + (p[2] - c[2]) ** 2 <= r2


@njit(cache=True)
def certify_kernel(corners, centers, radii, min_edge, fix, gap_points, gap_sphere):
    """Subdivide every face until each piece is inside one sphere; grow radii if ``fix``.

    corners: (F, 3, 3) float64; centers (S, 3); radii (S,) float64, modified in place when
    fix. The first uncovered pieces are recorded in gap_points (G, 3) (centroid) and
    gap_sphere (G,) (the sphere that needs the least growth to hold the piece). Returns
    (pieces tested, uncovered pieces at min_edge, largest growth).
    """
    start, lists = _candidate_spheres(corners, centers, radii)
    stack = np.empty((STACK_PIECES, 3, 3))
    min_edge_sq = min_edge * min_edge
    pieces = 0
    gaps = 0
    max_growth = 0.0
    for t in range(corners.shape[0]):
        top = 0
        stack[0] = corners[t]
        top = 1
        while top > 0:
            top -= 1
            piece = stack[top].copy()
            pieces += 1
            covered = False
            for q in range(start[t], start[t + 1]):
                k = lists[q]
                r2 = radii[k] * radii[k]
                if (_inside(piece[0], centers[k], r2) and _inside(piece[1], centers[k], r2)
                        and _inside(piece[2], centers[k], r2)):
                    covered = True
                    break
            if covered:
                continue
            longest = 0.0
            for a in range(3):
                b = (a + 1) % 3
                longest = max(longest, (piece[a, 0] - piece[b, 0]) ** 2
                              + (piece[a, 1] - piece[b, 1]) ** 2
                              + (piece[a, 2] - piece[b, 2]) ** 2)
            if longest <= min_edge_sq or top + 4 > STACK_PIECES:
                gaps += 1
                best = -1
                best_need = np.inf
                for q in range(start[t], start[t + 1]):
                    k = lists[q]
                    need = 0.0
                    for a in range(3):
                        need = max(need, np.sqrt((piece[a, 0] - centers[k, 0]) ** 2
                                                 + (piece[a, 1] - centers[k, 1]) ** 2
                                                 + (piece[a, 2] - centers[k, 2]) ** 2))
                    if need - radii[k] < best_need:
                        best_need = need - radii[k]
                        best = k
                if gaps <= gap_points.shape[0]:
                    for a in range(3):
                        gap_points[gaps - 1, a] = (piece[0, a] + piece[1, a]
                                                   + piece[2, a]) / 3.0
                    gap_sphere[gaps - 1] = best
                grown = (radii[best] + best_need) * (1.0 + 1e-12) + 1e-300
                max_growth = max(max_growth, grown - radii[best])
                if fix:
                    radii[best] = grown
                continue
            m01 = 0.5 * (piece[0] + piece[1])
            m12 = 0.5 * (piece[1] + piece[2])
            m20 = 0.5 * (piece[2] + piece[0])
            stack[top, 0] = piece[0]
            stack[top, 1] = m01
            stack[top, 2] = m20
            stack[top + 1, 0] = m01
            stack[top + 1, 1] = piece[1]
            stack[top + 1, 2] = m12
            stack[top + 2, 0] = m20
            stack[top + 2, 1] = m12
            stack[top + 2, 2] = piece[2]
            stack[top + 3, 0] = m01
            stack[top + 3, 1] = m12
            stack[top + 3, 2] = m20
            top += 4
    return pieces, gaps, max_growth


def certify_cover(vertices: np.ndarray, faces: np.ndarray, centers: np.ndarray,
                  radii: np.ndarray, min_edge: float, fix: bool = True):
    """Make (fix=True) or check (fix=False) spheres cover the whole triangle surface.

    vertices: (N, 3) float, metres; faces: (F, 3) int; centers: (S, 3); radii: (S,), metres
    (negative = unused slot); min_edge: metres, the piece size at which a gap is closed.
    With fix=False the reported growth is what closing the gaps one at a time would take.
    Returns the new radii (S,) float64 and a :class:`CoverReport` (``fixes`` counts the
    uncovered pieces found; with fix=False they are left open).
    """
    corners = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[np.asarray(faces)])
    centers = np.ascontiguousarray(centers, dtype=np.float64).reshape(-1, 3)
    out = np.array(radii, dtype=np.float64).reshape(-1)
    if not min_edge > 0.0:
        raise ValueError(f'min_edge must be > 0, got {min_edge}')
    pieces, gaps, growth = certify_kernel(corners, centers, out, float(min_edge), bool(fix),
                                          np.empty((0, 3)), np.empty(0, dtype=np.int64))
    return out, CoverReport(int(pieces), int(gaps), float(growth))


def coverage_gaps(vertices: np.ndarray, faces: np.ndarray, centers: np.ndarray,
                  radii: np.ndarray, min_edge: float, limit: int = 200000):
    """Where the spheres leave the surface uncovered.

    Runs the certification on a copy of the radii, growing as it goes, and records every
    piece it had to close: centroids (G, 3), the sphere grown for each (G,) (at most
    ``limit`` recorded) and the total count. Growing as it goes keeps G near the number of
    gaps rather than the number of tiny pieces along every gap.
    """
    corners = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[np.asarray(faces)])
    centers = np.ascontiguousarray(centers, dtype=np.float64).reshape(-1, 3)
    work = np.array(radii, dtype=np.float64).reshape(-1)
    points = np.empty((limit, 3))
    sphere = np.empty(limit, dtype=np.int64)
    _, gaps, _ = certify_kernel(corners, centers, work, float(min_edge), True, points, sphere)
    kept = min(int(gaps), limit)
    return points[:kept].copy(), sphere[:kept].copy(), int(gaps)
