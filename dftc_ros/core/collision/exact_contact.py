"""Exact contact of two dense closed surfaces in the same state: the ground truth.

What the sphere answer is judged against (our own code; python-fcl is only an oracle in tests
and benchmarks):

- intersecting triangle pairs, found by a dual traversal of two AABB trees (one per surface)
  and an exact-in-intent triangle-triangle test (plane-interval test, with a 2-D test for
  coplanar triangles; touching counts as intersecting; zero-area triangles never intersect);
- penetration: for every dense vertex of one surface, whether it lies inside the other closed
  surface and how deep (the distance to that surface), from one closest-point query per vertex:
  the sign comes from the angle-weighted pseudonormal of the closest feature (face, edge or
  vertex; Baerentzen & Aanaes 2005), which is exact for closed, consistently oriented
  manifold surfaces.

The AABB tree (:class:`TriangleBvh`) is built once per surface by median splits of the
triangle centroids; for a deforming surface :meth:`ClosedSurface.update` refits the boxes
bottom-up (same topology) or rebuilds it.
"""

from typing import NamedTuple, Optional

from dftc_ros.core.errors import DftcError, MeshError
from dftc_ros.core.spheretree.mesh_query import build_triangle_tree
from numba import njit
import numpy as np

INDEX_DTYPE = np.int32

# closest-feature codes of closest_on_triangle
FEATURE_FACE = 0
FEATURE_VERTEX = 1   # + corner (0, 1, 2) -> 1, 2, 3
FEATURE_EDGE = 4     # + edge (01, 12, 20) -> 4, 5, 6


# --------------------------------------------------------------------------------------------
# Small vector helpers on 3-tuples (kept in registers by numba).

@njit(cache=True, inline='always')
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline='always')
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline='always')
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline='always')
def _point(vertices, index):
    return (vertices[index, 0], vertices[index, 1], vertices[index, 2])


# --------------------------------------------------------------------------------------------
# Triangle-triangle intersection.

@njit(cache=True)
def _interval_on_line(p0, p1, p2, d0, d1, d2, line):
    """Return the (low, high) span along ``line`` of triangle p cut by the other plane.

    d0..d2 are the signed distances (snapped to 0 near the plane) of p's corners.
    """
    t0 = _dot(line, p0)
    t1 = _dot(line, p1)
    t2 = _dot(line, p2)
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
    n1 = _cross(_sub(p1, p0), _sub(p2, p0))
    n2 = _cross(_sub(q1, q0), _sub(q2, q0))
    len1 = np.sqrt(_dot(n1, n1))
    len2 = np.sqrt(_dot(n2, n2))
    if len1 == 0.0 or len2 == 0.0:
        return False
    scale = 0.0
    for c in (p0, p1, p2, q0, q1, q2):
        for k in range(3):
            scale = max(scale, abs(c[k] - p0[k]))
    dq0 = _dot(n1, _sub(q0, p0)) / len1
    dq1 = _dot(n1, _sub(q1, p0)) / len1
    dq2 = _dot(n1, _sub(q2, p0)) / len1
    tol = 1e-12 * scale
    dq0 = 0.0 if abs(dq0) <= tol else dq0
    dq1 = 0.0 if abs(dq1) <= tol else dq1
    dq2 = 0.0 if abs(dq2) <= tol else dq2
    if (dq0 > 0.0 and dq1 > 0.0 and dq2 > 0.0) or (dq0 < 0.0 and dq1 < 0.0 and dq2 < 0.0):
        return False
    if dq0 == 0.0 and dq1 == 0.0 and dq2 == 0.0:
        return _coplanar_intersect(p0, p1, p2, q0, q1, q2, n1)
    dp0 = _dot(n2, _sub(p0, q0)) / len2
    dp1 = _dot(n2, _sub(p1, q0)) / len2
    dp2 = _dot(n2, _sub(p2, q0)) / len2
    dp0 = 0.0 if abs(dp0) <= tol else dp0
    dp1 = 0.0 if abs(dp1) <= tol else dp1
    dp2 = 0.0 if abs(dp2) <= tol else dp2
    if (dp0 > 0.0 and dp1 > 0.0 and dp2 > 0.0) or (dp0 < 0.0 and dp1 < 0.0 and dp2 < 0.0):
        return False
    if dp0 == 0.0 and dp1 == 0.0 and dp2 == 0.0:
        return _coplanar_intersect(p0, p1, p2, q0, q1, q2, n1)
    line = _cross(n1, n2)
    low_p, high_p = _interval_on_line(p0, p1, p2, dp0, dp1, dp2, line)
    low_q, high_q = _interval_on_line(q0, q1, q2, dq0, dq1, dq2, line)
    return max(low_p, low_q) <= min(high_p, high_q)


