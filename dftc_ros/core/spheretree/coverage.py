"""Measure whether a (deformed) level of spheres still covers the (deformed) dense surface.

Surface points are fixed barycentric samples of the dense triangles (plus the vertices), so
they follow the surface wherever the dense mesh is steered. For each point the signed gap
``min_s |p - c_s| - r_s`` (negative: inside some sphere) is computed by brute force in numba.
"""

from typing import NamedTuple

from dftc_ros.core.spheretree.sampling import sample_surface
from numba import njit
import numpy as np


class SurfaceSamples(NamedTuple):
    """Barycentric samples of a triangle surface.

    face: (P,) int64 (-1 for a vertex sample); vertex: (P,) int64 vertex of a vertex sample
    (-1 otherwise); bary: (P, 3) float64 barycentric coordinates in the face.
    """

    face: np.ndarray
    vertex: np.ndarray
    bary: np.ndarray


def surface_samples(vertices: np.ndarray, faces: np.ndarray, count: int,
                    seed: int = 1) -> SurfaceSamples:
    """About ``count`` area-uniform samples (at least one per face) plus every vertex."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    points, face = sample_surface(vertices, faces, count, 1, seed=seed, include_vertices=False)
    corners = vertices[faces[face]]
    # barycentric coordinates of each sample in its face
    e0 = corners[:, 1] - corners[:, 0]
    e1 = corners[:, 2] - corners[:, 0]
    d = points - corners[:, 0]
    d00 = np.einsum('ij,ij->i', e0, e0)
    d01 = np.einsum('ij,ij->i', e0, e1)
    d11 = np.einsum('ij,ij->i', e1, e1)
    d20 = np.einsum('ij,ij->i', d, e0)
    d21 = np.einsum('ij,ij->i', d, e1)
    den = d00 * d11 - d01 * d01
    den = np.where(den > 0, den, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    bary = np.stack([1.0 - v - w, v, w], axis=1)
    n = vertices.shape[0]
    return SurfaceSamples(np.concatenate([np.full(n, -1), face]),
                          np.concatenate([np.arange(n), np.full(face.shape[0], -1)]),
                          np.concatenate([np.tile([1.0, 0.0, 0.0], (n, 1)), bary]))


def sample_positions(samples: SurfaceSamples, vertices: np.ndarray,
                     faces: np.ndarray) -> np.ndarray:
    """(P, 3) positions of the samples on the surface with (deformed) ``vertices``."""
    vertices = np.asarray(vertices, dtype=np.float64)
    out = np.empty((samples.face.shape[0], 3))
    is_vertex = samples.vertex >= 0
    out[is_vertex] = vertices[samples.vertex[is_vertex]]
    on_face = ~is_vertex
    corners = vertices[np.asarray(faces)[samples.face[on_face]]]
    out[on_face] = np.einsum('pk,pkj->pj', samples.bary[on_face], corners)
    return out


@njit(cache=True, nogil=True)
def sphere_gaps(points, centers, radii):
    """(P,) min over spheres of |p - c| - r, metres (negative: covered)."""
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        best = np.inf
        for s in range(centers.shape[0]):
            d = np.sqrt((points[p, 0] - centers[s, 0]) ** 2 + (points[p, 1] - centers[s, 1]) ** 2
                        + (points[p, 2] - centers[s, 2]) ** 2) - radii[s]
            if d < best:
                best = d
                if best <= 0.0:
                    break
        out[p] = best
    return out


class Coverage(NamedTuple):
    """Fraction of surface points outside every sphere and the worst distance outside (m)."""

    outside_fraction: float
    worst_outside: float


def coverage(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> Coverage:
    """Coverage of surface points (P, 3) by spheres (S, 3) / (S,), all metres."""
    gaps = sphere_gaps(np.ascontiguousarray(points, dtype=np.float64),
                       np.ascontiguousarray(centers, dtype=np.float64),
                       np.ascontiguousarray(radii, dtype=np.float64))
    return Coverage(float(np.mean(gaps > 0.0)), float(max(0.0, gaps.max())))
