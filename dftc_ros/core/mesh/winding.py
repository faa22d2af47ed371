"""Inside / outside of any triangle soup by generalized winding numbers (Jacobson et al. 2013).

The winding number of a point p with respect to a triangle surface is the sum of the signed
solid angles its triangles subtend at p, divided by 4 pi (solid angle of one triangle by the
formula of Van Oosterom and Strackee, 1983). For a closed, outward surface it is exactly 1
inside and 0 outside; for an open surface (a scan with holes), several overlapping shells or
inconsistent pieces it varies smoothly and ``w > 0.5`` is a robust inside test -- the holes
are closed "by the surface's own shape". Several shells that overlap count once inside
their union (w >= 1 there).

This is what a lattice (voxel) coarse-model builder needs: which lattice points lie inside.
Cost is O(F) per point, so far points are answered by a cheap hierarchical approximation:
faces are grouped in clusters (a median split of their centroids); a cluster seen from farther
than ``FAR_FACTOR`` times its radius contributes its dipole term (area-weighted normal
(n . (c - p)) / (4 pi |c - p|^3)), near clusters are summed exactly.
"""

from typing import NamedTuple

from numba import njit
import numpy as np

#: A cluster farther than this many of its radii is approximated by its dipole term.
FAR_FACTOR = 3.0
CLUSTER_FACES = 16


class WindingTree(NamedTuple):
    """Face clusters for fast winding numbers.

    corners: (F, 3, 3) float64, triangles in cluster order. start: (K + 1,) int64 CSR of the
    clusters' faces. center: (K, 3) area-weighted centroid; radius: (K,) farthest corner from
    it; dipole: (K, 3) sum of the faces' area-weighted normals (0.5 * cross products).
    """

    corners: np.ndarray
    start: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    dipole: np.ndarray


@njit(cache=True, nogil=True)
def triangle_solid_angle(ax, ay, az, bx, by, bz, cx, cy, cz):
    """Signed solid angle of triangle (a, b, c) seen from the origin (corners relative to p)."""
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    det = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx))
    dot = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
           + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
    return 2.0 * np.arctan2(det, dot)


@njit(cache=True, nogil=True)
def winding_numbers_exact(corners, points, out):
    """out[i] = winding number of points[i] (exact sum over all triangles)."""
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        total = 0.0
        for t in range(corners.shape[0]):
            total += triangle_solid_angle(
                corners[t, 0, 0] - px, corners[t, 0, 1] - py, corners[t, 0, 2] - pz,
                corners[t, 1, 0] - px, corners[t, 1, 1] - py, corners[t, 1, 2] - pz,
                corners[t, 2, 0] - px, corners[t, 2, 1] - py, corners[t, 2, 2] - pz)
        out[i] = total / (4.0 * np.pi)


@njit(cache=True, nogil=True)
def winding_numbers_clustered(corners, start, center, radius, dipole, far, points, out):
    """out[i] = winding number of points[i]; far clusters by their dipole term."""
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        total = 0.0
        for k in range(start.shape[0] - 1):
            dx = center[k, 0] - px
            dy = center[k, 1] - py
            dz = center[k, 2] - pz
            d2 = dx * dx + dy * dy + dz * dz
            reach = far * radius[k]
            if d2 > reach * reach:
                d = np.sqrt(d2)
                total += (dipole[k, 0] * dx + dipole[k, 1] * dy + dipole[k, 2] * dz) / (d2 * d)
                continue
            for t in range(start[k], start[k + 1]):
                total += triangle_solid_angle(
                    corners[t, 0, 0] - px, corners[t, 0, 1] - py, corners[t, 0, 2] - pz,
                    corners[t, 1, 0] - px, corners[t, 1, 1] - py, corners[t, 1, 2] - pz,
                    corners[t, 2, 0] - px, corners[t, 2, 1] - py, corners[t, 2, 2] - pz)
        out[i] = total / (4.0 * np.pi)


def build_winding_tree(vertices: np.ndarray, faces: np.ndarray,
                       cluster_faces: int = CLUSTER_FACES) -> WindingTree:
    """Group the faces of a surface into clusters of about ``cluster_faces`` (median split).

    vertices: (N, 3) float, any unit; faces: (F, 3) int, any winding consistency (the result
    is only meaningful where the winding is consistent per shell, outward).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    corners = vertices[faces]
    mid = corners.mean(axis=1)
    groups = [np.arange(faces.shape[0])]
    done = []
    while groups:
        ids = groups.pop()
        if ids.shape[0] <= cluster_faces:
            done.append(ids)
            continue
        axis = int(np.argmax(np.ptp(mid[ids], axis=0)))
        order = ids[np.argsort(mid[ids, axis], kind='stable')]
        half = order.shape[0] // 2
        groups += [order[half:], order[:half]]
    order = np.concatenate(done) if done else np.zeros(0, dtype=np.int64)
    start = np.zeros(len(done) + 1, dtype=np.int64)
    start[1:] = np.cumsum([g.shape[0] for g in done])
    corners = np.ascontiguousarray(corners[order])
    normal2 = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    area = 0.5 * np.linalg.norm(normal2, axis=1)
    centroid = corners.mean(axis=1)
    k = len(done)
    center = np.empty((k, 3))
    radius = np.empty(k)
    dipole = np.empty((k, 3))
    for c in range(k):
        a, b = start[c], start[c + 1]
        w = area[a:b]
        center[c] = (np.average(centroid[a:b], axis=0, weights=w) if w.sum() > 0
                     else centroid[a:b].mean(axis=0))
        radius[c] = float(np.sqrt(((corners[a:b] - center[c]) ** 2).sum(axis=2).max()))
        dipole[c] = 0.5 * normal2[a:b].sum(axis=0)
    # far from a cluster its solid angle is (sum of area normals) . (c - p) / |c - p|^3
    return WindingTree(corners, start, center, radius, dipole)


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                    exact: bool = False, tree: WindingTree = None) -> np.ndarray:
    """Return the (P,) float64 generalized winding number of every point.

    1 inside and 0 outside a closed, outward surface; in between near the holes of an open
    one. exact: sum every triangle for every point (O(P F)); else far clusters are approximated
    (error well below 0.01 at points farther than a cluster's size from it).
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty(points.shape[0])
    if exact:
        corners = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[
            np.asarray(faces, dtype=np.int64)])
        winding_numbers_exact(corners, points, out)
        return out
    t = tree if tree is not None else build_winding_tree(vertices, faces)
    winding_numbers_clustered(t.corners, t.start, t.center, t.radius, t.dipole, FAR_FACTOR,
                              points, out)
    return out


def inside_mask(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                threshold: float = 0.5, tree: WindingTree = None) -> np.ndarray:
    """(P,) bool: points whose winding number exceeds ``threshold`` (inside the surface).

    Works for closed, open (holes) and multi-shell surfaces alike, as long as each shell's
    triangles are wound consistently outward (:func:`mesh_io.orient_consistently` and the
    volume sign fix that).
    """
    return winding_numbers(vertices, faces, points, tree=tree) > threshold