# --------------------------------------------------------------------------------------------
# AABB tree over triangles.

class TriangleBvh(NamedTuple):
    """AABB tree over the triangles of a surface (B nodes, node 0 the root).

    lower, upper: (B, 3) float64, metres -- node boxes.
    left, right: (B,) int32 -- children (children have larger indices), -1 at a leaf.
    start, count: (B,) int32 -- a leaf's triangles are order[start:start + count].
    order: (F,) int32 -- triangle indices grouped by leaf.
    depth: levels below the root.
    """

    lower: np.ndarray
    upper: np.ndarray
    left: np.ndarray
    right: np.ndarray
    start: np.ndarray
    count: np.ndarray
    order: np.ndarray
    depth: int


@njit(cache=True)
def _tree_depth(left, right):
    """Levels below the root of a tree whose children are numbered after their parent."""
    depth = np.zeros(left.shape[0], dtype=np.int64)
    for node in range(left.shape[0]):
        if left[node] >= 0:
            depth[left[node]] = depth[node] + 1
            depth[right[node]] = depth[node] + 1
    return depth.max()


@njit(cache=True, nogil=True)
def refit_bvh(vertices, faces, left, right, start, count, order, lower, upper):
    """Recompute every node box from the current vertices (children before parents).

    vertices: (N, 3) float64, metres; faces: (F, 3) int32; the rest as in TriangleBvh.
    """
    for node in range(left.shape[0] - 1, -1, -1):
        if left[node] < 0:
            for k in range(3):
                lower[node, k] = np.inf
                upper[node, k] = -np.inf
            for i in range(start[node], start[node] + count[node]):
                t = order[i]
                for c in range(3):
                    v = faces[t, c]
                    for k in range(3):
                        x = vertices[v, k]
                        if x < lower[node, k]:
                            lower[node, k] = x
                        if x > upper[node, k]:
                            upper[node, k] = x
        else:
            a = left[node]
            b = right[node]
            for k in range(3):
                lower[node, k] = min(lower[a, k], lower[b, k])
                upper[node, k] = max(upper[a, k], upper[b, k])


def build_bvh(vertices: np.ndarray, faces: np.ndarray, leaf_size: int = 4) -> TriangleBvh:
    """Build a :class:`TriangleBvh` by median splits of triangle centroids, then fit it.

    vertices: (N, 3) float64, metres; faces: (F, 3) int32; leaf_size: triangles per leaf.
    """
    if leaf_size < 1:
        raise DftcError(f'BVH leaf_size must be >= 1, got {leaf_size}')
    face_count = faces.shape[0]
    if face_count == 0:
        raise DftcError('cannot build a BVH over zero triangles')
    corners = vertices[faces]
    _, _, left, right, start, count, order = build_triangle_tree(
        np.ascontiguousarray(corners.mean(axis=1)), np.ascontiguousarray(corners.min(axis=1)),
        np.ascontiguousarray(corners.max(axis=1)), int(leaf_size))
    nodes = left.shape[0]
    bvh = TriangleBvh(np.empty((nodes, 3)), np.empty((nodes, 3)), left.astype(INDEX_DTYPE),
                      right.astype(INDEX_DTYPE), start.astype(INDEX_DTYPE),
                      count.astype(INDEX_DTYPE), order.astype(INDEX_DTYPE),
                      int(_tree_depth(left, right)))
    refit_bvh(vertices, faces, bvh.left, bvh.right, bvh.start, bvh.count, bvh.order,
              bvh.lower, bvh.upper)
    return bvh


# --------------------------------------------------------------------------------------------
# Dual traversal: intersecting triangle pairs.

