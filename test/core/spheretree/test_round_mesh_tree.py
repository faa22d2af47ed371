"""A coarse round mesh whose medial axis is one point still gets a sphere tree (no crash).

On a 320-triangle icosphere the medial levels come out with fewer spheres below than above
(one leaf covers a sphere); the link step's random restarts then asked for more distinct seeds
than there were children and the build died with numpy's 'Cannot take a larger sample than
population'.
"""

from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseParams
from dftc_ros.core.mesh.mesh_io import load_mesh
from dftc_ros.core.spheretree import build as tree_build
import numpy as np
import trimesh


def test_a_coarse_icosphere_gets_a_consistent_tree_that_covers_it(tmp_path):
    path = tmp_path / 'ball.obj'
    trimesh.creation.icosphere(subdivisions=2, radius=0.03).export(str(path))
    dense = load_mesh(str(path))
    coarse = build_coarse_model(dense, CoarseParams())
    params = tree_build.TreeParams(branching=8, depth=3, surface_samples=3000,
                                   medial_samples=500, adaptive_rounds=1)
    tree, _ = tree_build.build_sphere_tree_with_info(dense.vertices, dense.faces,
                                                     coarse.vertices, params, 'medial')
    parent, level = tree.parent, tree.level
    assert parent[0] == -1 and level.max() == 3
    for i in range(1, tree.sphere_count):   # every sphere hangs below one on the level above
        assert level[parent[i]] == level[i] - 1
        first, count = tree.first_child[parent[i]], tree.child_count[parent[i]]
        assert first <= i < first + count
    leaves = np.flatnonzero(level == 3)
    assert leaves.size >= 1 and np.all(tree.child_count[leaves] == 0)
    # the leaves cover every dense vertex (to a tenth of a millimetre)
    gap = np.linalg.norm(dense.vertices[:, None, :] - tree.rest_centers[leaves][None], axis=2)
    assert np.all((gap - tree.rest_radii[leaves][None]).min(axis=1) < 1e-4)


def test_preparation_replaces_a_one_leaf_medial_tree_by_the_octree_and_says_so(tmp_path):
    # the one-leaf medial tree above put every contact force of a 3 cm ball on the few
    # vertices of that leaf: 1.2-3.6 kN and 75-167 m/s against 0.8 N for a finer icosphere
    from dftc_ros.core.prepare import prepare_object, PreparedCache
    from dftc_ros.core.scene import scene_from_mapping

    path = tmp_path / 'ball.obj'
    trimesh.creation.icosphere(subdivisions=2, radius=0.03).export(str(path))
    tree = {'branching': 8, 'depth': 3, 'surface_samples': 3000, 'medial_samples': 500,
            'adaptive_rounds': 1}
    scene = scene_from_mapping({'objects': [
        {'name': 'ball', 'mesh': str(path), 'sphere_tree': tree}]}, str(tmp_path / 's.yaml'))
    cache = PreparedCache(tmp_path / 'cache')
    for _ in range(2):  # built, then loaded from the cache with its note
        prepared = prepare_object(scene.objects[0], cache=cache)
        level = prepared.tree.level
        assert (level == 3).sum() >= 8
        assert any('built the octree tree instead' in n for n in prepared.coarse.notes)
    assert prepared.stages['tree'].cache_hit
