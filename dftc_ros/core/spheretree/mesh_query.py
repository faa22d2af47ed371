"""Closest points and signed distances to a closed triangle surface (numba AABB tree).

The tree is flat: node ``n`` has the bounding box ``box_min[n] .. box_max[n]``; an inner node
has children ``left[n]`` and ``right[n]``, a leaf (``left[n] == -1``) holds the triangles
``order[start[n]:start[n] + count[n]]``. Queries walk it with an explicit stack, nearest child
first, pruning boxes farther than the best distance found so far.

The sign comes from angle-weighted pseudo-normals (Baerentzen and Aanaes 2005): a point is
outside when ``(point - closest) . pseudo_normal > 0``, where the pseudo-normal is that of the
closest feature (face, edge or vertex). That is exact for a closed, consistently oriented
(outward) surface without self-intersections, which is what :mod:`dftc_ros.core.mesh.mesh_io`
delivers.
"""

from typing import NamedTuple

from dftc_ros.core.errors import MeshError
from numba import njit
import numpy as np

LEAF_SIZE = 4
STACK_SIZE = 128

# Closest-feature codes returned by the point-triangle kernel.
FEATURE_FACE = 0
FEATURE_VERTEX_0 = 1  # 1, 2, 3: vertex 0, 1, 2
FEATURE_EDGE_01 = 4   # 4, 5, 6: edges (0, 1), (1, 2), (2, 0)


class MeshQuery(NamedTuple):
    """Flat arrays of a triangle surface and its AABB tree; pass into numba kernels.

    corners: (F, 3, 3) float64, metres -- triangle corners, in tree order.
    face_id: (F,) int64 -- original face index of each tree-ordered triangle.
    face_normal: (F, 3) float64 -- unit normals (zero for degenerate triangles), tree order.
    edge_normal: (F, 3, 3) float64 -- pseudo-normal of edges (0,1), (1,2), (2,0), tree order.
    vertex_normal: (F, 3, 3) float64 -- angle-weighted pseudo-normal of each corner.
    box_min, box_max: (B, 3) float64, metres -- node boxes.
    left, right: (B,) int64 -- children, -1 for a leaf.
    start, count: (B,) int64 -- triangle range of a leaf.
    """

    corners: np.ndarray
    face_id: np.ndarray
    face_normal: np.ndarray
    edge_normal: np.ndarray
    vertex_normal: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    left: np.ndarray
    right: np.ndarray
    start: np.ndarray
    count: np.ndarray


@njit(cache=True)
def build_triangle_tree(centroids, tri_min, tri_max, leaf_size):
    """Median-split AABB tree over triangles; returns node arrays and triangle order.

    Returns box_min, box_max (K, 3); left, right (K,) (-1 at leaves); start, count (K,)
    (the leaf's range in ``order``; count 0 at inner nodes); order (F,) triangle indices
    grouped by leaf. Children are numbered after their parent.
    """
    f = centroids.shape[0]
    max_nodes = 2 * f + 1
    box_min = np.empty((max_nodes, 3))
    box_max = np.empty((max_nodes, 3))
    left = np.full(max_nodes, -1, dtype=np.int64)
    right = np.full(max_nodes, -1, dtype=np.int64)
    start = np.zeros(max_nodes, dtype=np.int64)
    count = np.zeros(max_nodes, dtype=np.int64)
    order = np.arange(f).astype(np.int64)
    stack = np.empty(max_nodes, dtype=np.int64)
    node_count = 1
    start[0] = 0
    count[0] = f
    top = 0
    stack[top] = 0
    top += 1
    while top > 0:
        top -= 1
        n = stack[top]
        s = start[n]
        c = count[n]
        for k in range(3):
            lo = np.inf
            hi = -np.inf
            for t in range(s, s + c):
                tri = order[t]
                lo = min(lo, tri_min[tri, k])
                hi = max(hi, tri_max[tri, k])
            box_min[n, k] = lo
            box_max[n, k] = hi
        if c <= leaf_size:
            continue
        # split on the axis where centroids spread most, at the median
        axis = 0
        spread = -1.0
        for k in range(3):
            lo = np.inf
            hi = -np.inf
            for t in range(s, s + c):
                v = centroids[order[t], k]
                lo = min(lo, v)
                hi = max(hi, v)
            if hi - lo > spread:
                spread = hi - lo
                axis = k
        keys = np.empty(c)
        for t in range(c):
            keys[t] = centroids[order[s + t], axis]
        perm = np.argsort(keys, kind='mergesort')
        chunk = order[s:s + c].copy()
        for t in range(c):
            order[s + t] = chunk[perm[t]]
        half = c // 2
        a = node_count
        b = node_count + 1
        node_count += 2
        start[a] = s
        count[a] = half
        start[b] = s + half
        count[b] = c - half
        left[n] = a
        right[n] = b
        count[n] = 0
        stack[top] = a
        stack[top + 1] = b
        top += 2
    return (box_min[:node_count].copy(), box_max[:node_count].copy(), left[:node_count].copy(),
            right[:node_count].copy(), start[:node_count].copy(), count[:node_count].copy(),
            order)


