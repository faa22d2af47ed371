"""How tightly a sphere tree fits its object: the toolkit's error measure and volume outside.

Error of one sphere (Bradshaw's toolkit, ``SESphPt``): sample points over the sphere's surface;
of those lying outside the object, the largest distance to the object's surface (0 when every
sample is inside). Per level: worst, mean and best over the level's spheres. Distances are
exact (closest point on the triangles, sign from pseudo-normals) and reported in the toolkit's
units: the model scaled so the largest side of its bounding box is 2000.

Volume outside: the volume of the union of a level's spheres that lies outside the object,
estimated on a regular grid of sample points (cell centres) over the union's bounding box.
"""

from typing import Dict, List, Optional

from dftc_ros.core.spheretree.mesh_query import build_mesh_query, MeshQuery, \
    signed_distance_point
from dftc_ros.core.spheretree.sampling import sphere_directions
from numba import njit
import numpy as np

TOOLKIT_EXTENT = 2000.0
TOOLKIT_SPHERE_SUBDIVISIONS = 1   # 42 points, the toolkit's testerLevels 2


def toolkit_scale(vertices: np.ndarray) -> float:
    """Factor from metres to toolkit units: 2000 / largest bounding-box side."""
    extent = float(np.ptp(np.asarray(vertices, dtype=np.float64), axis=0).max())
    if not extent > 0.0:
        raise ValueError('the surface has zero extent')
    return TOOLKIT_EXTENT / extent


@njit(cache=True, nogil=True)
def sphere_errors_kernel(q, centers, radii, directions, out):
    """out[s] = largest outside distance (metres) of the sampled sphere s; -1 if r < 0."""
    for s in range(centers.shape[0]):
        r = radii[s]
        if r < 0.0:
            out[s] = -1.0
            continue
        worst = 0.0
        for d in range(directions.shape[0]):
            v = signed_distance_point(q, centers[s, 0] + r * directions[d, 0],
                                      centers[s, 1] + r * directions[d, 1],
                                      centers[s, 2] + r * directions[d, 2])
            if v > worst:
                worst = v
        out[s] = worst


def sphere_errors(q: MeshQuery, centers: np.ndarray, radii: np.ndarray,
                  subdivisions: int = TOOLKIT_SPHERE_SUBDIVISIONS) -> np.ndarray:
    """(S,) float64 error of every sphere, metres (-1 marks an empty slot, r < 0).

    centers: (S, 3) float64, metres. radii: (S,) float64, metres. subdivisions: icosphere
    level of the sphere samples (1 = 42 points as the toolkit, 2 = 162, 3 = 642).
    """
    centers = np.ascontiguousarray(centers, dtype=np.float64).reshape(-1, 3)
    radii = np.ascontiguousarray(radii, dtype=np.float64).reshape(-1)
    out = np.empty(radii.shape[0])
    sphere_errors_kernel(q, centers, radii, sphere_directions(subdivisions), out)
    return out


@njit(cache=True, nogil=True)
def _volume_outside_kernel(q, centers, radii, lo, h, dims):
    inside_union = 0
    outside_object = 0
    for i in range(dims[0]):
        x = lo[0] + (i + 0.5) * h
        for j in range(dims[1]):
            y = lo[1] + (j + 0.5) * h
            for k in range(dims[2]):
                z = lo[2] + (k + 0.5) * h
                hit = False
                for s in range(centers.shape[0]):
                    r = radii[s]
                    if r < 0.0:
                        continue
                    if ((x - centers[s, 0]) ** 2 + (y - centers[s, 1]) ** 2
                            + (z - centers[s, 2]) ** 2 <= r * r):
                        hit = True
                        break
                if hit:
                    inside_union += 1
                    if signed_distance_point(q, x, y, z) > 0.0:
                        outside_object += 1
    return inside_union, outside_object


def volume_outside(q: MeshQuery, centers: np.ndarray, radii: np.ndarray,
                   cells: int = 64):
    """Volume of the spheres' union outside the object, and of the union, cubic metres.

    cells: grid cells along the largest side of the union's bounding box (sample spacing).
    """
    centers = np.ascontiguousarray(centers, dtype=np.float64).reshape(-1, 3)
    radii = np.ascontiguousarray(radii, dtype=np.float64).reshape(-1)
    real = radii >= 0.0
    lo = (centers[real] - radii[real, None]).min(axis=0)
    hi = (centers[real] + radii[real, None]).max(axis=0)
    h = float((hi - lo).max()) / cells
    dims = np.maximum(1, np.ceil((hi - lo) / h)).astype(np.int64)
    union, outside = _volume_outside_kernel(q, centers, radii, lo, h, dims)
    cell = h ** 3
    return outside * cell, union * cell


def evaluate_levels(vertices: np.ndarray, faces: np.ndarray, centers: np.ndarray,
                    radii: np.ndarray, level_offsets: np.ndarray,
                    subdivisions: int = TOOLKIT_SPHERE_SUBDIVISIONS, volume_cells: int = 64,
                    query: Optional[MeshQuery] = None) -> List[Dict[str, float]]:
    """Per level: spheres, worst / mean / best error (toolkit units), volume outside.

    Empty slots (r < 0) are skipped. volume_outside_m3 and union_volume_m3 in cubic metres,
    volume_outside_ratio relative to the object's volume.
    """
    q = query if query is not None else build_mesh_query(vertices, faces)
    scale = toolkit_scale(vertices)
    errors = sphere_errors(q, centers, radii, subdivisions)
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    object_volume = float(np.einsum('ij,ij->i', corners[:, 0],
                                    np.cross(corners[:, 1], corners[:, 2])).sum() / 6.0)
    rows = []
    for level in range(len(level_offsets) - 1):
        a, b = int(level_offsets[level]), int(level_offsets[level + 1])
        e = errors[a:b]
        e = e[e >= 0.0] * scale
        outside, union = volume_outside(q, centers[a:b], radii[a:b], volume_cells)
        rows.append({
            'level': level,
            'spheres': int(e.shape[0]),
            'worst_error': float(e.max()) if e.size else float('nan'),
            'mean_error': float(e.mean()) if e.size else float('nan'),
            'best_error': float(e.min()) if e.size else float('nan'),
            'volume_outside_m3': outside,
            'union_volume_m3': union,
            'volume_outside_ratio': outside / object_volume if object_volume > 0 else 0.0,
        })
    return rows
