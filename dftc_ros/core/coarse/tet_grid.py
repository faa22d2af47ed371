"""Structured tetrahedral meshes of boxes (for tests, studies and benchmarks).

Each grid cell is split into the six tetrahedra of the Kuhn (Freudenthal) subdivision along
its main diagonal, so neighbouring cells share faces and every tet has the same shape.
"""

from typing import Sequence, Tuple

from dftc_ros.core.errors import MeshError
import numpy as np

_KUHN_PATHS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))


def box_tet_mesh(size: Sequence[float] = (0.1, 0.1, 0.1),
                 cells: Sequence[int] = (2, 2, 2),
                 origin: Sequence[float] = (0.0, 0.0, 0.0)) -> Tuple[np.ndarray, np.ndarray]:
    """Return (vertices (M, 3) float64 metres, tets (T, 4) int32) of a box.

    size: (3,) edge lengths, m, > 0. cells: (3,) cells per axis, >= 1; T = 6 * prod(cells).
    origin: (3,) position of the minimum corner, m. Tets are positively oriented.
    """
    size = np.asarray(size, dtype=np.float64)
    cells = np.asarray(cells)
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise MeshError('box_tet_mesh', f'size {size.tolist()}', 'expected three lengths > 0 m')
    if cells.shape != (3,) or np.any(cells < 1) or not np.issubdtype(cells.dtype, np.integer):
        raise MeshError('box_tet_mesh', f'cells {cells.tolist()}', 'expected three ints >= 1')
    nx, ny, nz = (int(c) for c in cells)
    axes = [np.linspace(0.0, size[a], int(cells[a]) + 1) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1)
    vertices = grid.reshape(-1, 3) + np.asarray(origin, dtype=np.float64)
    ijk = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing='ij'),
                   axis=-1).reshape(-1, 3)
    strides = np.array([(ny + 1) * (nz + 1), nz + 1, 1])
    tets = []
    for path in _KUHN_PATHS:
        corner = ijk.copy()
        chain = [corner @ strides]
        for axis in path:
            corner = corner.copy()
            corner[:, axis] += 1
            chain.append(corner @ strides)
        tets.append(np.stack(chain, axis=1))
    tets = np.concatenate(tets).astype(np.int32)
    corners = vertices[tets]
    signed = np.einsum('ij,ij->i', corners[:, 1] - corners[:, 0],
                       np.cross(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 0]))
    flip = signed < 0
    tets[flip, 2], tets[flip, 3] = tets[flip, 3].copy(), tets[flip, 2].copy()
    return vertices, tets


def boundary_vertices(tets: np.ndarray) -> np.ndarray:
    """Return (K,) int64 sorted indices of the vertices on the boundary of a tet mesh.

    A boundary face is a tet face that belongs to exactly one tet.
    """
    tets = np.asarray(tets)
    faces = np.concatenate([tets[:, [1, 2, 3]], tets[:, [0, 3, 2]], tets[:, [0, 1, 3]],
                            tets[:, [0, 2, 1]]])
    keys = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    boundary = faces[counts[inverse.ravel()] == 1]
    return np.unique(boundary).astype(np.int64)
