"""Meshes of the validation report: a mirror-symmetric box mesh and a tetrahedralized sphere.

The shipped ``box_tet_mesh`` splits every cell along one diagonal (a bias the coarse-model work
removes); the validation needs a mesh without a preferred direction, so each cell here is cut
into 24 tets around its centre and face centres (symmetric under every mirror of the box).
"""

import numpy as np


def symmetric_box_mesh(size, cells):
    """Return (vertices (M, 3) m, tets (T, 4) int32) of a box from the origin, 24 tets a cell.

    size: (3,) edge lengths, m. cells: (3,) cell counts.
    """
    size = np.asarray(size, dtype=np.float64)
    nx, ny, nz = (int(c) for c in cells)
    step = size / np.array([nx, ny, nz])
    index = {}
    points = []

    def vertex(key):
        # keys on the half-cell lattice: doubled integer coordinates
        if key not in index:
            index[key] = len(points)
            points.append(np.array(key, dtype=np.float64) * step / 2.0)
        return index[key]

    tets = []
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                base = np.array([2 * i, 2 * j, 2 * k])
                centre = vertex(tuple(base + 1))
                for axis in range(3):
                    for side in (0, 2):
                        face = base + 1
                        face[axis] = base[axis] + side
                        middle = vertex(tuple(face))
                        u, w = [a for a in range(3) if a != axis]
                        corners = []
                        for du, dw in ((0, 0), (2, 0), (2, 2), (0, 2)):
                            c = face.copy()
                            c[u] = base[u] + du
                            c[w] = base[w] + dw
                            corners.append(vertex(tuple(c)))
                        for q in range(4):
                            tets.append([centre, middle, corners[q], corners[(q + 1) % 4]])
    vertices = np.array(points)
    tets = np.array(tets, dtype=np.int32)
    corners = vertices[tets]
    volume = np.einsum('ti,ti->t', np.cross(corners[:, 1] - corners[:, 0],
                                            corners[:, 2] - corners[:, 0]),
                       corners[:, 3] - corners[:, 0])
    flip = volume < 0.0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return vertices, tets


def sphere_mesh(radius: float, subdivisions: int = 2):
    """Return (vertices (M, 3) m, tets (T, 4) int32) of a ball centred at the origin.

    The surface is an icosphere; tetgen fills it with quality tets (radius-edge 1.5).
    """
    import tetgen
    import trimesh

    surface = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    generator = tetgen.TetGen(np.asarray(surface.vertices), np.asarray(surface.faces))
    vertices, tets = generator.tetrahedralize(order=1, minratio=1.5, quality=True)[:2]
    return np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(
        tets, dtype=np.int32)
