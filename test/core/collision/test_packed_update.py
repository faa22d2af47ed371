"""The packed (all objects in one call) heuristic update equals the per-object kernel."""

from dftc_ros.core.collision.packed_update import PackedHeuristic, update_packed
from dftc_ros.core.collision.traversal import TreeSet
from dftc_ros.core.spheretree.update import bind_heuristic, update_heuristic_kernel
import numpy as np
from reference.naive_collision import blob_tree


def test_packed_update_equals_the_per_object_update():
    rng = np.random.default_rng(3)
    built = [blob_tree(30 + k, offset=rng.normal(size=3) * 0.3) for k in range(4)]
    trees = TreeSet([t for t, _ in built], [c.shape[0] for _, c in built])
    heuristic = [0, 2, 3]   # object 1 is updated some other way (e.g. rigid)
    bindings = [bind_heuristic(built[o][0], built[o][1]) for o in heuristic]
    packed = PackedHeuristic(bindings, heuristic, trees.packed.sphere_offsets,
                             trees.packed.vertex_offsets)
    moved = [c + rng.normal(scale=0.004, size=c.shape) for _, c in built]
    before = trees.centers_of(1).copy()
    update_packed(packed, np.concatenate(moved), trees.centers, trees.radii)
    for binding, obj in zip(bindings, heuristic):
        centers = np.empty_like(trees.centers_of(obj))
        radii = np.empty_like(trees.radii_of(obj))
        update_heuristic_kernel(binding, moved[obj], centers, radii)
        np.testing.assert_allclose(trees.centers_of(obj), centers, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(trees.radii_of(obj), radii, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(trees.centers_of(1), before)
