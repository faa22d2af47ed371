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

The triangle tests are in :mod:`dftc_ros.core.collision.triangle_geometry`, the AABB tree
and its two query kernels in :mod:`dftc_ros.core.collision.triangle_bvh`; this module holds
the surface (:class:`ClosedSurface`: topology check, pseudonormals, tree kept current; for a
deforming surface :meth:`ClosedSurface.update` refits the boxes bottom-up or rebuilds the tree)
and the contact built from those queries.
"""

from typing import NamedTuple, Optional

from dftc_ros.core.collision.triangle_bvh import (build_bvh, closest_points_kernel, INDEX_DTYPE,
                                                  refit_bvh, triangle_pairs_kernel)
from dftc_ros.core.collision.triangle_geometry import cross3, dot3, row3, sub3
from dftc_ros.core.errors import MeshError
from numba import njit
import numpy as np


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
        a = row3(vertices, faces[t, 0])
        b = row3(vertices, faces[t, 1])
        c = row3(vertices, faces[t, 2])
        n = cross3(sub3(b, a), sub3(c, a))
        length = np.sqrt(dot3(n, n))
        if length > 0.0:
            n = (n[0] / length, n[1] / length, n[2] / length)
        face_normals[t, 0] = n[0]
        face_normals[t, 1] = n[1]
        face_normals[t, 2] = n[2]
        corners = (a, b, c)
        for i in range(3):
            here = corners[i]
            u = sub3(corners[(i + 1) % 3], here)
            w = sub3(corners[(i + 2) % 3], here)
            lu = np.sqrt(dot3(u, u))
            lw = np.sqrt(dot3(w, w))
            if lu == 0.0 or lw == 0.0:
                continue
            cosine = max(-1.0, min(1.0, dot3(u, w) / (lu * lw)))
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
