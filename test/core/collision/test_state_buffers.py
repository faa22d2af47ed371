"""Tests of the query's inputs without a join: kept state buffers and joined arrays.

Also the parts of the fused query's tail that were made cheaper for crowds: the spheres of
the active contacts (sorted by a scan of the marks when dense) and the reserve whose value
is computed when read.
"""

from dftc_ros.core.collision.query_kernel import contact_spheres
from dftc_ros.core.collision.reserve import RobustReserve
from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.errors import DftcError
from dftc_ros.core.world import CollisionWorld
from four_blobs import four_blobs
import numpy as np
import pytest


@pytest.fixture(scope='module')
def crowd(tmp_path_factory):
    """Four blobs on a square, close enough that neighbours press into each other."""
    return four_blobs(tmp_path_factory.mktemp('cache'), seed=7)


def assert_same_answer(answer, expected):
    np.testing.assert_array_equal(answer.candidate_pairs, expected.candidate_pairs)
    np.testing.assert_array_equal(answer.traversal.collisions, expected.traversal.collisions)
    np.testing.assert_array_equal(answer.response.contacts, expected.response.contacts)
    np.testing.assert_array_equal(answer.response.vertex_forces,
                                  expected.response.vertex_forces)
    np.testing.assert_array_equal(answer.response.net_torque, expected.response.net_torque)
    for obj in range(len(answer.objects)):
        np.testing.assert_array_equal(answer.objects[obj].spheres_used,
                                      expected.objects[obj].spheres_used)
        np.testing.assert_array_equal(answer.objects[obj].center_of_mass,
                                      expected.objects[obj].center_of_mass)


def write(views, arrays):
    for view, array in zip(views, arrays):
        view[...] = array


def test_buffers_written_in_place_answer_as_lists_and_each_change_is_seen(crowd):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    reference = CollisionWorld(scene, prepared)
    views, speeds = world.state_buffers()
    assert world.state_buffers()[0] is views   # the same kept tuples every time
    write(views, positions)
    write(speeds, velocities)
    first = world.answer(views, speeds, Budget.exhaustive())
    assert first.contact_count > 0
    assert_same_answer(first, reference.answer(positions, velocities, Budget.exhaustive()))
    # one object moves away in place, another changes its velocities: the next query sees
    # both through the same buffers (no stale packed copy, no stale lazy spheres)
    moved = [x.copy() for x in positions]
    moved[3] += np.array([0.5, 0.0, 0.0])
    faster = [v.copy() for v in velocities]
    faster[0] *= 3.0
    views[3][...] = moved[3]
    speeds[0][...] = faster[0]
    second = world.answer(views, speeds, Budget.exhaustive())
    expected = reference.answer(moved, faster, Budget.exhaustive())
    assert_same_answer(second, expected)
    assert not np.any(second.candidate_pairs == 3)   # b3 is far from the others now
    assert np.any(first.candidate_pairs == 3)
    assert not np.array_equal(second.response.vertex_forces, first.response.vertex_forces)
    # a vertex change of one object (a deformation, not a move) is seen as well
    dented = [x.copy() for x in moved]
    dented[1][:5] += 0.004
    views[1][:5] += 0.004
    assert_same_answer(world.answer(views, speeds, Budget.exhaustive()),
                       reference.answer(dented, faster, Budget.exhaustive()))


def test_one_joined_array_answers_as_the_per_object_arrays(crowd):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    joined = np.concatenate(positions)
    answer = world.answer(joined, np.concatenate(velocities), Budget.tests(50))
    expected = CollisionWorld(scene, prepared).answer(positions, velocities, Budget.tests(50))
    assert_same_answer(answer, expected)


def test_bad_joined_arrays_and_non_finite_buffers_are_refused(crowd):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    joined = np.concatenate(positions)
    speeds = np.concatenate(velocities)
    with pytest.raises(DftcError, match=r'joined coarse positions must be a C-contiguous '
                                        r'float64 array of shape \(\d+, 3\), got float32'):
        world.answer(joined.astype(np.float32), speeds, Budget.tests(10))
    with pytest.raises(DftcError, match='joined coarse velocities .* got float64'):
        world.answer(joined, speeds[1:], Budget.tests(10))
    with pytest.raises(DftcError, match='joined coarse positions'):
        world.answer(np.asfortranarray(joined), speeds, Budget.tests(10))
    views, rates = world.state_buffers()
    write(views, positions)
    write(rates, velocities)
    rates[2][4, 0] = np.nan
    with pytest.raises(DftcError, match='b2: coarse velocities are not finite'):
        world.answer(views, rates, Budget.tests(10))
    rates[2][4, 0] = 0.0
    world.answer(views, rates, Budget.tests(10))   # fixed in place: answered again