@njit(cache=True, nogil=True)
def triangle_pairs_kernel(va, fa, lower_a, upper_a, left_a, right_a, start_a, count_a,
                          order_a, vb, fb, lower_b, upper_b, left_b, right_b, start_b,
                          count_b, order_b, stack, out):
    """Find all intersecting (triangle of a, triangle of b) pairs.

    va, vb: (N, 3) float64, metres; fa, fb: (F, 3) int32; the BVH arrays of each surface.
    stack: (D, 2) int64 scratch, D >= 2 (depth_a + depth_b) + 2.
    out: (C, 2) int32 -- the first C pairs found.

    Returns the number of pairs (may exceed C: call again with room for all).
    """
    found = 0
    top = 1
    stack[0, 0] = 0
    stack[0, 1] = 0
    while top > 0:
        top -= 1
        na = stack[top, 0]
        nb = stack[top, 1]
        if (lower_a[na, 0] > upper_b[nb, 0] or lower_b[nb, 0] > upper_a[na, 0]
                or lower_a[na, 1] > upper_b[nb, 1] or lower_b[nb, 1] > upper_a[na, 1]
                or lower_a[na, 2] > upper_b[nb, 2] or lower_b[nb, 2] > upper_a[na, 2]):
            continue
        leaf_a = left_a[na] < 0
        leaf_b = left_b[nb] < 0
        if leaf_a and leaf_b:
            for i in range(start_a[na], start_a[na] + count_a[na]):
                ta = order_a[i]
                p0 = _point(va, fa[ta, 0])
                p1 = _point(va, fa[ta, 1])
                p2 = _point(va, fa[ta, 2])
                for j in range(start_b[nb], start_b[nb] + count_b[nb]):
                    tb = order_b[j]
                    q0 = _point(vb, fb[tb, 0])
                    q1 = _point(vb, fb[tb, 1])
                    q2 = _point(vb, fb[tb, 2])
                    separated = False
                    for k in range(3):
                        if (max(p0[k], p1[k], p2[k]) < min(q0[k], q1[k], q2[k])
                                or max(q0[k], q1[k], q2[k]) < min(p0[k], p1[k], p2[k])):
                            separated = True
                    if separated:
                        continue
                    if triangles_intersect(p0, p1, p2, q0, q1, q2):
                        if found < out.shape[0]:
                            out[found, 0] = ta
                            out[found, 1] = tb
                        found += 1
            continue
        # descend the node with the larger box (or the one that is not a leaf)
        split_a = not leaf_a
        if split_a and not leaf_b:
            size_a = 0.0
            size_b = 0.0
            for k in range(3):
                size_a = max(size_a, upper_a[na, k] - lower_a[na, k])
                size_b = max(size_b, upper_b[nb, k] - lower_b[nb, k])
            split_a = size_a >= size_b
        if split_a:
            stack[top, 0] = left_a[na]
            stack[top, 1] = nb
            stack[top + 1, 0] = right_a[na]
            stack[top + 1, 1] = nb
        else:
            stack[top, 0] = na
            stack[top, 1] = left_b[nb]
            stack[top + 1, 0] = na
            stack[top + 1, 1] = right_b[nb]
        top += 2
    return found


# --------------------------------------------------------------------------------------------
# Closest points and the inside test.

@njit(cache=True)
def closest_on_triangle(p, a, b, c):
    """Return (closest point, feature code) of triangle abc to point p (3-tuples, metres).

    Feature codes: 0 face interior, 1 + i corner i, 4 + i edge (i, i + 1 mod 3).
    """
    ab = _sub(b, a)
    ac = _sub(c, a)
    ap = _sub(p, a)
    d1 = _dot(ab, ap)
    d2 = _dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return a, FEATURE_VERTEX
    bp = _sub(p, b)
    d3 = _dot(ab, bp)
    d4 = _dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return b, FEATURE_VERTEX + 1
    region_c = d1 * d4 - d3 * d2
    if region_c <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return (a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]), FEATURE_EDGE
    cp = _sub(p, c)
    d5 = _dot(ab, cp)
    d6 = _dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return c, FEATURE_VERTEX + 2
    region_b = d5 * d2 - d1 * d6
    if region_b <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return (a[0] + t * ac[0], a[1] + t * ac[1], a[2] + t * ac[2]), FEATURE_EDGE + 2
    region_a = d3 * d6 - d5 * d4
    if region_a <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        bc = _sub(c, b)
        return (b[0] + t * bc[0], b[1] + t * bc[1], b[2] + t * bc[2]), FEATURE_EDGE + 1
    total = region_a + region_b + region_c
    if total <= 0.0:  # zero-area triangle: fall back to a corner
        return a, FEATURE_VERTEX
    v = region_b / total
    w = region_c / total
    return (a[0] + v * ab[0] + w * ac[0], a[1] + v * ab[1] + w * ac[1],
            a[2] + v * ab[2] + w * ac[2]), FEATURE_FACE


