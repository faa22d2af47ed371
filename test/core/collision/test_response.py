"""Tests of the Eq. 11 penalty response against the reference and physical invariants."""

import time

from dftc_ros.core.collision.clock import (CLOCK_MONOTONIC, new_timer, start_timer,
                                           TIMER_ROW_COST)
from dftc_ros.core.collision.response import penalty_response
from dftc_ros.core.collision.response_kernels import held_contact_force
from dftc_ros.core.collision.traversal import Budget, Traverser, TreeSet
from dftc_ros.core.errors import DftcError
import numpy as np
import pytest
from reference.naive_collision import (blob_tree, leaves_beneath, penalty_forces,
                                       pending_depth_cap)


def scene(offsets, seed=3, branching=4, depth=3):
    trees, coarse = [], []
    for k, offset in enumerate(offsets):
        tree, vertices = blob_tree(seed + k, offset, branching, depth)
        trees.append(tree)
        coarse.append(vertices)
    return TreeSet(trees, [c.shape[0] for c in coarse]), coarse


def reference_of(trees, rows, positions, pending_from=None, **kwargs):
    """Return the reference forces of ``rows`` (from ``pending_from`` on: capped PAIRLIST)."""
    packed = trees.packed
    assoc = [packed.assoc_vertices[packed.assoc_start[i]:packed.assoc_start[i + 1]]
             for i in range(trees.sphere_count)]
    caps = None
    if pending_from is not None:
        caps = [None if k < pending_from else
                pending_depth_cap(int(a), int(b), trees.centers, trees.radii,
                                  packed.first_child, packed.child_count)
                for k, (a, b, _) in enumerate(rows)]
    return penalty_forces([(int(a), int(b)) for a, b, _ in rows], trees.centers, trees.radii,
                          packed.owner, assoc, packed.vertex_owner, positions,
                          depth_caps=caps, **kwargs)


def rotation(angle, axis):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * k @ k


@pytest.mark.parametrize('averaging', [True, False])
@pytest.mark.parametrize('budget', [None, 40, 300])
def test_forces_match_reference(averaging, budget):
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.12, 0.01, 0.0)])
    run_budget = Budget.exhaustive() if budget is None else Budget.tests(budget)
    traversal = Traverser(trees).run([[0, 1]], run_budget)
    assert traversal.interrupted == (budget is not None)
    rng = np.random.default_rng(0)
    velocities = [rng.normal(scale=0.3, size=c.shape) for c in coarse]
    response = penalty_response(trees, traversal, coarse, stiffness=800.0, damping=3.0,
                                coarse_velocities=velocities, averaging=averaging)
    # leaf pairs first, then PAIRLIST deepest (last) first, each capped by its leaves
    rows = np.concatenate([traversal.collisions, traversal.pending[::-1]])
    positions = np.concatenate(coarse)
    com = np.array([c.mean(axis=0) for c in coarse])
    expected, active = reference_of(trees, rows, positions,
                                    pending_from=traversal.collisions.shape[0],
                                    stiffness=800.0, damping=3.0,
                                    velocities=np.concatenate(velocities),
                                    centers_of_mass=com, averaging=averaging)
    assert len(active) > 0
    np.testing.assert_allclose(response.vertex_forces, expected, rtol=1e-12, atol=1e-12)
    assert response.contacts.shape[0] == len(active)
    np.testing.assert_allclose(response.depth, [row[2] for row in active], rtol=1e-12)
    np.testing.assert_allclose(response.magnitude, [row[4] for row in active], rtol=1e-12,
                               atol=1e-12)