def reference_spheres(contacts, centers, radii, level):
    used = np.unique(contacts[:, :2].ravel()).astype(np.int64)
    deepest = int(level[used].max()) if used.size else -1
    return used, centers[used], radii[used], deepest


@pytest.mark.parametrize('spread', [40, 100000])   # dense (scanned) and sparse (sorted)
@pytest.mark.parametrize('rows', [0, 1, 3, 200])
def test_contact_spheres_equal_the_numpy_reference(spread, rows):
    rng = np.random.default_rng(spread + rows)
    spheres = spread + 10
    centers = rng.normal(size=(spheres, 3))
    radii = rng.uniform(0.1, 1.0, size=spheres)
    level = rng.integers(0, 4, size=spheres).astype(np.int32)
    contacts = np.zeros((rows, 3), dtype=np.int32)
    contacts[:, :2] = rng.integers(5, 5 + spread, size=(rows, 2))
    mark = np.zeros(spheres, dtype=np.bool_)
    used = np.full(2 * rows, -7, dtype=np.int64)
    used_centers = np.zeros((2 * rows, 3))
    used_radii = np.zeros(2 * rows)
    count, deepest = contact_spheres(contacts, centers, radii, level, mark, used,
                                     used_centers, used_radii)
    expected = reference_spheres(contacts, centers, radii, level)
    np.testing.assert_array_equal(used[:count], expected[0])
    np.testing.assert_array_equal(used_centers[:count], expected[1])
    np.testing.assert_array_equal(used_radii[:count], expected[2])
    assert deepest == expected[3]
    assert not mark.any()


def test_reserve_value_read_late_is_the_one_of_its_refresh():
    reserve = RobustReserve(initial=1e-6, cap=1.0, window=8, refresh=4)
    for k in range(1, 9):
        reserve.add(k * 1e-6)
    reserve.add(1e-4)   # after the refresh of the 8th sample, before the next one
    # p90 of the window 1..8 us, its two largest left out (outliers_tolerated)
    assert reserve.value == pytest.approx(6e-6)
    for _ in range(3):
        reserve.add(1e-4)   # the next refresh: the window now holds 4 of 100 us
    assert reserve.value == pytest.approx(1e-4)
    reserve.value = 3e-6   # an override holds until the next refresh
    assert reserve.value == pytest.approx(3e-6)
    for _ in range(4):
        reserve.add(1e-4)
    assert reserve.value == pytest.approx(1e-4)


def test_the_deadline_margin_follows_late_timed_queries_and_is_held_back(crowd):
    scene, prepared, positions, velocities = crowd
    world = CollisionWorld(scene, prepared)
    margin = world.deadline_margin
    world.answer(positions, velocities, Budget.exhaustive())
    world.answer(positions, velocities, Budget.tests(1000))
    assert margin.recorded == 0                     # only timed queries count
    missed = world.counters.deadline_missed
    world.answer(positions, velocities, Budget.seconds(1e-9))   # late whatever happens
    assert world.counters.deadline_missed == missed + 1
    grown = margin.step * (1.0 - margin.target)
    assert margin.late == 1 and margin.share == pytest.approx(grown)
    world.answer(positions, velocities, Budget.seconds(10.0))   # on time
    assert margin.share == pytest.approx(grown - margin.step * margin.target)
    # the margin's seconds are held back from the traversal and the response
    seen = []
    run = world._fused.run

    def spy(*args):
        seen.append(args[5:8])   # reserve_fixed, reserve_row, answer_reserve
        return run(*args)

    world._fused.run = spy
    for share in (0.0, 0.2):
        margin.share = share
        world.answer_reserve.value = world.response_reserve.value = 1e-5
        world.row_reserve.value = 1e-7
        world.answer(positions, velocities, Budget.seconds(1e-3))
    (fixed0, row0, after0), (fixed1, row1, after1) = seen
    assert after1 - after0 == pytest.approx(0.2e-3) and fixed1 - fixed0 == pytest.approx(0.2e-3)
    assert row1 == row0
