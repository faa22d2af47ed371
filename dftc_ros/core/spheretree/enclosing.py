"""Smallest enclosing spheres of point sets (Welzl's algorithm, iterative form).

The move-to-front recursion of Welzl (1991) is unrolled into four nested loops (the 3-D form of
the loops in de Berg et al., Computational Geometry, Sec. 4.7). The points are visited in the
order of a caller-provided random key so the expected time is linear. Degenerate supports
(coplanar or collinear boundary points) fall back to the best smaller support; the returned
radius is always recomputed as the largest distance to the centre, so the sphere covers every
point even then (it may be slightly larger than minimal).
"""

from numba import njit
import numpy as np

_REL_TOL = 1e-12


@njit(cache=True)
def _ball2(a, b):
    c = 0.5 * (a + b)
    return c, np.sqrt(np.sum((a - c) ** 2))


@njit(cache=True)
def _ball3(a, b, c):
    ab = b - a
    ac = c - a
    n = np.cross(ab, ac)
    nn = np.sum(n * n)
    scale = max(np.sum(ab * ab), np.sum(ac * ac))
    if nn <= 1e-20 * scale * scale:  # collinear: the farthest pair decides
        best_c, best_r = _ball2(a, b)
        for u, v in ((a, c), (b, c)):
            cc, rr = _ball2(u, v)
            if rr > best_r:
                best_c, best_r = cc, rr
        return best_c, best_r
    offset = (np.sum(ac * ac) * np.cross(n, ab) + np.sum(ab * ab) * np.cross(ac, n)) / (2 * nn)
    centre = a + offset
    return centre, np.sqrt(np.sum(offset * offset))


@njit(cache=True)
def _ball4(a, b, c, d):
    m = np.empty((3, 3))
    rhs = np.empty(3)
    for row, p in enumerate((b, c, d)):
        m[row] = 2.0 * (p - a)
        rhs[row] = np.sum(p * p) - np.sum(a * a)
    det = np.linalg.det(m)
    scale = max(np.sum((b - a) ** 2), np.sum((c - a) ** 2), np.sum((d - a) ** 2))
    if abs(det) <= 1e-14 * scale ** 1.5:  # coplanar: best 3-point ball holding all four
        best_c = a.copy()
        best_r = np.inf
        pts = (a, b, c, d)
        for i in range(4):
            for j in range(i + 1, 4):
                for k in range(j + 1, 5):
                    if k == 4:
                        cc, rr = _ball2(pts[i], pts[j])
                    else:
                        cc, rr = _ball3(pts[i], pts[j], pts[k])
                    ok = True
                    for p in pts:
                        if np.sqrt(np.sum((p - cc) ** 2)) > rr * (1 + 1e-9) + 1e-15:
                            ok = False
                    if ok and rr < best_r:
                        best_c, best_r = cc, rr
        return best_c, best_r
    centre = np.linalg.solve(m, rhs)
    return centre, np.sqrt(np.sum((a - centre) ** 2))


@njit(cache=True, inline='always')
def _outside(p, c, r):
    return np.sqrt(np.sum((p - c) ** 2)) > r * (1.0 + _REL_TOL) + 1e-300


@njit(cache=True)
def enclosing_sphere(points, index, key):
    """Smallest sphere around ``points[index]``.

    points: (P, 3) float64, metres. index: (n,) int64, n >= 1. key: (P,) float64 random keys
    fixing the visiting order (any permutation is correct; a random one is fast).
    Returns centre (3,) float64 and radius float64, metres.
    """
    n = index.shape[0]
    order = index[np.argsort(key[index])]
    pts = points[order]
    c = pts[0].copy()
    r = 0.0
    for i in range(1, n):
        if not _outside(pts[i], c, r):
            continue
        c, r = _ball2(pts[i], pts[0])
        for j in range(1, i):
            if not _outside(pts[j], c, r):
                continue
            c, r = _ball2(pts[i], pts[j])
            for k in range(j):
                if not _outside(pts[k], c, r):
                    continue
                c, r = _ball3(pts[i], pts[j], pts[k])
                for m in range(k):
                    if not _outside(pts[m], c, r):
                        continue
                    c, r = _ball4(pts[i], pts[j], pts[k], pts[m])
    r = 0.0
    for i in range(n):
        r = max(r, np.sqrt(np.sum((pts[i] - c) ** 2)))
    return c, r