@njit(cache=True, nogil=True)
def closest_points_kernel(points, vertices, faces, lower, upper, left, right, start, count,
                          order, face_normals, edge_normals, vertex_normals, only_in_box,
                          stack, distance, closest, face, inside):
    """Closest surface point and inside flag for every query point.

    points: (Q, 3) float64, metres. vertices (N, 3), faces (F, 3) int32 and the BVH arrays of
    a closed surface; face_normals (F, 3), edge_normals (F, 3, 3) (per face and local edge i,
    i + 1), vertex_normals (N, 3): angle-weighted pseudonormals (need not be unit).
    only_in_box: skip points outside the root box (distance = inf, face = -1, outside).
    stack: (D,) int64 scratch, D >= depth + 2.
    distance: (Q,) out, metres; closest: (Q, 3) out, metres; face: (Q,) int32 out;
    inside: (Q,) bool out.
    """
    for q in range(points.shape[0]):
        p = _point(points, q)
        distance[q] = np.inf
        face[q] = -1
        inside[q] = False
        closest[q, 0] = np.nan
        closest[q, 1] = np.nan
        closest[q, 2] = np.nan
        if only_in_box:
            outside = False
            for k in range(3):
                if p[k] < lower[0, k] or p[k] > upper[0, k]:
                    outside = True
            if outside:
                continue
        best = np.inf
        best_face = -1
        best_feature = 0
        best_point = p
        top = 1
        stack[0] = 0
        while top > 0:
            top -= 1
            node = stack[top]
            gap = 0.0
            for k in range(3):
                if p[k] < lower[node, k]:
                    gap += (lower[node, k] - p[k]) ** 2
                elif p[k] > upper[node, k]:
                    gap += (p[k] - upper[node, k]) ** 2
            if gap >= best:
                continue
            if left[node] < 0:
                for i in range(start[node], start[node] + count[node]):
                    t = order[i]
                    point, feature = closest_on_triangle(
                        p, _point(vertices, faces[t, 0]), _point(vertices, faces[t, 1]),
                        _point(vertices, faces[t, 2]))
                    offset = _sub(p, point)
                    d2 = _dot(offset, offset)
                    if d2 < best:
                        best = d2
                        best_face = t
                        best_feature = feature
                        best_point = point
                continue
            a = left[node]
            b = right[node]
            gap_a = 0.0
            gap_b = 0.0
            for k in range(3):
                ca = 0.5 * (lower[a, k] + upper[a, k]) - p[k]
                cb = 0.5 * (lower[b, k] + upper[b, k]) - p[k]
                gap_a += ca * ca
                gap_b += cb * cb
            if gap_a <= gap_b:  # nearer child popped first
                stack[top] = b
                stack[top + 1] = a
            else:
                stack[top] = a
                stack[top + 1] = b
            top += 2
        if best_face < 0:
            continue
        if best_feature == FEATURE_FACE:
            n = _point(face_normals, best_face)
        elif best_feature < FEATURE_EDGE:
            n = _point(vertex_normals, faces[best_face, best_feature - FEATURE_VERTEX])
        else:
            e = best_feature - FEATURE_EDGE
            n = (edge_normals[best_face, e, 0], edge_normals[best_face, e, 1],
                 edge_normals[best_face, e, 2])
        distance[q] = np.sqrt(best)
        face[q] = best_face
        closest[q, 0] = best_point[0]
        closest[q, 1] = best_point[1]
        closest[q, 2] = best_point[2]
        inside[q] = _dot(_sub(p, best_point), n) < 0.0