def test_forces_are_equal_and_opposite_and_torque_is_about_the_centre_of_mass():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.1, 0.0, 0.03), (0.05, 0.09, 0.0)])
    pairs = [[0, 1], [1, 2], [2, 0]]
    for budget in (Budget.exhaustive(), Budget.tests(50)):
        traversal = Traverser(trees).run(pairs, budget)
        response = penalty_response(trees, traversal, coarse, stiffness=[500.0, 900.0, 50.0])
        assert response.contacts.shape[0] > 0
        scale = np.abs(response.net_force).max()
        assert scale > 0.0
        np.testing.assert_allclose(response.net_force.sum(axis=0), 0.0, atol=1e-12 * scale)
        # per pair: what b gets from a, a gets back with the opposite sign
        for p, (a, b) in enumerate(pairs):
            mine = response.contacts[:, 2] == p
            push = (response.magnitude[mine, None] * response.normal[mine]).sum(axis=0)
            np.testing.assert_allclose(response.pair_force[p], push, atol=1e-12 * scale)
        np.testing.assert_allclose(response.net_force,
                                   [response.forces_of(o).sum(axis=0) for o in range(3)],
                                   atol=1e-12 * scale)
        for o in range(3):
            arm = coarse[o] - response.centers_of_mass[o]
            np.testing.assert_allclose(response.net_torque[o],
                                       np.cross(arm, response.forces_of(o)).sum(axis=0),
                                       atol=1e-12 * scale)


def test_force_pushes_objects_apart_and_grows_with_depth():
    magnitudes = []
    for gap in (0.17, 0.14, 0.11):
        trees, coarse = scene([(0.0, 0.0, 0.0), (gap, 0.0, 0.0)])
        response = penalty_response(trees, Traverser(trees).run([[0, 1]]), coarse, 1000.0)
        assert response.net_force[1, 0] > 0.0 > response.net_force[0, 0]
        magnitudes.append(response.pair_max_depth[0])
    assert magnitudes[0] < magnitudes[1] < magnitudes[2]


def test_pending_pairs_contribute_only_where_they_overlap():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.15, 0.0, 0.0)])
    traversal = Traverser(trees).run([[0, 1]], Budget.tests(60))
    assert traversal.interrupted
    pending = traversal.pending
    gap = np.linalg.norm(trees.centers[pending[:, 0]] - trees.centers[pending[:, 1]], axis=1)
    overlapping = gap < trees.radii[pending[:, 0]] + trees.radii[pending[:, 1]]
    assert overlapping.any() and not overlapping.all()
    packed = trees.packed
    leaves_could = np.array([pending_depth_cap(int(a), int(b), trees.centers, trees.radii,
                                               packed.first_child, packed.child_count) > 0.0
                             for a, b, _ in pending])
    response = penalty_response(trees, traversal, coarse, 1000.0)
    assert int(response.from_pending.sum()) == int((overlapping & leaves_could).sum())
    assert np.all(response.depth > 0.0)
    without = penalty_response(trees, traversal, coarse, 1000.0, include_pending=False)
    assert not without.from_pending.any()
    assert without.contacts.shape[0] == traversal.collisions.shape[0]


def test_rigid_motion_moves_forces_with_the_frame():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.12, 0.02, 0.0)])
    base = penalty_response(trees, Traverser(trees).run([[0, 1]]), coarse, 700.0)
    turn = rotation(0.7, (1.0, 2.0, 0.5))
    shift = np.array([0.3, -1.0, 2.0])
    for obj in range(2):
        trees.set_spheres(obj, trees.centers_of(obj) @ turn.T + shift, trees.radii_of(obj))
    moved = [c @ turn.T + shift for c in coarse]
    after = penalty_response(trees, Traverser(trees).run([[0, 1]]), moved, 700.0)
    scale = np.abs(base.vertex_forces).max()
    np.testing.assert_allclose(after.vertex_forces, base.vertex_forces @ turn.T,
                               atol=1e-9 * scale)
    np.testing.assert_allclose(after.net_torque, base.net_torque @ turn.T, atol=1e-9 * scale)


def test_damping_resists_approach_only():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.12, 0.0, 0.0)])
    traversal = Traverser(trees).run([[0, 1]])
    still = penalty_response(trees, traversal, coarse, 1000.0)
    approach = [np.zeros_like(coarse[0]), np.tile([-1.0, 0.0, 0.0], (coarse[1].shape[0], 1))]
    closing = penalty_response(trees, traversal, coarse, 1000.0, damping=20.0,
                               coarse_velocities=approach)
    leave = [np.zeros_like(coarse[0]), -approach[1]]
    opening = penalty_response(trees, traversal, coarse, 1000.0, damping=20.0,
                               coarse_velocities=leave)
    assert closing.net_force[1, 0] > still.net_force[1, 0] > opening.net_force[1, 0] >= 0.0
    assert np.all(opening.magnitude >= 0.0)  # damping never pulls


