from dftc_ros.core.spheretree.associate import associate, nearest_vertices
from dftc_ros.core.spheretree.layout import tree_from_levels, validate_tree
import numpy as np
import pytest


def test_each_sphere_gets_its_nearest_coarse_vertices_even_far_away():
    rng = np.random.default_rng(0)
    coarse = rng.normal(size=(30, 3))
    centers = [np.array([[10.0, 0, 0]]), rng.normal(size=(4, 3))]  # the root is far away
    tree = tree_from_levels(centers, [np.array([0.1]), np.full(4, 0.01)],
                            [np.array([-1]), np.zeros(4, dtype=int)])
    tree = associate(tree, coarse, 5)
    validate_tree(tree, coarse.shape[0])
    for s in range(tree.sphere_count):
        ids = tree.assoc_vertices[tree.assoc_start[s]:tree.assoc_start[s + 1]]
        d = np.linalg.norm(coarse - tree.rest_centers[s], axis=1)
        assert set(ids) == set(np.argsort(d)[:5])
        assert np.allclose(tree.assoc_rest_distance[tree.assoc_start[s]:tree.assoc_start[s + 1]],
                           d[ids])
    with pytest.raises(ValueError):
        nearest_vertices(np.zeros((1, 3)), coarse, 0)