def _unit_rows(v):
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(norm > 0.0, v / np.where(norm > 0.0, norm, 1.0), 0.0)


def build_mesh_query(vertices: np.ndarray, faces: np.ndarray,
                     source: str = 'surface') -> MeshQuery:
    """Build the query structure of a closed, outward-oriented triangle surface.

    vertices: (N, 3) float, metres. faces: (F, 3) int. source names the surface in errors.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or vertices.shape[0] < 4:
        raise MeshError(source, f'vertices must be (N >= 4, 3), got {vertices.shape}')
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] < 4:
        raise MeshError(source, f'faces must be (F >= 4, 3), got {faces.shape}')
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise MeshError(source, 'face index outside the vertex array')
    if not np.all(np.isfinite(vertices)):
        raise MeshError(source, 'vertex coordinates must be finite')
    corners = vertices[faces]                                   # (F, 3, 3)
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    face_normal = _unit_rows(cross)
    # angle-weighted vertex pseudo-normals
    vertex_sum = np.zeros_like(vertices)
    for k in range(3):
        e1 = _unit_rows(corners[:, (k + 1) % 3] - corners[:, k])
        e2 = _unit_rows(corners[:, (k + 2) % 3] - corners[:, k])
        angle = np.arccos(np.clip(np.einsum('ij,ij->i', e1, e2), -1.0, 1.0))
        np.add.at(vertex_sum, faces[:, k], face_normal * angle[:, None])
    vertex_normal = vertex_sum[faces]                            # (F, 3, 3)
    # edge pseudo-normals: sum of the two incident face normals
    edges = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1)
    keys = np.sort(edges.reshape(-1, 2), axis=1)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    edge_sum = np.zeros((inverse.max() + 1, 3))
    np.add.at(edge_sum, inverse, np.repeat(face_normal, 3, axis=0))
    edge_normal = edge_sum[inverse].reshape(-1, 3, 3)
    box = build_triangle_tree(corners.mean(axis=1), corners.min(axis=1), corners.max(axis=1),
                              LEAF_SIZE)
    box_min, box_max, left, right, start, count, order = box
    return MeshQuery(np.ascontiguousarray(corners[order]), order,
                     np.ascontiguousarray(face_normal[order]),
                     np.ascontiguousarray(edge_normal[order]),
                     np.ascontiguousarray(vertex_normal[order]),
                     box_min, box_max, left, right, start, count)


@njit(cache=True, inline='always')
def _dot(a0, a1, a2, b0, b1, b2):
    return a0 * b0 + a1 * b1 + a2 * b2


@njit(cache=True, inline='always')
def closest_on_triangle(px, py, pz, corners, t):
    """Closest point of triangle ``t`` to p (Ericson, Real-Time Collision Detection 5.1.5).

    Returns (x, y, z, feature) with feature one of FEATURE_* codes.
    """
    ax, ay, az = corners[t, 0, 0], corners[t, 0, 1], corners[t, 0, 2]
    bx, by, bz = corners[t, 1, 0], corners[t, 1, 1], corners[t, 1, 2]
    cx, cy, cz = corners[t, 2, 0], corners[t, 2, 1], corners[t, 2, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = _dot(abx, aby, abz, apx, apy, apz)
    d2 = _dot(acx, acy, acz, apx, apy, apz)
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 1
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = _dot(abx, aby, abz, bpx, bpy, bpz)
    d4 = _dot(acx, acy, acz, bpx, bpy, bpz)
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3) if d1 - d3 != 0.0 else 0.0
        return ax + v * abx, ay + v * aby, az + v * abz, 4
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = _dot(abx, aby, abz, cpx, cpy, cpz)
    d6 = _dot(acx, acy, acz, cpx, cpy, cpz)
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6) if d2 - d6 != 0.0 else 0.0
        return ax + w * acx, ay + w * acy, az + w * acz, 6
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        den = (d4 - d3) + (d5 - d6)
        w = (d4 - d3) / den if den != 0.0 else 0.0
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 5
    den = va + vb + vc
    if den == 0.0:  # degenerate triangle: fall back to its first corner
        return ax, ay, az, 1
    v = vb / den
    w = vc / den
    return (ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0)


@njit(cache=True, inline='always')
def _gap(p, lo, hi):
    if p < lo:
        return lo - p
    if p > hi:
        return p - hi
    return 0.0


@njit(cache=True, inline='always')
def _box_distance_sq(box_min, box_max, n, px, py, pz):
    gx = _gap(px, box_min[n, 0], box_max[n, 0])
    gy = _gap(py, box_min[n, 1], box_max[n, 1])
    gz = _gap(pz, box_min[n, 2], box_max[n, 2])
    return gx * gx + gy * gy + gz * gz


@njit(cache=True)
def closest_point_query(q, px, py, pz, max_distance_sq):
    """Closest surface point to p within ``sqrt(max_distance_sq)``.

    Returns (distance_sq, x, y, z, tree_triangle, feature); tree_triangle is -1 when nothing
    lies within the limit (pass np.inf for an unlimited search).
    """
    # local names: helpers get plain arrays (passing the whole tuple per call is slow)
    box_min = q.box_min
    box_max = q.box_max
    left = q.left
    right = q.right
    start = q.start
    count = q.count
    corners = q.corners
    stack = np.empty(STACK_SIZE, dtype=np.int64)
    best = max_distance_sq
    bx = by = bz = 0.0
    best_t = -1
    best_f = 0
    top = 0
    if _box_distance_sq(box_min, box_max, 0, px, py, pz) <= best:
        stack[0] = 0
        top = 1
    while top > 0:
        top -= 1
        n = stack[top]
        if _box_distance_sq(box_min, box_max, n, px, py, pz) > best:
            continue
        a = left[n]
        if a < 0:
            for t in range(start[n], start[n] + count[n]):
                x, y, z, f = closest_on_triangle(px, py, pz, corners, t)
                d = (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2
                if d < best or (best_t < 0 and d <= best):
                    best = d
                    bx, by, bz = x, y, z
                    best_t = t
                    best_f = f
            continue
        b = right[n]
        da = _box_distance_sq(box_min, box_max, a, px, py, pz)
        db = _box_distance_sq(box_min, box_max, b, px, py, pz)
        if da < db:  # push the far child first so the near one pops first
            a, b = b, a
            da, db = db, da
        if da <= best:
            stack[top] = a
            top += 1
        if db <= best:
            stack[top] = b
            top += 1
    return best, bx, by, bz, best_t, best_f


@njit(cache=True)
def feature_normal(q, t, feature):
    """Pseudo-normal (x, y, z) of a closest feature (not normalised)."""
    if feature == 0:
        return q.face_normal[t, 0], q.face_normal[t, 1], q.face_normal[t, 2]
    if feature <= 3:
        k = feature - 1
        return q.vertex_normal[t, k, 0], q.vertex_normal[t, k, 1], q.vertex_normal[t, k, 2]
    k = feature - 4
    return q.edge_normal[t, k, 0], q.edge_normal[t, k, 1], q.edge_normal[t, k, 2]


# Ray directions for the crossing count: near the six axes, tilted by irrational-looking
# amounts so rays rarely graze edges of grid-like meshes and no component is zero.
_TILT = np.array([[1.0, 0.0137, 0.0291], [-1.0, 0.0213, -0.0117],
                  [0.0251, 1.0, 0.0163], [-0.0149, -1.0, 0.0227],
                  [0.0181, -0.0241, 1.0], [-0.0197, 0.0129, -1.0]])
_RAYS = _TILT / np.sqrt((_TILT ** 2).sum(axis=1))[:, None]


@njit(cache=True)
def _ray_crossings(q, px, py, pz, dx, dy, dz):
    """Signed crossings of the ray p + t d, t > 0: +1 leaving (d . n > 0), -1 entering.

    Returns (sum, ambiguous): ambiguous when the ray passes within a tolerance of an edge or
    runs nearly parallel to a hit triangle, so the count may be wrong.
    """
    box_min = q.box_min
    box_max = q.box_max
    left = q.left
    right = q.right
    start = q.start
    count = q.count
    corners = q.corners
    stack = np.empty(STACK_SIZE, dtype=np.int64)
    ix = 1.0 / dx  # the ray directions have no zero component
    iy = 1.0 / dy
    iz = 1.0 / dz
    total = 0
    ambiguous = False
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        n = stack[top]
        lo = (box_min[n, 0] - px) * ix
        hi = (box_max[n, 0] - px) * ix
        t0 = min(lo, hi)
        t1 = max(lo, hi)
        lo = (box_min[n, 1] - py) * iy
        hi = (box_max[n, 1] - py) * iy
        t0 = max(t0, min(lo, hi))
        t1 = min(t1, max(lo, hi))
        lo = (box_min[n, 2] - pz) * iz
        hi = (box_max[n, 2] - pz) * iz
        t0 = max(t0, min(lo, hi))
        t1 = min(t1, max(lo, hi))
        if t1 < 0.0 or t0 > t1:
            continue
        a = left[n]
        if a >= 0:
            stack[top] = a
            stack[top + 1] = right[n]
            top += 2
            continue
        for t in range(start[n], start[n] + count[n]):
            ax, ay, az = corners[t, 0, 0], corners[t, 0, 1], corners[t, 0, 2]
            e1x = corners[t, 1, 0] - ax
            e1y = corners[t, 1, 1] - ay
            e1z = corners[t, 1, 2] - az
            e2x = corners[t, 2, 0] - ax
            e2y = corners[t, 2, 1] - ay
            e2z = corners[t, 2, 2] - az
            hx = dy * e2z - dz * e2y
            hy = dz * e2x - dx * e2z
            hz = dx * e2y - dy * e2x
            det = e1x * hx + e1y * hy + e1z * hz
            scale = np.sqrt((e1x * e1x + e1y * e1y + e1z * e1z)
                            * (e2x * e2x + e2y * e2y + e2z * e2z))
            sx, sy, sz = px - ax, py - ay, pz - az
            if abs(det) <= 1e-12 * scale:
                # parallel: a hit only if p lies in the plane, which a count cannot resolve
                nx = e1y * e2z - e1z * e2y
                ny = e1z * e2x - e1x * e2z
                nz = e1x * e2y - e1y * e2x
                if abs(sx * nx + sy * ny + sz * nz) <= 1e-12 * scale * np.sqrt(scale):
                    ambiguous = True
                continue
            inv_det = 1.0 / det
            u = (sx * hx + sy * hy + sz * hz) * inv_det
            qx = sy * e1z - sz * e1y
            qy = sz * e1x - sx * e1z
            qz = sx * e1y - sy * e1x
            v = (dx * qx + dy * qy + dz * qz) * inv_det
            dist = (e2x * qx + e2y * qy + e2z * qz) * inv_det
            tol = 1e-9
            if u < -tol or v < -tol or u + v > 1.0 + tol or dist < -tol * np.sqrt(scale):
                continue
            if u < tol or v < tol or u + v > 1.0 - tol or dist < tol * np.sqrt(scale):
                ambiguous = True
                continue
            total += 1 if det < 0.0 else -1
    return total, ambiguous


@njit(cache=True)
def winding_number(q, px, py, pz):
    """Winding number of the surface around p (1 inside, 0 outside a simple closed surface).

    Counted as signed ray crossings, so it is right for self-intersecting or folded
    surfaces too (a pocket folded into the body counts as inside); a ray that grazes an edge
    is replaced by the next of six fixed directions (shortest way out of the surface's box
    first); the last count is used if all graze.
    """
    # shortest way out of the root box first: the fewest nodes and triangles on the way
    gaps = np.empty(6)
    gaps[0] = q.box_max[0, 0] - px
    gaps[1] = px - q.box_min[0, 0]
    gaps[2] = q.box_max[0, 1] - py
    gaps[3] = py - q.box_min[0, 1]
    gaps[4] = q.box_max[0, 2] - pz
    gaps[5] = pz - q.box_min[0, 2]
    total = 0
    for r in np.argsort(gaps):
        total, ambiguous = _ray_crossings(q, px, py, pz, _RAYS[r, 0], _RAYS[r, 1], _RAYS[r, 2])
        if not ambiguous:
            return total
    return total


@njit(cache=True)
def signed_distance_point(q, px, py, pz):
    """Signed distance of p to the surface, metres: negative inside, positive outside.

    The magnitude is the exact distance to the closest triangle. The sign comes from the
    pseudo-normal of the closest feature, confirmed by the winding number (ray crossings)
    because a folded or self-intersecting surface can fool the pseudo-normal alone.
    """
    d2, x, y, z, t, f = closest_point_query(q, px, py, pz, np.inf)
    d = np.sqrt(d2)
    return -d if winding_number(q, px, py, pz) >= 1 else d


@njit(cache=True, nogil=True)
def signed_distance_kernel(q, points, out):
    """out[i] = signed distance of points[i] (negative inside)."""
    for i in range(points.shape[0]):
        out[i] = signed_distance_point(q, points[i, 0], points[i, 1], points[i, 2])


@njit(cache=True, nogil=True)
def closest_points_kernel(q, points, out_points, out_face):
    """Closest surface point and original face of every point."""
    for i in range(points.shape[0]):
        d2, x, y, z, t, f = closest_point_query(q, points[i, 0], points[i, 1], points[i, 2],
                                                np.inf)
        out_points[i, 0] = x
        out_points[i, 1] = y
        out_points[i, 2] = z
        out_face[i] = q.face_id[t]


def signed_distance(q: MeshQuery, points: np.ndarray) -> np.ndarray:
    """(P,) float64 signed distances, metres (negative inside) of points (P, 3)."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty(points.shape[0])
    signed_distance_kernel(q, points, out)
    return out


def closest_points(q: MeshQuery, points: np.ndarray):
    """Closest surface points (P, 3) float64 and their face indices (P,) int64."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(points)
    face = np.empty(points.shape[0], dtype=np.int64)
    closest_points_kernel(q, points, out, face)
    return out, face
