"""The ROS-free loop: what the plan leaves out, pose handling, and a closed-loop collision."""

import gc

from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.rigid import quaternion_to_matrix
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.scene import scene_from_mapping
from dftc_ros.core.world import (CollisionWorld, fit_rigid_pose, plan_scene, PosedBody,
                                 prepare_scene, Simulation)
import numpy as np
import pytest


def blob(name, x, vx, seed, kind='deformable', **extra):
    spec = {'name': name, 'kind': kind,
            'shape': {'type': 'blob', 'radius': 0.05, 'noise': 0.2, 'seed': seed,
                      'subdivisions': 3},
            'pose': {'position': [x, 0.002 * seed, 0.0]},
            'material': {'youngs_modulus': 3.0e4, 'poisson_ratio': 0.3, 'density': 1000.0,
                         'damping_psi': 2.0},
            'coarse': {'target_faces': 120},
            'sphere_tree': {'method': 'kmeans', 'depth': 2}}
    if kind != 'static':
        spec['velocity'] = {'linear': [vx, 0.0, 0.0]}
    spec.update(extra)
    return spec


def two_blobs(**collision):
    return scene_from_mapping({
        'name': 'two_blobs', 'time_step': 1e-3, 'gravity': [0, 0, 0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'collision': dict({'budget_mode': 'tests', 'test_budget': 100000}, **collision),
        'objects': [blob('left', -0.058, 0.4, 1), blob('right', 0.058, -0.4, 2)]})


@pytest.fixture(scope='module')
def prepared_two_blobs(tmp_path_factory):
    scene = two_blobs()
    return prepare_scene(scene, PreparedCache(tmp_path_factory.mktemp('cache')))


def test_plan_leaves_out_fem_and_trees_that_cannot_matter():
    scene = scene_from_mapping({'objects': [
        blob('soft', 0.0, 0.0, 1), blob('wall', 0.3, 0.0, 2, kind='static'),
        blob('tool', 0.6, 0.0, 3, kind='kinematic'), blob('far', 0.9, 0.0, 4, kind='rigid')],
        'collision': {'pairs': [['soft', 'wall'], ['soft', 'tool']]}})
    plan = plan_scene(scene)
    dynamics = {p.name: p.dynamics for p in plan.objects}
    assert dynamics == {'soft': 'fem', 'wall': 'static', 'tool': 'kinematic', 'far': 'rigid'}
    trees = {p.name: p.tree_update for p in plan.objects if p.sphere_tree}
    assert trees == {'soft': 'heuristic', 'wall': 'once', 'tool': 'rigid'}
    text = '\n'.join(plan.describe())
    assert 'far: rigid dynamics, no sphere tree' in text and 'in no collision pair' in text


def test_rigid_pose_fit_recovers_a_rotation_and_translation():
    rng = np.random.default_rng(0)
    rest = rng.normal(size=(50, 3))
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    rotation = quaternion_to_matrix(q)
    moved = rest @ rotation.T + [0.3, -0.2, 1.0]
    fitted, origin = fit_rigid_pose(rest, moved)
    np.testing.assert_allclose(fitted, rotation, atol=1e-12)
    np.testing.assert_allclose(origin, [0.3, -0.2, 1.0], atol=1e-12)


def test_posed_body_twist_comes_from_stamped_commands():
    rest = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.0]])
    body = PosedBody(rest, (0, 0, 0), (0, 0, 0, 1))
    body.command((0.0, 0.0, 0.0), (0, 0, 0, 1), stamp=1.0)
    half_turn_z = (0.0, 0.0, np.sin(0.05), np.cos(0.05))  # 0.1 rad about z
    body.command((0.02, 0.0, 0.0), half_turn_z, stamp=1.1)
    np.testing.assert_allclose(body.linear, [0.2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(body.angular, [0.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(body.positions[3], [0.02, 0.0, 0.0], atol=1e-12)
    static = PosedBody(rest, (0, 0, 0), (0, 0, 0, 1), static=True)
    with pytest.raises(DftcError, match='static'):
        static.command((1, 0, 0), (0, 0, 0, 1))


def test_scripted_motion_translates_or_turns_and_stops():
    from dftc_ros.core.physics.rigid import quaternion_multiply, rotation_quaternion
    from dftc_ros.core.plan import pose_matrix
    from dftc_ros.core.scene import Motion, Twist

    rest = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.0]])
    start = (0.0, 0.0, np.sin(0.2), np.cos(0.2))
    slide = PosedBody(rest, (0, 0, 0), start,
                      motion=Motion(Twist(linear=(0.0, 0.0, -0.02)), start=0.0, stop=0.01))
    spin = PosedBody(rest, (0, 0, 0), start,
                     motion=Motion(Twist(angular=(0.0, 3.0, 0.0)), start=0.0, stop=0.01))
    expected = np.array(start)
    for step in range(15):
        slide.advance(1e-3)
        spin.advance(1e-3)
        if step < 10:
            q = quaternion_multiply(rotation_quaternion(np.array([0.0, 3e-3, 0.0])), expected)
            expected = q / np.linalg.norm(q)
    np.testing.assert_array_equal(slide.orientation, start)  # a translation does not turn
    np.testing.assert_allclose(slide.position, [0.0, 0.0, -2e-4], rtol=1e-12)
    np.testing.assert_allclose(slide.positions, rest @ slide.rotation().T + [0, 0, -2e-4])
    np.testing.assert_allclose(spin.orientation, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(spin.positions, rest @ pose_matrix(expected).T, atol=1e-15)
    for body in (slide, spin):  # past the stop: no twist
        assert not body.linear.any() and not body.angular.any()
        assert not body.velocities.any()


def run(scene, prepared, cycles, budget=None):
    sim = Simulation(scene, prepared)
    history = []
    for _ in range(cycles):
        report = sim.cycle(budget)
        history.append(report.answer)
    return sim, history


@pytest.mark.parametrize('substep_contact', [False, True])
def test_two_blobs_meet_receive_opposite_forces_and_separate(prepared_two_blobs,
                                                             substep_contact):
    # substep_contact: the contacts re-evaluated in the FEM substeps (physics.vertex_contact)
    # bounce them too (restitution ~0.75 against ~0.83 held; they froze on the energy
    # check while RK4's normal speeds were rewritten to their substep means)
    scene = two_blobs()
    sim = Simulation(scene, prepared_two_blobs)
    sim.substep_contact = substep_contact
    assert sim.physics.warnings == []

    def energy():
        return sum(b.energy().kinetic + b.energy().elastic for b in sim.physics.bodies)

    before = energy()
    history, sprung = [], 0
    for _ in range(400):
        history.append(sim.cycle().answer)
        sprung = max(sprung, max(sim.physics.counters.contact_vertices))
    assert (sprung > 0) == substep_contact
    touching = [a for a in history if a.contact_count]
    assert len(touching) > 10, 'the blobs never touched'
    for answer in touching:
        left, right = answer.objects
        np.testing.assert_allclose(left.net_force, -right.net_force, atol=1e-9)
        assert left.net_force[0] < 0 < right.net_force[0]  # pushed apart along x
    vx_left = sim.physics.coarse_velocities(0)[:, 0].mean()
    vx_right = sim.physics.coarse_velocities(1)[:, 0].mean()
    assert vx_left < 0 < vx_right, 'the blobs did not bounce apart'
    assert vx_right - vx_left > 0.5 * 0.8, 'the blobs bounced apart at under half the speed'
    assert energy() <= before, 'the contact created energy'
    assert sum(sim.physics.counters.blowups) == 0
    for i in range(2):
        assert np.isfinite(sim.physics.coarse_positions(i)).all()
    assert not any(sim.physics.counters.refused_steps)
    counters = sim.collision.counters
    assert counters.pairs_ruled_out > 0  # apart at the start: the broad phase skipped them
    assert counters.pairs_traversed >= len(touching)
    assert counters.pairs_traversed + counters.pairs_ruled_out == counters.pairs_considered


def test_the_closed_loop_reads_the_same_forces_as_the_object_views(prepared_two_blobs):
    sim = Simulation(two_blobs(), prepared_two_blobs)
    touched = 0
    for _ in range(400):
        objects = sim.cycle().answer.objects
        for i in range(len(objects)):
            alone = objects.forces(i)  # before the view is built
            np.testing.assert_array_equal(alone, objects[i].forces)
            assert objects.forces(i) is objects[i].forces  # built: the view's own array
            touched += bool(np.any(alone))
        if touched >= 20:
            break
    assert touched >= 20  # the blobs met


@pytest.mark.parametrize('mode', ['heuristic', 'conservative'])
def test_contact_does_not_create_energy(prepared_two_blobs, mode):
    sim = Simulation(two_blobs(), prepared_two_blobs, tree_update=mode)
    energies = []
    for _ in range(400):
        sim.cycle(Budget.exhaustive())
        energies.append(sum(b.energy().kinetic + b.energy().elastic
                            for b in sim.physics.bodies))
    # the conservative bounds only find contacts: depth comes from the heuristic spheres,
    # so the bounds' growth under deformation pumps no energy in (it did: x6 before)
    assert max(energies) <= energies[0] * 1.15
    assert energies[-1] < energies[0] * 1.15


def test_deterministic_budget_gives_identical_runs(prepared_two_blobs):
    scene = two_blobs(test_budget=300)
    first, a = run(scene, prepared_two_blobs, 120)
    second, b = run(scene, prepared_two_blobs, 120)
    assert any(x.interrupted for x in a)
    for x, y in zip(a, b):
        assert x.statistics()['sphere_tests'] == y.statistics()['sphere_tests']
        np.testing.assert_array_equal(x.objects[0].forces, y.objects[0].forces)
    np.testing.assert_array_equal(first.physics.coarse_positions(1),
                                  second.physics.coarse_positions(1))


def test_query_refuses_bad_states(prepared_two_blobs):
    sim = Simulation(two_blobs(), prepared_two_blobs)
    positions, velocities = sim.physics.coarse_states()
    positions[1][3, 0] = np.nan
    with pytest.raises(DftcError, match='right: coarse positions are not finite'):
        sim.collision.answer(positions, velocities, Budget.exhaustive())
    with pytest.raises(DftcError, match='must be'):
        sim.collision.answer([positions[0], positions[1][:5]], velocities)


def test_a_short_wall_clock_deadline_interrupts_and_still_answers(prepared_two_blobs):
    scene = two_blobs()
    sim = Simulation(scene, prepared_two_blobs)
    sim.warm_up()
    for _ in range(60):  # bring them into contact
        sim.cycle()
    positions, velocities = sim.physics.coarse_states()
    full = sim.collision.answer(positions, velocities, Budget.exhaustive())
    assert full.contact_count > 0 and not full.interrupted
    quick = sim.collision.answer(positions, velocities, Budget.tests(2))
    assert quick.interrupted and quick.traversal.pending.shape[0] > 0
    # the interrupted answer works from inner spheres: it still pushes the right way
    assert quick.objects[0].net_force[0] < 0 < quick.objects[1].net_force[0]


def test_the_garbage_collector_waits_until_the_query_has_answered(prepared_two_blobs):
    """A collection triggered inside a query would count against its deadline."""
    world = Simulation(two_blobs(), prepared_two_blobs).collision
    positions = [p.coarse.vertices + [x, 0.0, 0.0]
                 for p, x in zip(prepared_two_blobs, (-0.04, 0.04))]
    velocities = [np.zeros_like(x) for x in positions]
    inside = []
    collected = []
    run = world._fused.run

    def traced_run(*args, **kwargs):
        inside.append(True)
        try:
            return run(*args, **kwargs)
        finally:
            inside.pop()

    def on_collect(phase, info):
        if phase == 'start':
            collected.append(bool(inside))

    world._fused.run = traced_run
    threshold = gc.get_threshold()
    gc.callbacks.append(on_collect)
    try:
        gc.set_threshold(1, 1, 1)   # collect at every allocation of a container
        for _ in range(5):
            answer = world.answer(positions, velocities, Budget.seconds(1e-3))
            [[] for _ in range(3)]   # the caller's allocations: the deferred collection
    finally:
        gc.set_threshold(*threshold)
        gc.callbacks.remove(on_collect)
    assert answer.contact_count > 0 and gc.isenabled()
    assert collected and not any(collected)


def test_warm_up_measures_the_query_floor_with_an_injected_clock(prepared_two_blobs):
    """The floor is the time of a query whose traversal gets no time, on the world's clock."""
    ticks = iter(range(10 ** 9))
    tick_s = 1e-6

    def clock():  # every reading advances one microsecond: the floor counts clock readings
        return next(ticks) * tick_s

    world = CollisionWorld(two_blobs(), prepared_two_blobs, clock=clock)
    assert world.query_floor_s == 0.0
    world.warm_up()
    floor = world.query_floor_s
    assert floor > 0.0 and np.isfinite(floor)
    assert world.counters.queries == 0  # warm-up queries are not counted
    positions = [p.coarse.vertices for p in prepared_two_blobs]
    velocities = [np.zeros_like(x) for x in positions]
    answer = world.answer(positions, velocities, Budget.seconds(1e-9, clock))
    # a query below the floor tests nothing, answers from the root pair, and ends late
    assert answer.traversal.tests == 0 and answer.interrupted
    assert answer.total_s == pytest.approx(floor, abs=3 * tick_s)
    assert world.counters.deadline_missed == 1


def test_a_pair_subset_queries_only_those_pairs(tmp_path):
    scene = scene_from_mapping({
        'name': 'three', 'time_step': 1e-3, 'gravity': [0, 0, 0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'collision': {'budget_mode': 'tests', 'test_budget': 100000},
        'objects': [blob('a', -0.04, 0.0, 1), blob('b', 0.04, 0.0, 2),
                    blob('c', 0.0, 0.0, 3)]})
    prepared = prepare_scene(scene, PreparedCache(tmp_path))
    positions = [p.coarse.vertices + spec.pose.position for p, spec in
                 zip(prepared, scene.objects)]
    velocities = [np.zeros_like(x) for x in positions]
    whole = CollisionWorld(scene, prepared).answer(positions, velocities)
    assert {tuple(p) for p in whole.candidate_pairs} == {(0, 1), (0, 2), (1, 2)}
    shard = CollisionWorld(scene, prepared, pair_subset=[('c', 'a'), (1, 2)])
    part = shard.answer(positions, velocities)
    assert {tuple(p) for p in part.candidate_pairs} == {(0, 2), (1, 2)}
    assert part.contact_count > 0
    with pytest.raises(DftcError, match='not a collision pair'):
        CollisionWorld(scene, prepared, pair_subset=[('a', 'a')])
    with pytest.raises(DftcError, match='object names or indices'):
        CollisionWorld(scene, prepared, pair_subset=[('a', 'nobody')])


def test_a_shard_of_some_objects_answers_as_a_scene_of_only_those(tmp_path):
    # a shard holding two of three objects takes their rows out of the scene's states
    # (CollisionWorld._tree_states); the wrong rows would move its spheres elsewhere
    def three(names):
        objects = {'a': blob('a', -0.04, 0.0, 1), 'b': blob('b', 0.04, 0.0, 2),
                   'c': blob('c', 0.0, 0.0, 3)}
        return scene_from_mapping({
            'name': 'three', 'time_step': 1e-3, 'gravity': [0, 0, 0],
            'contact': {'stiffness': 400.0, 'damping': 1.0},
            'collision': {'budget_mode': 'tests', 'test_budget': 10 ** 7},
            'objects': [objects[n] for n in names]})

    scene = three('abc')
    prepared = prepare_scene(scene, PreparedCache(tmp_path))
    rng = np.random.default_rng(5)
    positions = [p.coarse.vertices + spec.pose.position + rng.normal(0, 1e-3, (1, 3))
                 for p, spec in zip(prepared, scene.objects)]
    velocities = [rng.normal(0.0, 0.05, x.shape) for x in positions]
    shard = CollisionWorld(scene, prepared, pair_subset=[('a', 'c')])
    assert shard.tree_objects == [0, 2]
    alone = CollisionWorld(three('ac'), [prepared[0], prepared[2]])
    for _ in range(2):   # the second query reuses the shard's row buffers
        part = shard.answer(positions, velocities)
        whole = alone.answer([positions[0], positions[2]], [velocities[0], velocities[2]])
        assert part.contact_count == whole.contact_count > 0
        for mine, same in ((0, 0), (2, 1)):
            np.testing.assert_array_equal(part.objects[mine].forces,
                                          whole.objects[same].forces)
        assert not np.abs(part.objects[1].forces).any()
        positions = [x + 1e-3 for x in positions]


def test_answers_say_the_level_they_reached(prepared_two_blobs):
    sim = Simulation(two_blobs(), prepared_two_blobs)
    for _ in range(60):
        sim.cycle()
    positions, velocities = sim.physics.coarse_states()
    full = sim.collision.answer(positions, velocities, Budget.exhaustive())
    assert full.contact_level == full.leaf_level and not full.root_level
    starved = sim.collision.answer(positions, velocities, Budget.tests(0))
    assert starved.interrupted and starved.contact_level in (-1, 0)
    assert starved.root_level == (starved.contact_count > 0)
    assert sim.collision.counters.root_level == int(starved.root_level)
    stats = starved.statistics()
    assert stats['contact_level'] == starved.contact_level and 'response_skipped_rows' in stats


def test_nearly_incompressible_material_is_warned_about_at_load(prepared_two_blobs):
    # Issue 9 d: linear tets lock at nu close to 0.5; the scene load says so.
    from dftc_ros.core.world import PhysicsWorld

    locking = blob('left', -0.058, 0.4, 1)
    locking['material'] = dict(locking['material'], poisson_ratio=0.49)
    scene = scene_from_mapping({
        'name': 'locking', 'time_step': 1e-3, 'gravity': [0, 0, 0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'objects': [locking, blob('right', 0.058, -0.4, 2)]})
    warnings = PhysicsWorld(scene, prepared_two_blobs).warnings
    assert len([w for w in warnings if 'poisson_ratio 0.49' in w]) == 1
    assert any(w.startswith('left:') and 'lock' in w for w in warnings)
    plain = PhysicsWorld(two_blobs(), prepared_two_blobs).warnings
    assert not any('poisson' in w for w in plain)


def test_blowups_refusals_and_adapted_steps_are_counted(prepared_two_blobs):
    world = Simulation(two_blobs(), prepared_two_blobs).physics
    left, right = world.bodies
    left.max_substeps = 1       # a 20 ms step needs more: adapted (implicit fallback)
    right.energy_tolerance = -1.0  # every attempt fails the energy check: refused
    step = world.step(dt=0.02)
    c = world.counters
    assert step.reports[0].outcome == 'adapted' and c.adapted_steps == [1, 0]
    assert not step.reports[1].ok and c.refused_steps == [0, 1]
    assert c.blowups == [0, step.reports[1].attempts] and c.blowups[1] >= 2
    assert any('right: refused' in e for e in step.events)


def scaled_blobs(size, speed, contact=None):
    """Two blobs of diameter ``size`` (m) meeting head-on at ``speed`` each (auto contact)."""
    objects = [blob('left', -0.58 * size, speed, 1), blob('right', 0.58 * size, -speed, 2)]
    for o in objects:
        o['shape']['radius'] = 0.5 * size
        o['pose']['position'][1] *= size / 0.1
        o['material']['damping_psi'] = 20.0 * size
    return scene_from_mapping({
        'name': 'scaled', 'time_step': 1e-3, 'gravity': [0, 0, 0],
        'contact': contact or {}, 'objects': objects,
        'collision': {'budget_mode': 'tests', 'test_budget': 10 ** 7}})


@pytest.mark.parametrize('size, speed, cycles', [(0.01, 0.04, 400), (0.1, 0.4, 400),
                                                 (1.0, 0.4, 2500)])
def test_auto_contact_bounces_without_injecting_energy_from_1cm_to_1m(tmp_path_factory, size,
                                                                      speed, cycles):
    scene = scaled_blobs(size, speed)
    sim = Simulation(scene, prepare_scene(scene, PreparedCache(tmp_path_factory.mktemp('c'))))
    assert [c.stiffness_source for c in sim.collision.contacts] == ['auto']
    bodies = sim.physics.bodies

    def energy():
        return sum(b.energy().kinetic + b.energy().elastic for b in bodies)

    def relative_speed():
        vx = [float(b.masses @ b.velocities[:, 0] / b.total_mass) for b in bodies]
        return vx[1] - vx[0]

    before, approach = energy(), relative_speed()
    touched = 0
    for _ in range(cycles):
        touched += sim.cycle().answer.contact_count > 0
    restitution = -relative_speed() / approach
    assert touched > 5
    assert 0.3 < restitution <= 1.0, 'the blobs did not bounce, or left faster than they came'
    assert energy() <= 1.02 * before, 'the contact injected energy'
    c = sim.physics.counters
    assert c.blowups == [0, 0] and c.refused_steps == [0, 0] and c.adapted_steps == [0, 0]


def press_scene():
    """Return a scene: a kinematic capsule pressed ~5 mm into a soft block, then held."""
    trees = {'method': 'kmeans', 'depth': 2}
    return scene_from_mapping({
        'name': 'press', 'time_step': 1e-3, 'gravity': [0, 0, -9.81],
        'ground': {'height': 0.0, 'stiffness': 2.0e3, 'damping': 0.5},
        'collision': {'budget_mode': 'tests', 'test_budget': 10 ** 6,
                      'pairs': [['tool', 'block']]},
        'objects': [
            {'name': 'block', 'kind': 'deformable',
             'shape': {'type': 'box', 'extents': [0.08, 0.08, 0.04], 'resolution': 0.02},
             'pose': {'position': [0.0, 0.0, 0.02]}, 'fixed_below': 0.002,
             'material': {'youngs_modulus': 2.0e4, 'poisson_ratio': 0.35, 'density': 800.0,
                          'damping_psi': 2.0},
             'coarse': {'target_faces': 600}, 'sphere_tree': trees},
            {'name': 'tool', 'kind': 'kinematic',
             'shape': {'type': 'capsule', 'radius': 0.01, 'length': 0.03, 'sections': 12},
             'pose': {'position': [0.0, 0.0, 0.066]},
             'motion': {'linear': [0.0, 0.0, -0.02], 'start': 0.0, 'stop': 0.3},
             'coarse': {'target_faces': 200}, 'sphere_tree': trees}]})


def test_a_pressing_tool_reaches_a_steady_force(tmp_path_factory):
    scene = press_scene()
    sim = Simulation(scene, prepare_scene(scene, PreparedCache(tmp_path_factory.mktemp('p'))))
    force = np.array([sim.cycle().answer.objects[0].net_force[2] for _ in range(900)])
    held = force[500:]  # the tool stopped at 0.3 s; 0.2 s later the block has settled
    assert held.mean() < -0.05, 'the tool does not press on the block'
    assert held.std() < 0.05 * abs(held.mean()), 'the pressing force does not settle'
    early, late = np.abs(held[:200]).mean(), np.abs(held[200:]).mean()
    assert abs(late - early) < 0.03 * early, 'the pressing force drifts'
    c = sim.physics.counters
    assert c.blowups == [0, 0] and c.refused_steps == [0, 0]


def hertz_force(youngs_modulus, poisson_ratio, radius, depth):
    """Return the Hertz force (N) of a rigid sphere ``depth`` deep in an elastic half-space."""
    e_star = youngs_modulus / (1.0 - poisson_ratio ** 2)
    return 4.0 / 3.0 * e_star * np.sqrt(radius) * depth ** 1.5


def test_auto_contact_presses_the_shipped_block_with_the_hertz_force(tmp_path_factory):
    # config/tool_press.yaml with contact auto: the capsule's 1 cm tip ends 19 mm deep in the
    # block (E 2e4 Pa, nu 0.35) at 1.4 s. The held force is the block's, within 1.5x of
    # Hertz; the former auto (a Hertz-like penalty in series with the FEM) held 2.5 N.
    from dataclasses import replace

    from dftc_ros.core.scene import find_scene, load_scene

    shipped = load_scene(find_scene('tool_press'))
    scene = replace(shipped, contact=replace(shipped.contact, stiffness='auto',
                                             damping='auto'))
    sim = Simulation(scene, prepare_scene(scene, PreparedCache(tmp_path_factory.mktemp('h'))))
    assert [c.stiffness_source for c in sim.collision.contacts] == ['auto']
    tool = [o.name for o in scene.objects].index('tool')
    force = np.array([sim.cycle().answer.objects[tool].net_force[2] for _ in range(1600)])
    held = float(force[1500:].mean())
    expected = hertz_force(2.0e4, 0.35, 0.01, 0.019)
    assert 1.0 / 1.5 < held / expected < 1.5, f'{held:.3g} N against Hertz {expected:.3g} N'
    c = sim.physics.counters
    assert sum(c.blowups) == 0 and sum(c.refused_steps) == 0
