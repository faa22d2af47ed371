from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.spheretree import coverage
import numpy as np
from reference import naive_spheretree


def test_gaps_match_the_reference_and_coverage_counts_outside_points():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(300, 3))
    centers = rng.normal(size=(7, 3))
    radii = rng.uniform(0.2, 0.9, size=7)
    gaps = coverage.sphere_gaps(points, centers, radii)
    expected = naive_spheretree.coverage_gaps(points, centers, radii)
    inside = expected <= 0
    assert np.all((gaps <= 0) == inside)
    assert np.allclose(gaps[~inside], expected[~inside])
    result = coverage.coverage(points, centers, radii)
    assert result.outside_fraction == np.mean(~inside)
    assert result.worst_outside == expected.max()


def test_samples_follow_the_surface_when_it_moves():
    vertices, faces = make_shape('torus')
    samples = coverage.surface_samples(vertices, faces, 5000)
    rest = coverage.sample_positions(samples, vertices, faces)
    assert rest.shape[0] >= 5000 + vertices.shape[0]
    assert np.allclose(samples.bary.sum(axis=1), 1.0) and np.all(samples.bary >= -1e-12)
    # an affine map of the vertices maps every sample the same way (barycentric invariance)
    matrix = np.array([[1.2, 0.1, 0.0], [0.0, 0.8, 0.3], [0.2, 0.0, 1.1]])
    moved = coverage.sample_positions(samples, vertices @ matrix.T + 0.5, faces)
    assert np.allclose(moved, rest @ matrix.T + 0.5)
