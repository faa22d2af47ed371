"""Collision shards answering disjoint pairs sum to the one-node answer (deep contacts)."""

from dftc_ros.core.collision.shard_split import scene_shard_pairs
from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.scene import scene_from_mapping
from dftc_ros.core.world import CollisionWorld, prepare_scene
import four_blobs
import numpy as np
import pytest


def blob(name, x, y, seed):
    """Return a 5 cm blob with a default-branching k-means tree."""
    return four_blobs.blob(name, x, y, seed, radius=0.05,
                           sphere_tree={'method': 'kmeans', 'depth': 2})


@pytest.fixture(scope='module')
def pressed(tmp_path_factory):
    """Four blobs pressed deep into each other: the middle ones touch three others."""
    scene = scene_from_mapping({
        'name': 'pressed', 'time_step': 1e-3, 'gravity': [0, 0, 0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'collision': {'budget_mode': 'tests', 'test_budget': 10 ** 7},
        'objects': [blob('a', -0.11, 0.01, 1), blob('b', -0.04, 0.0, 2),
                    blob('c', 0.03, 0.015, 3), blob('d', 0.1, 0.0, 4)]})
    prepared = prepare_scene(scene, PreparedCache(tmp_path_factory.mktemp('prepared')))
    rng = np.random.default_rng(3)
    positions = [p.coarse.vertices + spec.pose.position for p, spec in
                 zip(prepared, scene.objects)]
    velocities = [rng.normal(0.0, 0.05, x.shape) for x in positions]
    return scene, prepared, positions, velocities


@pytest.mark.parametrize('rule', ['spatial', 'modulo'])
@pytest.mark.parametrize('shards', [2, 3])
def test_shard_answers_sum_to_the_one_node_answer(pressed, rule, shards):
    scene, prepared, positions, velocities = pressed
    whole = CollisionWorld(scene, prepared)
    one = whole.answer(positions, velocities, Budget.exhaustive())
    # vertices that two pairs press on: where one node's sharing used to mix the pairs
    per_pair = {}
    for a, b, pair in one.response.contacts:
        for s in (a, b):
            per_pair.setdefault(int(whole.trees.packed.owner[s]), set()).add(int(pair))
    assert max(len(p) for p in per_pair.values()) >= 2
    totals = [np.zeros_like(x) for x in positions]
    held = set()
    for k in range(shards):
        subset = scene_shard_pairs(scene, prepared, whole.pairs, k, shards, rule)
        assert subset and not held & set(subset)
        held |= set(subset)
        part = CollisionWorld(scene, prepared, pair_subset=subset).answer(
            positions, velocities, Budget.exhaustive())
        for obj, total in enumerate(totals):
            total += part.objects[obj].forces
    assert held == set(whole.pairs)
    scale = max(float(np.abs(one.objects[o].forces).max()) for o in range(len(positions)))
    assert scale > 0.0
    for obj, total in enumerate(totals):
        np.testing.assert_allclose(total, one.objects[obj].forces, rtol=0.0,
                                   atol=1e-12 * scale)


def test_a_cpu_clock_deadline_learns_its_reserves_without_the_time_the_thread_was_off(
        pressed):
    # a query whose thread sleeps after the kernel (as if preempted) lost wall time, not
    # CPU time: a CPU-clock deadline must not learn that wall time as answer packaging
    import time

    scene, prepared, positions, velocities = pressed
    world = CollisionWorld(scene, prepared)
    world.warm_up()
    run = world._fused.run

    def preempted(*args, **kwargs):
        answer = run(*args, **kwargs)
        time.sleep(5e-3)
        return answer

    world._fused.run = preempted
    for budget, learned in ((Budget.cpu(1e-3), lambda s: s < 2.5e-3),
                            (Budget.seconds(1e-3, time.perf_counter), lambda s: s >= 5e-3)):
        world.answer_reserve.reset()
        world.answer(positions, velocities, budget)
        assert world.answer_reserve.samples == 1
        assert learned(world.answer_reserve._samples[-1]), (budget, world.answer_reserve._samples)
