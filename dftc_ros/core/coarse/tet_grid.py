"""Structured tetrahedral meshes of cube cells (boxes for tests and benchmarks, lattices).

Splits of a cell of a regular grid (the first two conforming and mirror-symmetric):

* ``'kuhn'`` -- the six tetrahedra of the Kuhn (Freudenthal) subdivision along a main
  diagonal, *mirrored* in every axis in which the cell index is odd. Every face diagonal of a
  cell then matches its neighbour's (both see the same mirroring in the two face axes), and the
  mesh is symmetric under reflection in the grid planes and under axis permutations, so a
  square beam bends the same way in both directions. (Splitting every cell along the same
  diagonal makes a cantilever bend sideways by up to 26 % of its deflection.)
  Radius ratio 0.717 for a cube cell.
* ``'five'`` -- five tetrahedra: one central regular tetrahedron on four alternate corners and
  four corner tetrahedra; cells with odd ``i + j + k`` use the mirror image, so that face
  diagonals match. Radius ratio 0.732 (corners) and 1 (centre) for a cube cell.
* ``'uniform'`` -- the unmirrored Kuhn split, every cell along the same diagonal: conforming
  but anisotropic (a 10 x 1 x 1 cantilever bends 24 % sideways). Kept for comparison and for
  tests whose tolerances were tuned on it.

Measured cantilever (10 x 1 x 1 cells, tip load): sideways / vertical deflection 0.029 with
'five', 0.24 with 'kuhn' and 'uniform'; at 3 x 3 cells across, 0.0002 / 0.009 / larger.
"""

from typing import Sequence, Tuple

from dftc_ros.core.errors import MeshError
import numpy as np

_KUHN_PATHS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))

# Five-split of the cell with even i + j + k: local corners as (x, y, z) bits.
_FIVE_EVEN = (((0, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)),
              ((1, 0, 0), (0, 0, 0), (1, 1, 0), (1, 0, 1)),
              ((0, 1, 0), (0, 0, 0), (0, 1, 1), (1, 1, 0)),
              ((0, 0, 1), (0, 0, 0), (1, 0, 1), (0, 1, 1)),
              ((1, 1, 1), (1, 1, 0), (0, 1, 1), (1, 0, 1)))

#: Tetrahedra per cell of each split.
SPLITS = {'kuhn': 6, 'five': 5, 'uniform': 6}


def _local_tets(split: str) -> np.ndarray:
    """(P, 4, 3) corner bits of the P tets of a cell with even indices (unmirrored)."""
    if split == 'five':
        return np.array(_FIVE_EVEN, dtype=np.int64)
    tets = []
    for path in _KUHN_PATHS:
        corner = [0, 0, 0]
        chain = [tuple(corner)]
        for axis in path:
            corner[axis] = 1
            chain.append(tuple(corner))
        tets.append(chain)
    return np.array(tets, dtype=np.int64)


def split_cells(ijk: np.ndarray, vertex_shape: Sequence[int], split: str = 'five',
                positions: np.ndarray = None) -> np.ndarray:
    """Return (T, 4) int64 lattice vertex ids of the tets of the cells ``ijk`` (C, 3).

    vertex_shape: (3,) lattice vertices per axis; vertex (a, b, c) has id
    ``(a * vertex_shape[1] + b) * vertex_shape[2] + c``. split: 'five' (5 tets per cell),
    'kuhn' or 'uniform' (6). positions: optional (V, 3) lattice vertex positions; when given,
    the tets are oriented positively ((b-a) . ((c-a) x (d-a)) > 0) for them, else for the
    unit lattice.
    Cells come in order, ``SPLITS[split]`` consecutive tets each.
    """
    if split not in SPLITS:
        raise MeshError('split_cells', f'split {split!r}', 'expected one of ' +
                        ', '.join(sorted(SPLITS)))
    ijk = np.asarray(ijk, dtype=np.int64).reshape(-1, 3)
    local = _local_tets(split)  # (P, 4, 3)
    if split == 'five':
        mirror = np.zeros_like(ijk)
        mirror[:, 0] = ijk.sum(axis=1) % 2
    elif split == 'kuhn':
        mirror = ijk % 2
    else:
        mirror = np.zeros_like(ijk)
    # corner bits of every tet of every cell, mirrored where needed: (C, P, 4, 3)
    bits = np.where(mirror[:, None, None, :] == 1, 1 - local[None], local[None])
    corners = ijk[:, None, None, :] + bits
    shape = np.asarray(vertex_shape, dtype=np.int64)
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    tets = (corners @ strides).reshape(-1, 4)
    points = (corners.reshape(-1, 4, 3).astype(np.float64) if positions is None
              else np.asarray(positions, dtype=np.float64)[tets])
    signed = np.einsum('ij,ij->i', points[:, 1] - points[:, 0],
                       np.cross(points[:, 2] - points[:, 0], points[:, 3] - points[:, 0]))
    flip = signed < 0
    tets[flip, 2], tets[flip, 3] = tets[flip, 3].copy(), tets[flip, 2].copy()
    return tets


def box_tet_mesh(size: Sequence[float] = (0.1, 0.1, 0.1),
                 cells: Sequence[int] = (2, 2, 2),
                 origin: Sequence[float] = (0.0, 0.0, 0.0),
                 split: str = 'five') -> Tuple[np.ndarray, np.ndarray]:
    """Return (vertices (M, 3) float64 metres, tets (T, 4) int32) of a box.

    size: (3,) edge lengths, m, > 0. cells: (3,) cells per axis, >= 1. origin: (3,) position
    of the minimum corner, m. split: 'five' (T = 5 * prod(cells), the default: a cantilever
    of one cell's cross-section bends 3 % sideways, 0.02 % at 3 x 3) or 'kuhn' (mirrored,
    T = 6 * prod(cells); 24 % sideways at one cell, exact symmetry only for even counts) or
    'uniform' (the old single-diagonal split, T = 6 * prod(cells)).
    Tets are positively oriented.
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
    tets = split_cells(ijk, (nx + 1, ny + 1, nz + 1), split, vertices)
    return vertices, tets.astype(np.int32)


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
