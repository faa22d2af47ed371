"""Triangle primitives of the exact dense contact: intersection and closest point.

- :func:`triangles_intersect`: an exact-in-intent triangle-triangle test (plane-interval test,
  with a 2-D test for coplanar triangles; touching counts as intersecting; zero-area triangles
  never intersect);
- :func:`closest_on_triangle`: the closest point of a triangle to a point and which feature
  (face, edge or corner) it lies on, for the pseudonormal inside test of
  :mod:`dftc_ros.core.collision.exact_contact`.

Points are 3-tuples of float64 (metres) so numba keeps them in registers; :func:`row3` reads
one from an (N, 3) array.
"""

from numba import njit
import numpy as np

# closest-feature codes of closest_on_triangle
FEATURE_FACE = 0
FEATURE_VERTEX = 1   # + corner (0, 1, 2) -> 1, 2, 3
FEATURE_EDGE = 4     # + edge (01, 12, 20) -> 4, 5, 6


# --------------------------------------------------------------------------------------------
# Small vector helpers on 3-tuples (kept in registers by numba).

@njit(cache=True, inline='always')
def sub3(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline='always')
def dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline='always')
def cross3(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline='always')
def row3(vertices, index):
    return (vertices[index, 0], vertices[index, 1], vertices[index, 2])


# --------------------------------------------------------------------------------------------
# Triangle-triangle intersection.

@njit(cache=True)
def _interval_on_line(p0, p1, p2, d0, d1, d2, line):
    """Return the (low, high) span along ``line`` of triangle p cut by the other plane.

    d0..d2 are the signed distances (snapped to 0 near the plane) of p's corners.
    """
    t0 = dot3(line, p0)
    t1 = dot3(line, p1)
    t2 = dot3(line, p2)
    low = np.inf
    high = -np.inf
    ts = (t0, t1, t2)
    ds = (d0, d1, d2)
    for i in range(3):
        j = (i + 1) % 3
        di = ds[i]
        dj = ds[j]
        if di == 0.0:
            low = min(low, ts[i])
            high = max(high, ts[i])
        if di * dj < 0.0:
            t = ts[i] + (ts[j] - ts[i]) * (di / (di - dj))
            low = min(low, t)
            high = max(high, t)
    return low, high


