"""Sphere update of a rigid (kinematic, rigid or static) object's tree from its coarse vertices.

The collision side only sees coarse vertex positions, so a rigid object's pose is recovered
by the best rigid fit of its rest vertices to them (Kabsch: the rotation from the SVD of the
3x3 cross-covariance, a reflection turned into a rotation), and its rest sphere centres are
moved by that pose; radii do not change. One numba call instead of the numpy
``fit_rigid_pose`` + matrix product (~38 us of Python and small-array overhead per query on
the tool of ``tool_press``, ~5 us here); ``fit_rigid_pose`` in ``core/plan.py`` is the
reference the tests compare against.
"""

from numba import njit
import numpy as np


@njit(cache=True, nogil=True)
def move_rigid_tree(rest_vertices, vertices, rest_centers, centers):
    """Write ``centers`` = rest_centers moved by the best rigid fit of rest_vertices to vertices.

    rest_vertices / vertices: (M, 3) float64 rest and current coarse positions (M >= 1);
    rest_centers / centers: (S, 3) float64 rest and output sphere centres, metres.
    """
    count = rest_vertices.shape[0]
    rest_mean = np.zeros(3)
    mean = np.zeros(3)
    for i in range(count):
        for j in range(3):
            rest_mean[j] += rest_vertices[i, j]
            mean[j] += vertices[i, j]
    rest_mean /= count
    mean /= count
    covariance = np.zeros((3, 3))
    for i in range(count):
        for j in range(3):
            offset = rest_vertices[i, j] - rest_mean[j]
            for k in range(3):
                covariance[j, k] += offset * (vertices[i, k] - mean[k])
    u, _, vt = np.linalg.svd(covariance)
    rotation = vt.T @ u.T
    if np.linalg.det(rotation) < 0.0:
        for k in range(3):
            vt[2, k] = -vt[2, k]
        rotation = vt.T @ u.T
    origin = mean - rotation @ rest_mean
    for i in range(rest_centers.shape[0]):
        x, y, z = rest_centers[i, 0], rest_centers[i, 1], rest_centers[i, 2]
        for j in range(3):
            centers[i, j] = (origin[j] + rotation[j, 0] * x + rotation[j, 1] * y
                             + rotation[j, 2] * z)
