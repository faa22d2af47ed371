"""AABB tree over the triangles of a closed surface, and the two queries that use it.

The tree (:class:`TriangleBvh`) is built once per surface by median splits of the triangle
centroids; for a deforming surface :func:`refit_bvh` recomputes the boxes bottom-up (same
topology). :func:`triangle_pairs_kernel` finds the intersecting triangle pairs of two surfaces by
a dual traversal of their trees; :func:`closest_points_kernel` finds, for every query point, the
closest surface point and whether the point is inside (sign from the angle-weighted
pseudonormal of the closest feature; Baerentzen & Aanaes 2005).
"""

from typing import NamedTuple

from dftc_ros.core.collision.triangle_geometry import (closest_on_triangle, dot3, FEATURE_EDGE,
                                                       FEATURE_FACE, FEATURE_VERTEX, row3, sub3,
                                                       triangles_intersect)
from dftc_ros.core.errors import DftcError
from dftc_ros.core.spheretree.mesh_query import build_triangle_tree
from numba import njit
import numpy as np

INDEX_DTYPE = np.int32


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
                p0 = row3(va, fa[ta, 0])
                p1 = row3(va, fa[ta, 1])
                p2 = row3(va, fa[ta, 2])
                for j in range(start_b[nb], start_b[nb] + count_b[nb]):
                    tb = order_b[j]
                    q0 = row3(vb, fb[tb, 0])
                    q1 = row3(vb, fb[tb, 1])
                    q2 = row3(vb, fb[tb, 2])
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
        p = row3(points, q)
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
                        p, row3(vertices, faces[t, 0]), row3(vertices, faces[t, 1]),
                        row3(vertices, faces[t, 2]))
                    offset = sub3(p, point)
                    d2 = dot3(offset, offset)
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
            n = row3(face_normals, best_face)
        elif best_feature < FEATURE_EDGE:
            n = row3(vertex_normals, faces[best_face, best_feature - FEATURE_VERTEX])
        else:
            e = best_feature - FEATURE_EDGE
            n = (edge_normals[best_face, e, 0], edge_normals[best_face, e, 1],
                 edge_normals[best_face, e, 2])
        distance[q] = np.sqrt(best)
        face[q] = best_face
        closest[q, 0] = best_point[0]
        closest[q, 1] = best_point[1]
        closest[q, 2] = best_point[2]
        inside[q] = dot3(sub3(p, best_point), n) < 0.0
