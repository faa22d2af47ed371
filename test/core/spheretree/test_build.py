from dftc_ros.core.errors import PreparationError
from dftc_ros.core.spheretree import build
from dftc_ros.core.spheretree.coverage import coverage
from dftc_ros.core.spheretree.layout import validate_tree
from dftc_ros.core.spheretree.sampling import sample_surface
import numpy as np
import pytest
from spheretree_support import QUICK, SHAPES, SHARED, SHARED_MODELS


def _assert_every_level_covers(tree, vertices, faces):
    # dense check points, independent of the builder's samples: 60k area samples + vertices
    points, _ = sample_surface(vertices, faces, 60000, 2, seed=12345)
    for level in range(tree.depth + 1):
        a, b = tree.level_offsets[level], tree.level_offsets[level + 1]
        result = coverage(points, tree.rest_centers[a:b], tree.rest_radii[a:b])
        assert result.outside_fraction == 0.0, (level, result)


@pytest.mark.parametrize('kind', SHAPES)
def test_medial_tree_covers_every_procedural_shape_on_every_level(kind, objects):
    dense, coarse = objects(kind)
    tree, info = build.build_sphere_tree_with_info(dense.vertices, dense.faces,
                                                   coarse.vertices, QUICK)
    validate_tree(tree, coarse.vertices.shape[0])
    assert tree.depth == QUICK.depth
    assert int(tree.child_count.max()) <= QUICK.branching
    counts = np.diff(tree.level_offsets)
    assert counts[1] <= 8 and counts[2] <= 64 and counts[2] > 8
    _assert_every_level_covers(tree, dense.vertices, dense.faces)
    # leaves must be tighter than the root: the tree is worth descending
    assert tree.rest_radii[tree.level_offsets[2]:].max() < tree.rest_radii[0]
    assert info['build_s'] > 0


@pytest.mark.parametrize('method', ['octree', 'kmeans'])
@pytest.mark.parametrize('kind', ['capsule', 'torus'])
def test_baseline_trees_cover_too(kind, method, objects):
    dense, coarse = objects(kind)
    tree = build.build_sphere_tree(dense.vertices, dense.faces, coarse.vertices, QUICK,
                                   method=method)
    validate_tree(tree, coarse.vertices.shape[0])
    _assert_every_level_covers(tree, dense.vertices, dense.faces)


@pytest.mark.shared_meshes
@pytest.mark.skipif(not SHARED.is_dir(), reason='shared bunny/dragon models absent')
@pytest.mark.parametrize('name', SHARED_MODELS)
def test_medial_tree_covers_the_shared_models(name, objects):
    dense, coarse = objects(name)
    params = build.TreeParams(depth=2, surface_samples=2000, medial_samples=500,
                              adaptive_rounds=1, distance_grid_cells=48, sphere_samples=1)
    tree = build.build_sphere_tree(dense.vertices, dense.faces, coarse.vertices, params)
    validate_tree(tree, coarse.vertices.shape[0])
    _assert_every_level_covers(tree, dense.vertices, dense.faces)


def test_parameters_are_validated_with_their_names():
    with pytest.raises(ValueError, match='branching'):
        build.TreeParams(branching=1)
    with pytest.raises(ValueError, match='depth'):
        build.TreeParams(depth=9)
    with pytest.raises(ValueError, match='reduction'):
        build.TreeParams(reduction='magic')
    with pytest.raises(ValueError, match='level_spheres'):
        build.TreeParams(depth=2, level_spheres=(8, 65))
    with pytest.raises(ValueError, match='surface_samples'):
        build.TreeParams(surface_samples=10.5)
    assert build.TreeParams(level_spheres=[8, 56, 440]).budgets() == (8, 56, 440)


def test_cache_key_is_stable_and_tracks_every_field():
    a, b = build.TreeParams(), build.TreeParams()
    assert a.cache_key() == b.cache_key()
    assert set(a.cache_key()) == set(build.TreeParams.field_names())
    assert build.TreeParams(seed=1).cache_key() != a.cache_key()


def test_unusable_input_names_the_source():
    vertices = np.zeros((4, 3))
    faces = np.array([[0, 1, 2]])
    with pytest.raises(PreparationError, match='my object'):
        build.build_sphere_tree(vertices, faces, vertices, source='my object')
    with pytest.raises(ValueError, match='method'):
        build.build_levels(vertices, np.zeros((4, 3), dtype=int), build.TreeParams(),
                           method='bsp')


@pytest.mark.parametrize('reduction', ['merge', 'burst', 'best'])
def test_merge_burst_and_best_reductions_build_covering_trees(reduction, objects):
    dense, coarse = objects('capsule')
    params = build.TreeParams(depth=2, surface_samples=2000, medial_samples=500,
                              adaptive_rounds=1, distance_grid_cells=48, sphere_samples=1,
                              reduction=reduction)
    tree = build.build_sphere_tree(dense.vertices, dense.faces, coarse.vertices, params)
    validate_tree(tree, coarse.vertices.shape[0])
    assert np.diff(tree.level_offsets)[2] <= 64
    _assert_every_level_covers(tree, dense.vertices, dense.faces)
