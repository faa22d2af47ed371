"""Plain-numpy generalized winding numbers (the reference for ``core.mesh.winding``).

Solid angle of each triangle by the half-angle formula of Van Oosterom and Strackee, all
triangles at once, one point at a time.
"""

import numpy as np


def winding_number(vertices, faces, point):
    """Return the winding number of one point (float)."""
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)] - np.asarray(point, dtype=float)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum('ij,ij->i', a, np.cross(b, c))
    dot = (la * lb * lc + np.einsum('ij,ij->i', a, b) * lc + np.einsum('ij,ij->i', b, c) * la
           + np.einsum('ij,ij->i', c, a) * lb)
    return float(np.sum(2.0 * np.arctan2(det, dot)) / (4.0 * np.pi))