@njit(cache=True, nogil=True)
def pseudonormals_kernel(vertices, faces, edge_neighbor, face_normals, edge_normals,
                         vertex_normals):
    """Compute face normals, edge pseudonormals and vertex pseudonormals of a surface.

    Face normals are unit; an edge pseudonormal is the sum of its two faces' normals; a vertex
    pseudonormal is the incident face normals weighted by the corner angles.
    vertices: (N, 3) float64; faces: (F, 3) int32; edge_neighbor: (F, 3) int32 -- the face
    across local edge (i, i + 1). Outputs: (F, 3), (F, 3, 3), (N, 3) float64.
    """
    vertex_normals[:] = 0.0
    for t in range(faces.shape[0]):
        a = _point(vertices, faces[t, 0])
        b = _point(vertices, faces[t, 1])
        c = _point(vertices, faces[t, 2])
        n = _cross(_sub(b, a), _sub(c, a))
        length = np.sqrt(_dot(n, n))
        if length > 0.0:
            n = (n[0] / length, n[1] / length, n[2] / length)
        face_normals[t, 0] = n[0]
        face_normals[t, 1] = n[1]
        face_normals[t, 2] = n[2]
        corners = (a, b, c)
        for i in range(3):
            here = corners[i]
            u = _sub(corners[(i + 1) % 3], here)
            w = _sub(corners[(i + 2) % 3], here)
            lu = np.sqrt(_dot(u, u))
            lw = np.sqrt(_dot(w, w))
            if lu == 0.0 or lw == 0.0:
                continue
            cosine = max(-1.0, min(1.0, _dot(u, w) / (lu * lw)))
            angle = np.arccos(cosine)
            v = faces[t, i]
            vertex_normals[v, 0] += angle * n[0]
            vertex_normals[v, 1] += angle * n[1]
            vertex_normals[v, 2] += angle * n[2]
    for t in range(faces.shape[0]):
        for i in range(3):
            other = edge_neighbor[t, i]
            for k in range(3):
                edge_normals[t, i, k] = face_normals[t, k] + face_normals[other, k]


def edge_neighbors(faces: np.ndarray, source: str = 'surface') -> np.ndarray:
    """(F, 3) int32: the face across each local edge (i, i + 1) of a closed manifold surface.

    Raises MeshError naming an edge not shared by exactly two faces.
    """
    face_count = faces.shape[0]
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    low = np.minimum(a, b).astype(np.int64)
    high = np.maximum(a, b).astype(np.int64)
    key = low * (int(faces.max()) + 1) + high
    order = np.argsort(key, kind='stable')
    sorted_key = key[order]
    counts = np.diff(np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1], True]))
    if np.any(counts != 2):
        bad = order[np.repeat(counts, counts) != 2][0]
        raise MeshError(source, f'edge ({a[bad]}, {b[bad]}) is used by '
                        f'{int(np.sum(key == key[bad]))} faces; a closed manifold surface '
                        'needs exactly 2')
    owner_face = order // 3
    neighbor = np.empty(3 * face_count, dtype=np.int64)
    neighbor[order[0::2]] = owner_face[1::2]
    neighbor[order[1::2]] = owner_face[0::2]
    return neighbor.reshape(face_count, 3).astype(INDEX_DTYPE)


