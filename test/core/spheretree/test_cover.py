from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.spheretree import cover
from dftc_ros.core.spheretree.coverage import coverage
from dftc_ros.core.spheretree.sampling import sample_surface
import numpy as np
import pytest


def test_a_gap_between_sample_points_is_found_and_closed():
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    # one sphere per corner: the corners are covered, the middle of every face is not
    centers = vertices.copy()
    radii = np.full(4, 0.6)
    _, report = cover.certify_cover(vertices, faces, centers, radii, 1e-3, fix=False)
    assert report.fixes > 0
    fixed, report = cover.certify_cover(vertices, faces, centers, radii, 1e-3)
    assert np.all(fixed >= radii) and np.any(fixed > radii)
    points, _ = sample_surface(vertices, faces, 20000, 5)
    assert coverage(points, centers, fixed).outside_fraction == 0.0
    _, again = cover.certify_cover(vertices, faces, centers, fixed, 1e-3, fix=False)
    assert again.fixes == 0


def test_covering_spheres_are_left_alone():
    vertices, faces = make_shape('blob')
    radii = np.array([0.2])
    out, report = cover.certify_cover(vertices, faces, np.zeros((1, 3)), radii, 1e-4)
    assert report.fixes == 0 and out[0] == radii[0]
    with pytest.raises(ValueError):
        cover.certify_cover(vertices, faces, np.zeros((1, 3)), radii, 0.0)
