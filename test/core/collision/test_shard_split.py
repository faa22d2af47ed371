"""The split of a scene's collision pairs over ``shard: [k, n]`` collision nodes."""

from types import SimpleNamespace

from dftc_ros.core.collision.shard_split import (scene_layout, scene_shard_pairs,
                                                 shard_pairs, split_pairs, SPLITS)
from dftc_ros.core.errors import DftcError
import numpy as np
import pytest


def grid(side=4, spacing=0.056, radius=0.03):
    """Return all pairs, centres and radii of a cube of spheres whose face neighbours overlap."""
    centers = np.array([(i, j, k) for k in range(side) for j in range(side)
                        for i in range(side)], dtype=np.float64) * spacing
    count = centers.shape[0]
    pairs = [(a, b) for a in range(count) for b in range(a + 1, count)]
    return pairs, centers, np.full(count, radius)


def touching(pairs, centers, radii):
    ends = np.array(pairs)
    gap = np.linalg.norm(centers[ends[:, 0]] - centers[ends[:, 1]], axis=1)
    return gap <= radii[ends[:, 0]] + radii[ends[:, 1]]


@pytest.mark.parametrize('rule', SPLITS)
@pytest.mark.parametrize('shards', [1, 2, 3, 4])
def test_every_pair_goes_to_exactly_one_shard(rule, shards):
    rng = np.random.default_rng(shards)
    centers = rng.uniform(-0.2, 0.2, (20, 3))
    radii = rng.uniform(0.01, 0.05, 20)
    pairs = [(a, b) for a in range(20) for b in range(a + 1, 20) if rng.random() < 0.5]
    parts = [shard_pairs(pairs, k, shards, centers, radii, rule) for k in range(shards)]
    assert sorted(p for part in parts for p in part) == sorted(pairs)
    assert all(parts)
    owner = split_pairs(pairs, shards, centers, radii, rule)
    assert [p for p, k in zip(pairs, owner) if k == 0] == parts[0]   # in the pairs' order


def test_spatial_split_gives_each_shard_the_contacts_of_its_region():
    pairs, centers, radii = grid()
    touch = touching(pairs, centers, radii)
    assert touch.sum() == 144   # 4 x 4 x 4 face neighbours
    for rule, most_objects in (('spatial', 44), ('modulo', 64)):
        owner = np.array(split_pairs(pairs, 2, centers, radii, rule))
        moved = [len({o for p, t, k in zip(pairs, touch, owner) if t and k == shard
                      for o in p}) for shard in range(2)]
        contacts = [int((touch & (owner == shard)).sum()) for shard in range(2)]
        # the trees a shard moves: those of its contacts' objects
        assert max(moved) <= most_objects and max(moved) >= most_objects - 8, (rule, moved)
        if rule == 'spatial':   # balanced by contacts (modulo happens to give 64 / 80)
            assert abs(contacts[0] - contacts[1]) <= 0.05 * 144, contacts
    # the slabs run along the axis of widest spread: stretched along y, cut across y
    stretched = centers * np.array([1.0, 3.0, 1.0])
    owner = np.array(split_pairs(pairs, 2, stretched, radii, 'spatial'))
    low = {o for p, k in zip(pairs, owner) if k == 1 for o in p}
    assert min(stretched[sorted(low), 1]) > stretched[:, 1].min()


def test_a_chain_splits_at_its_middle_and_without_contacts_by_pair_count():
    centers = np.array([[-0.064, 0, 0], [0.0, 0, 0], [0.064, 0, 0]])
    radii = np.full(3, 0.035)
    assert [shard_pairs([(0, 1), (1, 2)], k, 2, centers, radii) for k in range(2)] == [
        [(0, 1)], [(1, 2)]]
    far = centers * 100.0   # no pair near: every pair counts the same
    pairs = [(0, 1), (0, 2), (1, 2)]
    sizes = [len(shard_pairs(pairs, k, 2, far, radii)) for k in range(2)]
    assert sorted(sizes) == [1, 2]
    # one pair, two shards: the second one has none (a deployment the bench skips)
    assert shard_pairs([(0, 1)], 1, 2, centers, radii) == []


def test_bad_arguments_are_refused():
    pairs, centers, radii = grid(2)
    with pytest.raises(DftcError, match="shard split 'nearest'"):
        split_pairs(pairs, 2, centers, radii, 'nearest')
    with pytest.raises(DftcError, match='centres and radii'):
        split_pairs(pairs, 2)
    with pytest.raises(DftcError, match='shard 2 of 2'):
        shard_pairs(pairs, 2, 2, centers, radii)
    with pytest.raises(DftcError, match='shard count 0'):
        split_pairs(pairs, 0, centers, radii)
    with pytest.raises(DftcError, match='outside the 8 centres'):
        split_pairs([(0, 9)], 2, centers, radii)


def test_the_layout_is_the_root_spheres_posed():
    tree = SimpleNamespace(rest_centers=np.array([[0.01, 0.0, 0.0]]),
                           rest_radii=np.array([0.02]))
    quarter = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]   # 90 degrees about z
    objects = [SimpleNamespace(pose=SimpleNamespace(position=(1.0, 2.0, 3.0),
                                                    orientation=quarter)),
               SimpleNamespace(pose=SimpleNamespace(position=(0.0, 0.0, 0.0),
                                                    orientation=(0, 0, 0, 1)))]
    scene = SimpleNamespace(objects=objects)
    centers, radii = scene_layout(scene, [SimpleNamespace(tree=tree),
                                          SimpleNamespace(tree=None)])
    np.testing.assert_allclose(centers, [[1.0, 2.01, 3.0], [0.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(radii, [0.02, 0.0])
    assert scene_shard_pairs(scene, [SimpleNamespace(tree=tree)] * 2, [(0, 1)], 0, 1) == [
        (0, 1)]