def test_coincident_centres_and_no_contacts_stay_finite():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)], seed=5)
    trees.set_spheres(1, trees.centers_of(0), trees.radii_of(1)[:trees.trees[0].sphere_count])
    moved = [coarse[0], coarse[1] + [0.0, 0.0, 0.01]]
    response = penalty_response(trees, Traverser(trees).run([[0, 1]]), moved, 1000.0)
    assert np.all(np.isfinite(response.vertex_forces)) and response.contacts.shape[0] > 0
    assert np.all(np.isfinite(response.normal))
    far, far_coarse = scene([(0.0, 0.0, 0.0), (3.0, 0.0, 0.0)])
    empty = penalty_response(far, Traverser(far).run([[0, 1]]), far_coarse, 1000.0)
    assert empty.contacts.shape[0] == 0 and not empty.vertex_forces.any()
    assert empty.spheres_used(0).size == 0 and empty.contact_vertices(1).size == 0


def test_spheres_used_and_contact_vertices_name_local_indices():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.12, 0.0, 0.0)])
    response = penalty_response(trees, Traverser(trees).run([[0, 1]]), coarse, 1000.0)
    local = trees.local_index(response.contacts[:, :2])
    np.testing.assert_array_equal(response.spheres_used(0), np.unique(local[:, 0]))
    np.testing.assert_array_equal(response.spheres_used(1), np.unique(local[:, 1]))
    for obj in range(2):
        touched = np.nonzero(np.abs(response.forces_of(obj)).sum(axis=1) > 0.0)[0]
        assert set(touched) <= set(response.contact_vertices(obj))


def test_bad_parameters_are_refused():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.12, 0.0, 0.0)])
    traversal = Traverser(trees).run([[0, 1]])
    with pytest.raises(DftcError, match='stiffness'):
        penalty_response(trees, traversal, coarse, -1.0)
    with pytest.raises(DftcError, match='stiffness'):
        penalty_response(trees, traversal, coarse, [1.0, 2.0])
    with pytest.raises(DftcError, match='must be'):
        penalty_response(trees, traversal, [coarse[0], coarse[1][:-1]], 1.0)
    broken = [coarse[0], coarse[1].copy()]
    broken[1][4, 1] = np.nan
    with pytest.raises(DftcError, match='vertex 4 is not finite'):
        penalty_response(trees, traversal, broken, 1.0)


@pytest.mark.parametrize('budget', [0, 1, 9, 40, 120])
def test_a_pending_pair_is_never_deeper_than_a_leaf_pair_beneath_it_could_be(budget):
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.13, 0.01, 0.0)])
    traversal = Traverser(trees).run([[0, 1]], Budget.tests(budget))
    assert traversal.interrupted
    packed = trees.packed
    response = penalty_response(trees, traversal, coarse, 1000.0)
    pending_contacts = response.contacts[response.from_pending]
    pending_depths = response.depth[response.from_pending]
    for (a, b, _), depth in zip(pending_contacts, pending_depths):
        deepest_leaf_pair = 0.0
        for u in leaves_beneath(packed.first_child, packed.child_count, a):
            for v in leaves_beneath(packed.first_child, packed.child_count, b):
                gap = np.linalg.norm(trees.centers[u] - trees.centers[v])
                deepest_leaf_pair = max(deepest_leaf_pair,
                                        trees.radii[u] + trees.radii[v] - gap)
        cap = pending_depth_cap(int(a), int(b), trees.centers, trees.radii,
                                packed.first_child, packed.child_count)
        # the bound holds (no leaf pair beneath is deeper) and the answer keeps to it
        assert deepest_leaf_pair <= cap + 1e-12
        assert depth <= cap + 1e-12


