"""The one-call query equals the same pipeline run kernel by kernel, and its pieces hold."""

from dftc_ros.core.collision.broadphase import candidate_pairs, sort_pairs
from dftc_ros.core.collision.fused_query import FusedQuery
from dftc_ros.core.collision.reserve import RobustReserve
from dftc_ros.core.collision.response import penalty_response
from dftc_ros.core.collision.traversal import Budget, Traverser
from dftc_ros.core.spheretree.update import bind_heuristic, update_heuristic_kernel
from dftc_ros.core.world import CollisionWorld
from four_blobs import four_blobs
import numpy as np
import pytest
from reference.naive_spheretree import heuristic_update


@pytest.fixture(scope='module')
def crowd(tmp_path_factory):
    """Four blobs on a square, close enough that neighbours press into each other."""
    return four_blobs(tmp_path_factory.mktemp('cache'), seed=5)


def step_by_step(world, positions, velocities, budget):
    """Run the query as separate calls: per-object update, broad phase, traversal, response.

    The one-call query screens on the root spheres: the traversal would stop after the root
    test of any other pair the boxes around all spheres let through.
    """
    trees = world.trees
    for obj, prep in enumerate(world.prepared):
        binding = bind_heuristic(prep.tree, prep.coarse.vertices)
        update_heuristic_kernel(binding, positions[obj], trees.centers_of(obj),
                                trees.radii_of(obj))
    pairs = candidate_pairs(trees, world._allowed, 'root_spheres')
    traversal = Traverser(trees).run(pairs, budget)
    first, second = traversal.pairs[:, 0], traversal.pairs[:, 1]
    return penalty_response(trees, traversal, np.concatenate(positions),
                            world._stiffness[first, second], world._damping[first, second],
                            np.concatenate(velocities), association_weights=world._weights,
                            contact_limits=world._limits)


