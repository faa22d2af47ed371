from dftc_ros.core.spheretree.enclosing import enclosing_sphere
import numpy as np
import pytest
from reference import naive_spheretree


@pytest.mark.parametrize('seed', range(6))
def test_enclosing_sphere_is_the_smallest(seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(9, 3)) * rng.uniform(0.01, 1.0, size=3)
    key = rng.random(points.shape[0])
    centre, radius = enclosing_sphere(points, np.arange(points.shape[0]), key)
    ref_centre, ref_radius = naive_spheretree.enclosing_sphere(points)
    assert radius == pytest.approx(ref_radius, rel=1e-9)
    assert np.allclose(centre, ref_centre, atol=1e-9 * ref_radius)
    assert np.all(np.linalg.norm(points - centre, axis=1) <= radius * (1 + 1e-12))


def test_degenerate_point_sets_are_still_enclosed():
    grid = np.array([[x, y, 0.0] for x in range(4) for y in range(4)], dtype=float)  # coplanar
    line = np.array([[t, 2 * t, 3 * t] for t in range(7)], dtype=float)               # collinear
    same = np.zeros((5, 3))
    for points in (grid, line, same):
        key = np.random.default_rng(1).random(points.shape[0])
        centre, radius = enclosing_sphere(points, np.arange(points.shape[0]), key)
        assert np.all(np.linalg.norm(points - centre, axis=1) <= radius * (1 + 1e-12) + 1e-15)
        assert radius == pytest.approx(naive_spheretree.enclosing_sphere(points)[1], abs=1e-9)
