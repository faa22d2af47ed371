"""Associate every sphere with the coarse vertices that drive its updates (paper Sec. 4.4).

V_i is the set of the ``count`` coarse vertices closest to the rest centre of sphere i. The
paper's improvement over BD-trees is that spheres enclosing no coarse vertex still get a set:
nearest neighbours always exist, whatever the sphere's size. Ties are broken by vertex index,
so the sets are deterministic.
"""

from dftc_ros.core.spheretree.layout import SphereTree, with_associations
import numpy as np
from scipy.spatial import cKDTree


def nearest_vertices(centers: np.ndarray, coarse_rest_vertices: np.ndarray,
                     count: int) -> np.ndarray:
    """(S, k) int64: the k = min(count, M) coarse vertices nearest each centre, nearest first.

    centers: (S, 3) float64, metres. coarse_rest_vertices: (M, 3) float64, metres.
    """
    coarse = np.asarray(coarse_rest_vertices, dtype=np.float64).reshape(-1, 3)
    if coarse.shape[0] == 0:
        raise ValueError('the coarse model has no vertices to associate spheres with')
    if count < 1:
        raise ValueError(f'vertices_per_sphere must be >= 1, got {count}')
    k = min(int(count), coarse.shape[0])
    dist, idx = cKDTree(coarse).query(np.asarray(centers, dtype=np.float64).reshape(-1, 3), k=k)
    idx = np.asarray(idx).reshape(-1, k)
    dist = np.asarray(dist).reshape(-1, k)
    # stable tie break by index: sort by (distance, index)
    order = np.lexsort((idx, dist), axis=1) if k > 1 else np.zeros_like(idx)
    return np.take_along_axis(idx, order, axis=1).astype(np.int64)


def associate(tree: SphereTree, coarse_rest_vertices: np.ndarray, count: int) -> SphereTree:
    """Return ``tree`` with V_i = the ``count`` coarse vertices nearest each rest centre."""
    near = nearest_vertices(tree.rest_centers, coarse_rest_vertices, count)
    return with_associations(tree, list(near), coarse_rest_vertices)
