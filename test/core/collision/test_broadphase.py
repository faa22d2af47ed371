"""Tests of the broad phase against brute force and against the traversal's own answer."""

from dftc_ros.core.collision.broadphase import box_pairs, BroadPhase, candidate_pairs, sphere_pairs
from dftc_ros.core.collision.traversal import Traverser, TreeSet
from dftc_ros.core.errors import DftcError
import numpy as np
import pytest
from reference.naive_collision import blob_tree, brute_force_box_pairs


@pytest.mark.parametrize('seed', range(4))
def test_box_pairs_equal_brute_force(seed):
    rng = np.random.default_rng(seed)
    count = 80
    lower = rng.uniform(-1.0, 1.0, size=(count, 3))
    upper = lower + rng.uniform(0.0, 0.4, size=(count, 3))
    upper[::9] = lower[::9]  # degenerate (point) boxes still count
    found = box_pairs(lower, upper)
    assert found.dtype == np.int32 and np.all(found[:, 0] < found[:, 1])
    assert {tuple(p) for p in found} == brute_force_box_pairs(lower, upper)
    allowed = rng.integers(0, count, size=(300, 2))
    allowed = allowed[allowed[:, 0] != allowed[:, 1]]
    subset = box_pairs(lower, upper, allowed[:, ::-1])
    assert {tuple(p) for p in subset} == brute_force_box_pairs(lower, upper, allowed)
    margin = box_pairs(lower, upper, margin=0.1)
    assert {tuple(p) for p in margin} == brute_force_box_pairs(lower - 0.1, upper + 0.1)
    order = np.lexsort((found[:, 1], found[:, 0]))
    assert np.array_equal(order, np.arange(found.shape[0]))


def test_sphere_pairs_use_the_exact_sphere_test():
    centers = np.array([[0.0, 0.0, 0.0], [1.5, 1.5, 0.0], [1.9, 0.0, 0.0], [5.0, 0.0, 0.0]])
    radii = np.array([1.0, 1.0, 1.0, 0.5])
    # boxes of 0 and 1 overlap, the spheres do not (distance 2.12 > 2)
    assert [tuple(p) for p in sphere_pairs(centers, radii)] == [(0, 2), (1, 2)]
    wider = sphere_pairs(centers, radii, margin=0.1)
    assert [tuple(p) for p in wider] == [(0, 1), (0, 2), (1, 2)]


def test_candidates_keep_every_pair_the_traversal_finds_in_contact():
    trees_list, counts = [], []
    rng = np.random.default_rng(7)
    for k in range(7):
        tree, coarse = blob_tree(20 + k, rng.uniform(-0.25, 0.25, size=3), 4, 2, nested=False)
        trees_list.append(tree)
        counts.append(coarse.shape[0])
    trees = TreeSet(trees_list, counts)
    every = np.array([(i, j) for i in range(7) for j in range(i + 1, 7)])
    result = Traverser(trees).run(every)
    touching = {tuple(every[p]) for p in np.nonzero(result.pair_collisions)[0]}
    assert 0 < len(touching) < len(every)
    by_root = {tuple(p) for p in candidate_pairs(trees, method='root_spheres')}
    by_box = {tuple(p) for p in candidate_pairs(trees, method='aabb')}
    assert touching <= by_root <= by_box
    assert len(by_box) < len(every)
    allowed = [(0, 1), (2, 5), (6, 3)]
    limited = {tuple(p) for p in candidate_pairs(trees, allowed, method='aabb')}
    assert limited == by_box & {tuple(sorted(p)) for p in allowed}


def test_bad_input_is_refused():
    with pytest.raises(DftcError, match='above upper'):
        box_pairs(np.ones((2, 3)), np.zeros((2, 3)))
    with pytest.raises(DftcError, match='outside'):
        box_pairs(np.zeros((2, 3)), np.ones((2, 3)), allowed_pairs=[(0, 2)])
    with pytest.raises(DftcError, match='finite'):
        box_pairs(np.full((2, 3), np.nan), np.ones((2, 3)))
    with pytest.raises(DftcError, match='margin'):
        box_pairs(np.zeros((2, 3)), np.ones((2, 3)), margin=-1.0)
    tree, coarse = blob_tree(1)
    with pytest.raises(DftcError, match='method'):
        candidate_pairs(TreeSet([tree, tree], [coarse.shape[0]] * 2), method='octree')


@pytest.mark.parametrize('seed', range(4))
def test_reusable_broad_phase_equals_candidate_pairs(seed):
    rng = np.random.default_rng(seed)
    built = [blob_tree(seed * 10 + k, offset=rng.normal(size=3) * 0.6) for k in range(6)]
    trees = TreeSet([t for t, _ in built], [c.shape[0] for _, c in built])
    allowed = [(0, 1), (2, 3), (1, 4), (5, 0), (3, 5)]
    phase = BroadPhase(trees, allowed)
    for _ in range(3):
        np.testing.assert_array_equal(phase.pairs(), candidate_pairs(trees, allowed))
        trees.centers[trees.sphere_range(int(rng.integers(6)))] += rng.normal(size=3) * 0.3