class ClosedSurface:
    """A closed, outward-oriented triangle surface whose vertices may move every frame.

    vertices: (N, 3) float64, metres; faces: (F, 3) int -- fixed topology, each edge shared by
    exactly two faces. source: name used in errors. leaf_size: triangles per BVH leaf.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, source: str = 'surface',
                 leaf_size: int = 4):
        faces = np.ascontiguousarray(faces, dtype=INDEX_DTYPE)
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] < 4:
            raise MeshError(source, f'faces must be (F >= 4, 3), got {faces.shape}')
        self.source = source
        self.faces = faces
        self.vertices = self._checked(vertices)
        if faces.min() < 0 or faces.max() >= self.vertices.shape[0]:
            raise MeshError(source, 'a face index is outside the vertex array')
        self.edge_neighbor = edge_neighbors(faces, source)
        self.leaf_size = int(leaf_size)
        self.bvh = build_bvh(self.vertices, faces, self.leaf_size)
        self.face_normals = np.empty((faces.shape[0], 3))
        self.edge_normals = np.empty((faces.shape[0], 3, 3))
        self.vertex_normals = np.empty((self.vertices.shape[0], 3))
        self._normals()

    def _checked(self, vertices) -> np.ndarray:
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise MeshError(self.source, f'vertices must be (N, 3), got {vertices.shape}')
        if hasattr(self, 'vertices') and vertices.shape != self.vertices.shape:
            raise MeshError(self.source, f'vertices must keep their shape '
                            f'{self.vertices.shape}, got {vertices.shape}')
        if not np.all(np.isfinite(vertices)):
            row = int(np.nonzero(~np.isfinite(vertices).all(axis=1))[0][0])
            raise MeshError(self.source, f'vertex {row} is not finite')
        return vertices

    def _normals(self) -> None:
        pseudonormals_kernel(self.vertices, self.faces, self.edge_neighbor, self.face_normals,
                             self.edge_normals, self.vertex_normals)

    def update(self, vertices: np.ndarray, rebuild: bool = False) -> None:
        """Move the vertices ((N, 3) metres); refit the BVH boxes, or rebuild the tree."""
        self.vertices = self._checked(vertices)
        if rebuild:
            self.bvh = build_bvh(self.vertices, self.faces, self.leaf_size)
        else:
            b = self.bvh
            refit_bvh(self.vertices, self.faces, b.left, b.right, b.start, b.count, b.order,
                      b.lower, b.upper)
        self._normals()

    def closest_points(self, points: np.ndarray, only_in_box: bool = False):
        """Return (distance (Q,), closest (Q, 3), face (Q,) int32, inside (Q,) bool).

        points: (Q, 3) float64, metres. With only_in_box, points outside the surface's box
        are skipped: distance inf, closest NaN, face -1, inside False.
        """
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        count = points.shape[0]
        distance = np.empty(count)
        closest = np.empty((count, 3))
        face = np.empty(count, dtype=INDEX_DTYPE)
        inside = np.empty(count, dtype=np.bool_)
        b = self.bvh
        closest_points_kernel(points, self.vertices, self.faces, b.lower, b.upper, b.left,
                              b.right, b.start, b.count, b.order, self.face_normals,
                              self.edge_normals, self.vertex_normals, only_in_box,
                              np.empty(2 * b.depth + 4, dtype=np.int64), distance, closest,
                              face, inside)
        return distance, closest, face, inside

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(Q,) float64, metres: distance to the surface, negative inside."""
        distance, _, _, inside = self.closest_points(points)
        return np.where(inside, -distance, distance)

    def vertex_areas(self) -> np.ndarray:
        """(N,) float64, square metres: a third of the area of every incident face."""
        tri = self.vertices[self.faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                    axis=1)
        return np.bincount(self.faces.reshape(-1), weights=np.repeat(area / 3.0, 3),
                           minlength=self.vertices.shape[0])


def intersecting_triangles(surface_a: ClosedSurface, surface_b: ClosedSurface,
                           capacity: int = 4096) -> np.ndarray:
    """(K, 2) int32: every (face of a, face of b) pair that intersects, sorted."""
    a = surface_a.bvh
    b = surface_b.bvh
    stack = np.empty((2 * (a.depth + b.depth) + 4, 2), dtype=np.int64)
    out = np.empty((max(int(capacity), 1), 2), dtype=INDEX_DTYPE)
    args = (surface_a.vertices, surface_a.faces, a.lower, a.upper, a.left, a.right, a.start,
            a.count, a.order, surface_b.vertices, surface_b.faces, b.lower, b.upper, b.left,
            b.right, b.start, b.count, b.order, stack)
    found = triangle_pairs_kernel(*args, out)
    if found > out.shape[0]:
        out = np.empty((found, 2), dtype=INDEX_DTYPE)
        triangle_pairs_kernel(*args, out)
    out = out[:found]
    return out[np.lexsort((out[:, 1], out[:, 0]))]