@pytest.mark.parametrize('budget', [Budget.exhaustive(), Budget.tests(40), Budget.tests(0)])
def test_one_call_equals_the_kernel_by_kernel_pipeline(crowd, budget):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    answer = world.answer(positions, velocities, budget)
    reference = step_by_step(CollisionWorld(scene, prepared), positions, velocities, budget)
    assert answer.contact_count > 0
    np.testing.assert_array_equal(answer.traversal.pairs, reference.traversal.pairs)
    np.testing.assert_array_equal(answer.traversal.collisions, reference.traversal.collisions)
    np.testing.assert_array_equal(answer.traversal.pending, reference.traversal.pending)
    np.testing.assert_array_equal(answer.response.contacts, reference.contacts)
    np.testing.assert_allclose(answer.response.vertex_forces, reference.vertex_forces,
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(answer.response.net_torque, reference.net_torque, rtol=1e-12,
                               atol=1e-15)
    for obj in range(4):   # the same sums, up to the last bit (fastmath sphere update)
        np.testing.assert_allclose(answer.objects[obj].forces, reference.forces_of(obj),
                                   rtol=1e-12, atol=1e-15)


def test_lists_that_must_grow_give_the_same_answer_and_kept_answers_survive(crowd):
    scene, prepared, positions, velocities = crowd
    roomy = CollisionWorld(scene, prepared)
    tight = CollisionWorld(scene, prepared)
    small = Traverser(tight.trees, initial_capacity=2)
    tight.traverser = small
    tight._fused = FusedQuery(small, tight.broad_phase, tight._packed, tight._stiffness,
                              tight._damping, tight._weights, tight._limits)
    first = tight.answer(positions, velocities, Budget.exhaustive())
    kept = first.response.vertex_forces.copy(), first.traversal.collisions.copy()
    expected = roomy.answer(positions, velocities, Budget.exhaustive())
    np.testing.assert_array_equal(first.traversal.collisions, expected.traversal.collisions)
    np.testing.assert_array_equal(first.response.vertex_forces,
                                  expected.response.vertex_forces)
    assert small._collisions.shape[0] > 2   # it grew
    moved = [x + 0.002 for x in positions]
    tight.answer(moved, velocities, Budget.exhaustive())
    np.testing.assert_array_equal(first.response.vertex_forces, kept[0])
    np.testing.assert_array_equal(first.traversal.collisions, kept[1])


def test_non_finite_states_are_refused_naming_the_object(crowd):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    bad = [x.copy() for x in velocities]
    bad[2][7, 1] = np.inf
    with pytest.raises(Exception, match='b2: coarse velocities are not finite'):
        world.answer(positions, bad, Budget.exhaustive())


@pytest.mark.parametrize('budget', [Budget.tests(0), Budget.tests(60), Budget.exhaustive()])
def test_packed_update_in_the_query_equals_the_numpy_reference(crowd, budget):
    """Every sphere the lazy query moved is the reference's; update_all moves the others.

    The query moves every root (broad phase) and the whole tree of each object it needs
    deeper (traversal, PAIRLIST bound); the other spheres stay as they were.
    """
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    world.trees.centers[:] = np.nan   # what the query did not move stays untouched
    world.trees.radii[:] = np.nan
    answer = world.answer(positions, velocities, budget)
    fused = world._fused
    offsets = world.trees.packed.sphere_offsets
    whole = fused.object_stamp == fused.epoch[0]
    read = np.repeat(whole, np.diff(offsets))
    read[offsets[:-1]] = True   # the roots
    assert answer.contact_count > 0
    assert world.counters.spheres_updated == np.count_nonzero(read) + np.count_nonzero(whole)
    assert np.isnan(world.trees.radii[~read]).all()
    assert np.isnan(world.trees.radii[~read]).all()
    expected_centers, expected_radii = [], []
    for obj, prep in enumerate(prepared):
        tree = prep.tree
        assoc = [tree.assoc_vertices[tree.assoc_start[s]:tree.assoc_start[s + 1]]
                 for s in range(tree.sphere_count)]
        binding = bind_heuristic(tree, prep.coarse.vertices)
        weights = [binding.assoc_weight[tree.assoc_start[s]:tree.assoc_start[s + 1]]
                   for s in range(tree.sphere_count)]
        centers, radii = heuristic_update(tree.rest_centers, tree.rest_radii, assoc, weights,
                                          prep.coarse.vertices, positions[obj])
        expected_centers.append(centers)
        expected_radii.append(radii)
    expected_centers = np.concatenate(expected_centers)
    expected_radii = np.concatenate(expected_radii)
    np.testing.assert_allclose(world.trees.centers[read], expected_centers[read], rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(world.trees.radii[read], expected_radii[read], rtol=1e-9,
                               atol=1e-12)
    fused.update_all(np.concatenate(positions))
    np.testing.assert_allclose(world.trees.centers, expected_centers, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(world.trees.radii, expected_radii, rtol=1e-9, atol=1e-12)


def test_sphere_moves_that_would_not_fit_are_neither_started_nor_made_by_the_response(crowd):
    """Lazy tree moves are charged ``sphere_reserve`` per sphere before they start.

    The first descent into an object and a PAIRLIST row of an object not moved yet cost that
    much: at 10 s a sphere nothing fits into 1 s, so the traversal stops at the root pairs and
    the response skips them (no force, no tree moved), where the measured cost answers with
    contacts.
    """
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    world.warm_up()
    budget = Budget.seconds(1.0)
    answer = world.answer(positions, velocities, budget)
    assert answer.contact_count > 0 and answer.skipped_rows == 0
    assert world.sphere_reserve.samples > 0
    world.sphere_reserve.value = 10.0
    starved = world.answer(positions, velocities, budget)
    fused = world._fused
    assert starved.interrupted and starved.traversal.collisions.shape[0] == 0
    assert starved.skipped_rows == starved.traversal.pending.shape[0] > 0
    assert starved.contact_count == 0 and not np.any(starved.response.vertex_forces)
    assert not np.any(fused.object_stamp == fused.epoch[0])   # no whole tree moved


@pytest.mark.parametrize('seed', range(4))
def test_pair_sort_equals_lexsort(seed):
    rng = np.random.default_rng(seed)
    n = 40
    pairs = {tuple(sorted(rng.choice(n, 2, replace=False))) for _ in range(300)}
    rows = np.array(sorted(pairs, key=lambda _: rng.random()), dtype=np.int32)
    out = rows.copy()
    sort_pairs(out, out.shape[0], n)
    np.testing.assert_array_equal(out, rows[np.lexsort((rows[:, 1], rows[:, 0]))])


def test_reserve_factor_scales_the_quantile_and_keeps_the_cap():
    reserve = RobustReserve(initial=1e-5, cap=1e-4, factor=1.5)
    for _ in range(40):
        reserve.add(2e-5)
    assert reserve.value == pytest.approx(3e-5)
    for _ in range(40):
        reserve.add(1e-3)
    assert reserve.value == pytest.approx(1e-4)
    with pytest.raises(Exception, match='factor'):
        RobustReserve(initial=1e-5, cap=1e-4, factor=0.5)