@njit(cache=True)
def _orient2(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def _segments_meet_2d(ax, ay, bx, by, cx, cy, dx, dy):
    o1 = _orient2(ax, ay, bx, by, cx, cy)
    o2 = _orient2(ax, ay, bx, by, dx, dy)
    o3 = _orient2(cx, cy, dx, dy, ax, ay)
    o4 = _orient2(cx, cy, dx, dy, bx, by)
    if o1 * o2 < 0.0 and o3 * o4 < 0.0:
        return True
    # touching or collinear: an endpoint on the other segment
    if o1 == 0.0 and min(ax, bx) <= cx <= max(ax, bx) and min(ay, by) <= cy <= max(ay, by):
        return True
    if o2 == 0.0 and min(ax, bx) <= dx <= max(ax, bx) and min(ay, by) <= dy <= max(ay, by):
        return True
    if o3 == 0.0 and min(cx, dx) <= ax <= max(cx, dx) and min(cy, dy) <= ay <= max(cy, dy):
        return True
    if o4 == 0.0 and min(cx, dx) <= bx <= max(cx, dx) and min(cy, dy) <= by <= max(cy, dy):
        return True
    return False


@njit(cache=True)
def _inside_2d(px, py, ax, ay, bx, by, cx, cy):
    o1 = _orient2(ax, ay, bx, by, px, py)
    o2 = _orient2(bx, by, cx, cy, px, py)
    o3 = _orient2(cx, cy, ax, ay, px, py)
    return (o1 >= 0.0 and o2 >= 0.0 and o3 >= 0.0) or (o1 <= 0.0 and o2 <= 0.0 and o3 <= 0.0)


@njit(cache=True)
def _coplanar_intersect(p0, p1, p2, q0, q1, q2, normal):
    # drop the dominant axis of the normal
    nx = abs(normal[0])
    ny = abs(normal[1])
    nz = abs(normal[2])
    if nx >= ny and nx >= nz:
        u, v = 1, 2
    elif ny >= nz:
        u, v = 0, 2
    else:
        u, v = 0, 1
    ps = (p0, p1, p2)
    qs = (q0, q1, q2)
    for i in range(3):
        a = ps[i]
        b = ps[(i + 1) % 3]
        for j in range(3):
            c = qs[j]
            d = qs[(j + 1) % 3]
            if _segments_meet_2d(a[u], a[v], b[u], b[v], c[u], c[v], d[u], d[v]):
                return True
    if _inside_2d(p0[u], p0[v], q0[u], q0[v], q1[u], q1[v], q2[u], q2[v]):
        return True
    return _inside_2d(q0[u], q0[v], p0[u], p0[v], p1[u], p1[v], p2[u], p2[v])


@njit(cache=True)
def triangles_intersect(p0, p1, p2, q0, q1, q2):
    """Return True when triangles p and q (corners as 3-tuples, metres) share a point.

    Signed distances to the other triangle's plane that are within 1e-12 of the largest
    coordinate difference (relative) are taken as zero.
    """
    n1 = cross3(sub3(p1, p0), sub3(p2, p0))
    n2 = cross3(sub3(q1, q0), sub3(q2, q0))
    len1 = np.sqrt(dot3(n1, n1))
    len2 = np.sqrt(dot3(n2, n2))
    if len1 == 0.0 or len2 == 0.0:
        return False
    scale = 0.0
    for c in (p0, p1, p2, q0, q1, q2):
        for k in range(3):
            scale = max(scale, abs(c[k] - p0[k]))
    dq0 = dot3(n1, sub3(q0, p0)) / len1
    dq1 = dot3(n1, sub3(q1, p0)) / len1
    dq2 = dot3(n1, sub3(q2, p0)) / len1
    tol = 1e-12 * scale
    dq0 = 0.0 if abs(dq0) <= tol else dq0
    dq1 = 0.0 if abs(dq1) <= tol else dq1
    dq2 = 0.0 if abs(dq2) <= tol else dq2
    if (dq0 > 0.0 and dq1 > 0.0 and dq2 > 0.0) or (dq0 < 0.0 and dq1 < 0.0 and dq2 < 0.0):
        return False
    if dq0 == 0.0 and dq1 == 0.0 and dq2 == 0.0:
        return _coplanar_intersect(p0, p1, p2, q0, q1, q2, n1)
    dp0 = dot3(n2, sub3(p0, q0)) / len2
    dp1 = dot3(n2, sub3(p1, q0)) / len2
    dp2 = dot3(n2, sub3(p2, q0)) / len2
    dp0 = 0.0 if abs(dp0) <= tol else dp0
    dp1 = 0.0 if abs(dp1) <= tol else dp1
    dp2 = 0.0 if abs(dp2) <= tol else dp2
    if (dp0 > 0.0 and dp1 > 0.0 and dp2 > 0.0) or (dp0 < 0.0 and dp1 < 0.0 and dp2 < 0.0):
        return False
    if dp0 == 0.0 and dp1 == 0.0 and dp2 == 0.0:
        return _coplanar_intersect(p0, p1, p2, q0, q1, q2, n1)
    line = cross3(n1, n2)
    low_p, high_p = _interval_on_line(p0, p1, p2, dp0, dp1, dp2, line)
    low_q, high_q = _interval_on_line(q0, q1, q2, dq0, dq1, dq2, line)
    return max(low_p, low_q) <= min(high_p, high_q)


# --------------------------------------------------------------------------------------------
# Closest points and the inside test.

@njit(cache=True)
def closest_on_triangle(p, a, b, c):
    """Return (closest point, feature code) of triangle abc to point p (3-tuples, metres).

    Feature codes: 0 face interior, 1 + i corner i, 4 + i edge (i, i + 1 mod 3).
    """
    ab = sub3(b, a)
    ac = sub3(c, a)
    ap = sub3(p, a)
    d1 = dot3(ab, ap)
    d2 = dot3(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return a, FEATURE_VERTEX
    bp = sub3(p, b)
    d3 = dot3(ab, bp)
    d4 = dot3(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return b, FEATURE_VERTEX + 1
    region_c = d1 * d4 - d3 * d2
    if region_c <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return (a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]), FEATURE_EDGE
    cp = sub3(p, c)
    d5 = dot3(ab, cp)
    d6 = dot3(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return c, FEATURE_VERTEX + 2
    region_b = d5 * d2 - d1 * d6
    if region_b <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return (a[0] + t * ac[0], a[1] + t * ac[1], a[2] + t * ac[2]), FEATURE_EDGE + 2
    region_a = d3 * d6 - d5 * d4
    if region_a <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        bc = sub3(c, b)
        return (b[0] + t * bc[0], b[1] + t * bc[1], b[2] + t * bc[2]), FEATURE_EDGE + 1
    total = region_a + region_b + region_c
    if total <= 0.0:  # zero-area triangle: fall back to a corner
        return a, FEATURE_VERTEX
    v = region_b / total
    w = region_c / total
    return (a[0] + v * ab[0] + w * ac[0], a[1] + v * ab[1] + w * ac[1],
            a[2] + v * ab[2] + w * ac[2]), FEATURE_FACE