def test_objects_close_but_not_touching_get_no_phantom_force_from_a_starved_traversal():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)])
    rest_b = trees.centers_of(1).copy()
    packed = trees.packed
    leaves_a = packed.child_count[trees.sphere_range(0)] == 0
    leaves_b = packed.child_count[trees.sphere_range(1)] == 0

    def leaf_overlap(shift):
        ca = trees.centers_of(0)[leaves_a]
        cb = rest_b[leaves_b] + [shift, 0.0, 0.0]
        gap = np.linalg.norm(ca[:, None] - cb[None], axis=2)
        return (trees.radii_of(0)[leaves_a][:, None] + trees.radii_of(1)[leaves_b][None]
                - gap).max()

    # the smallest x shift at which no leaf pair overlaps any more: the objects just apart
    low, high = 0.0, 1.0
    for _ in range(50):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if leaf_overlap(middle) > 0.0 else (low, middle)
    shift = high * 1.02
    trees.set_spheres(1, rest_b + [shift, 0.0, 0.0], trees.radii_of(1))
    moved = [coarse[0], coarse[1] + [shift, 0.0, 0.0]]
    root_a, root_b = packed.sphere_offsets[0], packed.sphere_offsets[1]
    root_overlap = (trees.radii[root_a] + trees.radii[root_b]
                    - np.linalg.norm(trees.centers[root_a] - trees.centers[root_b]))
    assert root_overlap > 0.01   # the paper's rule would push with k * root_overlap
    starved = Traverser(trees).run([[0, 1]], Budget.tests(0))
    assert starved.pending.shape[0] == 1 and starved.tests == 0
    response = penalty_response(trees, starved, moved, 1000.0)
    assert np.abs(response.net_force).max() < 0.05 * 1000.0 * root_overlap
    complete = penalty_response(trees, Traverser(trees).run([[0, 1]]), moved, 1000.0)
    assert complete.contacts.shape[0] == 0


def test_a_response_out_of_time_takes_leaf_pairs_first_and_counts_what_it_skipped():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.1, 0.0, 0.0)])
    traverser = Traverser(trees)
    full_tests = traverser.run([[0, 1]]).tests
    for budget in range(full_tests // 2, full_tests):
        traversal = traverser.run([[0, 1]], Budget.tests(budget))
        rows = traversal.collisions.shape[0] + traversal.pending.shape[0]
        if traversal.collisions.shape[0] > 0 and traversal.pending.shape[0] > 0 and rows > 64:
            break
    assert traversal.collisions.shape[0] > 0 and traversal.pending.shape[0] > 0 and rows > 64
    timer = new_timer()
    start_timer(timer, CLOCK_MONOTONIC, 0.0, 0.0)   # a deadline long past
    late = penalty_response(trees, traversal, coarse, 1000.0, timer=timer, reserve_s=0.0)
    # the first leaf pair is taken; the next row finds the time that reading left used up
    assert late.skipped_rows == rows - 1
    full = penalty_response(trees, traversal, coarse, 1000.0)
    assert full.skipped_rows == 0
    used = 1
    np.testing.assert_array_equal(late.contacts[:used], full.contacts[:used])
    assert not late.from_pending[:used].any()


def test_contact_limits_hold_the_backward_euler_force_of_each_contact_on_its_masses():
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.12, 0.01, 0.0)])
    traversal = Traverser(trees).run([[0, 1]])
    rng = np.random.default_rng(1)
    velocities = [rng.normal(scale=0.3, size=c.shape) for c in coarse]
    inverse = np.full(trees.sphere_count, 2.0)  # every V_i 0.5 kg: reduced mass 0.25 kg
    dt = 1e-3
    limits = np.array([dt, 1.0, 4e-3, 0.6, 0.0])  # explicit damping first

    def forces(stiffness, damping, masses, moving=True):
        return penalty_response(trees, traversal, coarse, stiffness, damping,
                                contact_limits=None if masses is None else (masses, limits),
                                averaging=False,
                                coarse_velocities=velocities if moving else None).vertex_forces

    assert np.abs(forces(2.5e4, 0.0, None)).max() > 0.0
    # at rest the held force is the spring k / D, D = 1 + (k dt + c) dt / m: never above m/dt^2
    for k in (100.0, 1e9):
        held = k / (1.0 + (k * dt + 1.0) * dt * 4.0)
        np.testing.assert_allclose(forces(k, 1.0, inverse, False),
                                   forces(held, 0.0, None, False), rtol=1e-9)
    assert np.abs(forces(1e9, 1.0, inverse, False)).max() < np.abs(
        forces(0.25 / dt ** 2, 0.0, None, False)).max()
    # immovable sides (inverse mass 0): the plain penalty, velocities and all
    np.testing.assert_allclose(forces(100.0, 1.0, np.zeros_like(inverse)),
                               forces(100.0, 1.0, None), rtol=1e-12)
    # auto damping: max(4e-3 x 100, 0.6 sqrt(100 x 0.25)) = 3 N s/m in the held force
    static = forces(100.0, 3.0, inverse, False)
    limits[4] = 1.0
    np.testing.assert_allclose(forces(100.0, 0.0, inverse, False), static, rtol=1e-12)
    with pytest.raises(DftcError, match='contact_limits'):
        penalty_response(trees, traversal, coarse, 1.0, contact_limits=(inverse[:3], limits))