class DenseContact(NamedTuple):
    """Exact contact of two closed dense surfaces a and b (N_a, N_b vertices).

    triangle_pairs: (K, 2) int32 -- intersecting (face of a, face of b), sorted.
    depth_a: (N_a,) float64, metres -- depth of a's vertices inside b, 0 outside.
    push_a: (N_a, 3) float64 -- unit direction that moves each penetrating vertex of a out of
        b by the shortest path (towards its closest point on b), zero elsewhere.
    depth_b, push_b: the same for b's vertices inside a.
    touching_a, touching_b: (N,) bool -- vertices that penetrate or belong to an
        intersecting triangle: the contact region on each surface.
    """

    triangle_pairs: np.ndarray
    depth_a: np.ndarray
    push_a: np.ndarray
    depth_b: np.ndarray
    push_b: np.ndarray
    touching_a: np.ndarray
    touching_b: np.ndarray

    @property
    def in_contact(self) -> bool:
        return bool(self.triangle_pairs.shape[0] or self.depth_a.any() or self.depth_b.any())

    @property
    def max_depth(self) -> float:
        """Deepest vertex penetration of either surface into the other, metres."""
        return float(max(self.depth_a.max(initial=0.0), self.depth_b.max(initial=0.0)))

    def penalty_forces(self, pressure_stiffness: float, areas_a: np.ndarray,
                       areas_b: np.ndarray):
        """Return (force on a, force on b) (3,) N of a dense penalty: k d dA per vertex.

        pressure_stiffness: N/m^3 (pressure per metre of depth); areas_a, areas_b: (N,)
        vertex areas in square metres (:meth:`ClosedSurface.vertex_areas`).
        """
        force_a = pressure_stiffness * np.sum((self.depth_a * areas_a)[:, None] * self.push_a,
                                              axis=0)
        force_b = pressure_stiffness * np.sum((self.depth_b * areas_b)[:, None] * self.push_b,
                                              axis=0)
        return force_a, force_b


def _penetration(points: np.ndarray, surface: ClosedSurface):
    distance, closest, _, inside = surface.closest_points(points, only_in_box=True)
    depth = np.where(inside, distance, 0.0)
    push = np.zeros_like(points)
    deep = np.nonzero(inside & (distance > 0.0))[0]
    push[deep] = (closest[deep] - points[deep]) / distance[deep, None]
    return depth, push


def dense_contact(surface_a: ClosedSurface, surface_b: ClosedSurface,
                  triangle_pairs: Optional[np.ndarray] = None) -> DenseContact:
    """Exact contact of two closed surfaces in their current state (see DenseContact).

    triangle_pairs: precomputed :func:`intersecting_triangles` result, or None.
    """
    if triangle_pairs is None:
        triangle_pairs = intersecting_triangles(surface_a, surface_b)
    depth_a, push_a = _penetration(surface_a.vertices, surface_b)
    depth_b, push_b = _penetration(surface_b.vertices, surface_a)
    touching_a = depth_a > 0.0
    touching_b = depth_b > 0.0
    touching_a[surface_a.faces[triangle_pairs[:, 0]].reshape(-1)] = True
    touching_b[surface_b.faces[triangle_pairs[:, 1]].reshape(-1)] = True
    return DenseContact(triangle_pairs, depth_a, push_a, depth_b, push_b, touching_a,
                        touching_b)


def coarse_contact_mask(touching: np.ndarray, dense_to_coarse: np.ndarray,
                        coarse_count: int) -> np.ndarray:
    """Map a dense contact region onto coarse vertices.

    touching: (N,) bool -- dense vertices in contact (e.g. DenseContact.touching_a).
    dense_to_coarse: (N,) or (N, k) int -- the coarse vertex (or vertices, e.g. the three of a
        rigid link) each dense vertex follows.
    coarse_count: M. Returns (M,) bool: coarse vertices bound to a touching dense vertex.
    """
    touching = np.asarray(touching, dtype=bool)
    owners = np.asarray(dense_to_coarse).reshape(touching.shape[0], -1)
    mask = np.zeros(int(coarse_count), dtype=bool)
    mask[owners[touching].reshape(-1)] = True
    return mask


def recall_precision(predicted: np.ndarray, truth: np.ndarray):
    """Return (recall, precision) of a predicted bool mask against the true one.

    Both are 1.0 when the set they divide by is empty (nothing to find / nothing claimed).
    """
    predicted = np.asarray(predicted, dtype=bool)
    truth = np.asarray(truth, dtype=bool)
    hits = int(np.count_nonzero(predicted & truth))
    found = int(np.count_nonzero(truth))
    claimed = int(np.count_nonzero(predicted))
    return (hits / found if found else 1.0), (hits / claimed if claimed else 1.0)
