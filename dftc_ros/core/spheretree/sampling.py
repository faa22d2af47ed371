"""Deterministic samples: points on a triangle surface and directions on the unit sphere."""

from dftc_ros.core.errors import MeshError
import numpy as np
import trimesh

# Additive recurrence of the plastic number (Roberts' R2 sequence): well-spread 2-D points.
_R2_ALPHA = np.array([0.7548776662466927, 0.5698402909980532])


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 triangle areas, square metres."""
    corners = vertices[faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    return 0.5 * np.linalg.norm(cross, axis=1)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int, min_per_face: int = 1,
                   seed: int = 0, include_vertices: bool = True):
    """Spread about ``count`` points over the surface in proportion to area.

    Every face gets at least ``min_per_face`` points, placed by a low-discrepancy sequence
    folded into the triangle (no clumps); the mesh vertices are added when
    ``include_vertices``. Deterministic for a given seed.

    vertices: (N, 3) float, metres. faces: (F, 3) int.
    Returns points (P, 3) float64 metres and face (P,) int64 (-1 for a mesh vertex).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if count < 0 or min_per_face < 0:
        raise ValueError(f'count {count} and min_per_face {min_per_face} must be >= 0')
    area = face_areas(vertices, faces)
    total = area.sum()
    if not total > 0.0:
        raise MeshError('surface', 'total triangle area is zero: nothing to sample')
    per_face = np.maximum(min_per_face, np.floor(area / total * count + 0.5)).astype(np.int64)
    rng = np.random.default_rng(seed)
    owner = np.repeat(np.arange(faces.shape[0]), per_face)
    index = np.arange(owner.shape[0]) - np.repeat(np.cumsum(per_face) - per_face, per_face)
    offset = rng.random((faces.shape[0], 2))
    uv = np.mod(offset[owner] + (index[:, None] + 1) * _R2_ALPHA, 1.0)
    fold = uv.sum(axis=1) > 1.0
    uv[fold] = 1.0 - uv[fold]
    corners = vertices[faces[owner]]
    points = (corners[:, 0] + uv[:, :1] * (corners[:, 1] - corners[:, 0])
              + uv[:, 1:] * (corners[:, 2] - corners[:, 0]))
    if include_vertices:
        used = np.unique(faces)
        points = np.concatenate([vertices[used], points])
        owner = np.concatenate([np.full(used.shape[0], -1, dtype=np.int64), owner])
    return np.ascontiguousarray(points), owner.astype(np.int64)


def sphere_directions(subdivisions: int) -> np.ndarray:
    """Return unit vectors (D, 3) float64: the vertices of an icosphere.

    subdivisions 0, 1, 2, 3 give 12, 42, 162, 642 directions (the toolkit's ``testerLevels``
    L uses subdivisions L - 1: its default 2 is 42 points).
    """
    if not 0 <= subdivisions <= 5:
        raise ValueError(f'sphere sample subdivisions {subdivisions} outside [0, 5]')
    v = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0).vertices
    return np.ascontiguousarray(v / np.linalg.norm(v, axis=1, keepdims=True))