@pytest.mark.parametrize('stiffness, damping', [(10.0, 0.0), (1e3, 0.5), (1e6, 0.0),
                                                (1e9, 1e3)])
def test_held_contact_force_is_backward_euler_and_plain_without_mass(stiffness, damping):
    m, dt, depth, approach = 0.2, 1e-3, 2e-3, 0.3
    f = held_contact_force(stiffness, damping, depth, approach, 1.0 / m, dt)
    # the force that holds at the cycle's end: f = k x' + c u', u' = u - f dt / m, x' = x + u' dt
    u_end = approach - f * dt / m
    np.testing.assert_allclose(f, stiffness * (depth + u_end * dt) + damping * u_end,
                               rtol=1e-9)
    assert held_contact_force(stiffness, damping, depth, approach, 0.0, dt) == pytest.approx(
        stiffness * depth + damping * approach)
    assert held_contact_force(stiffness, damping, 1e-6, -50.0, 1.0 / m, dt) == 0.0  # no pull


def test_a_pending_row_whose_leaves_would_not_fit_into_the_time_left_is_skipped():
    """A root PAIRLIST row costs a pass over both trees' leaves: taken only if that fits."""
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.05, 0.0, 0.0)])
    starved = Traverser(trees).run([[0, 1]], Budget.tests(0))
    assert starved.pending.shape[0] == 1 and starved.collisions.shape[0] == 0
    leaves = int(np.count_nonzero(trees.packed.child_count == 0))
    timer = new_timer()
    start_timer(timer, CLOCK_MONOTONIC, time.perf_counter() + 0.5, 0.0)   # 0.5 s left
    fits = penalty_response(trees, starved, coarse, 1000.0, timer=timer,
                            leaf_cost_s=0.1 / leaves)
    assert fits.skipped_rows == 0 and fits.contacts.shape[0] == 1
    start_timer(timer, CLOCK_MONOTONIC, time.perf_counter() + 0.5, 0.0)
    too_big = penalty_response(trees, starved, coarse, 1000.0, timer=timer,
                               leaf_cost_s=1.0 / leaves)
    assert too_big.skipped_rows == 1 and too_big.contacts.shape[0] == 0
    assert not np.any(too_big.vertex_forces)


def test_the_spreading_of_every_row_taken_is_left_its_time():
    """Each row taken costs its spreading after the stop: the rows stop while that still fits.

    0.45 s left, 0.1 s per row and no other cost: row k is taken while 0.45 - 0.1 k (the
    spreading of the k rows before it) leaves its own 0.1 s, so rows 0..3; no clock time passes
    between the readings, so only the accumulated spreading can stop the rows.
    """
    trees, coarse = scene([(0.0, 0.0, 0.0), (0.1, 0.0, 0.0)])
    traversal = Traverser(trees).run([[0, 1]])
    rows = traversal.collisions.shape[0]
    assert rows > 8 and traversal.pending.shape[0] == 0
    timer = new_timer()
    start_timer(timer, CLOCK_MONOTONIC, time.perf_counter() + 0.45, 0.0)
    timer[TIMER_ROW_COST] = 0.1
    costed = penalty_response(trees, traversal, coarse, 1000.0, timer=timer, reserve_s=0.0)
    assert rows - costed.skipped_rows == 4
    start_timer(timer, CLOCK_MONOTONIC, time.perf_counter() + 0.45, 0.0)
    timer[TIMER_ROW_COST] = 0.0
    free = penalty_response(trees, traversal, coarse, 1000.0, timer=timer, reserve_s=0.0)
    assert free.skipped_rows == 0
