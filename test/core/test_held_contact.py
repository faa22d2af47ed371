"""A stiff penalty on light contact masses does not throw objects (held backward-Euler force).

A soft torus (mm units, ~0.2 kg) dropped on a soft puck lying on the ground: its contact sphere
sets weigh ~0.4 g, so a stiffness of 3000 N/m is ~7 m / dt^2 over a 1 ms cycle. A plain
penalty held over the cycle is unstable there (k dt^2 / m >= 4 whatever the damping): on the
former code 1e5 N/m flung the ring off after 6 contact cycles (and on the trial scene's
finer torus 3000 N/m threw the puck ~0.1 m up). The held force of contact_model is
stable for any stiffness.
"""

from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.scene import scene_from_mapping
from dftc_ros.core.world import prepare_scene, Simulation
import numpy as np
import pytest
import trimesh


def ring_on_puck(folder, stiffness):
    """Return the scene: a torus (R 40 mm, r 15 mm) 24 mm above a puck (r 30 mm, h 20 mm)."""
    ring = trimesh.creation.torus(40.0, 15.0, major_sections=32, minor_sections=12)
    puck = trimesh.creation.cylinder(radius=30.0, height=20.0, sections=24)
    ring.export(str(folder / 'ring_mm.stl'))
    puck.export(str(folder / 'puck_mm.obj'))
    soft = {'youngs_modulus': 2.0e4, 'poisson_ratio': 0.35, 'density': 1100.0}
    return scene_from_mapping({
        'name': 'ring_on_puck', 'time_step': 1e-3, 'gravity': [0.0, 0.0, -9.81],
        'ground': {'height': 0.0}, 'contact': {'stiffness': stiffness},
        'collision': {'budget_mode': 'tests', 'test_budget': 10 ** 7},
        'objects': [
            {'name': 'ring', 'kind': 'deformable', 'mesh': str(folder / 'ring_mm.stl'),
             'units': 'mm', 'pose': {'position': [0.0, 0.0, 0.06]}, 'material': soft},
            {'name': 'puck', 'kind': 'deformable', 'mesh': str(folder / 'puck_mm.obj'),
             'units': 'mm', 'pose': {'position': [0.0, 0.0, 0.0105]},
             'material': {'youngs_modulus': 8.0e4, 'poisson_ratio': 0.3,
                          'density': 1200.0}}]})


@pytest.mark.parametrize('stiffness', [3.0e3, 1.0e5])
def test_a_stiff_contact_on_light_sphere_sets_throws_nothing(tmp_path, stiffness):
    scene = ring_on_puck(tmp_path, stiffness)
    sim = Simulation(scene, prepare_scene(scene, PreparedCache(tmp_path / 'cache')))
    contact = sim.physics.contacts[0]
    assert contact.stiffness > 4.0 * contact.mass / scene.time_step ** 2  # plain: unstable
    puck_top, fastest, touched, rebound = 0.0, 0.0, 0, 0.0
    for _ in range(300):
        touched += sim.cycle(Budget.exhaustive()).answer.contact_count > 0
        rebound = max(rebound, float(sim.physics.coarse_velocities(0)[:, 2].mean()))
        puck_top = max(puck_top, float(sim.physics.coarse_positions(1)[:, 2].max()))
        fastest = max(fastest, max(float(np.abs(sim.physics.coarse_velocities(i)).max())
                                   for i in range(2)))
    # the puck (top at 20.5 mm) is squeezed, not thrown; nothing outruns the 0.74 m/s fall
    assert puck_top < 0.03, f'the puck was thrown up to {puck_top * 1e3:.0f} mm'
    assert fastest < 1.5, f'a vertex reached {fastest:.2f} m/s'
    # the ring lands (0.74 m/s): it may bounce back slower, not be flung off after a few cycles
    assert rebound < 0.74, f'the ring left the puck at {rebound:.2f} m/s'
    assert touched > 20, f'the ring touched the puck in only {touched} cycles'
    c = sim.physics.counters
    assert sum(c.blowups) == 0 and sum(c.refused_steps) == 0


def total_energy(sim):
    """Return the mechanical energy (J) of every body and their contact springs.

    Each body's EnergyTerms total (kinetic, elastic, gravity, ground) plus the contact
    planes' springs at their last force f, ``f^2 / 2k`` per vertex, halved: both sides of a
    contact carry the same force on a spring of the pair's stiffness.
    """
    from dftc_ros.core.physics.explicit_step import ROW_CONTACT
    from dftc_ros.core.physics.vertex_contact import C_PUSH, C_STIFFNESS
    energy = 0.0
    for body in sim.physics.bodies:
        rows = body._buffers.vertex_rows[ROW_CONTACT:]
        k = rows[C_STIFFNESS]
        springs = float((rows[C_PUSH][k > 0.0] ** 2 / k[k > 0.0]).sum()) / 4.0
        energy += body.energy().total + springs
    return energy


def resting_ring_on_puck(folder, substep_contact, integrator='rk4', puck_radius=30.0,
                         height=0.033):
    """Return (Simulation, ring mass kg): the default-material ring laid on the puck's rim.

    puck_radius mm: 30 lays the ring's tube (centre circle 40 mm) on the puck's rim, 60 on
    its flat top; height m: the ring's centre.
    """
    ring = trimesh.creation.torus(40.0, 15.0, major_sections=48, minor_sections=24)
    puck = trimesh.creation.cylinder(radius=puck_radius, height=20.0, sections=40)
    ring.export(str(folder / 'torus_mm.stl'))
    puck.export(str(folder / 'puck_mm.obj'))
    scene = scene_from_mapping({
        'name': 'ring_rests_on_puck', 'time_step': 1e-3, 'gravity': [0.0, 0.0, -9.81],
        'ground': {'height': 0.0}, 'integrator': integrator,
        'collision': {'budget_mode': 'tests', 'test_budget': 10 ** 7},
        'objects': [
            {'name': 'ring', 'kind': 'deformable', 'mesh': str(folder / 'torus_mm.stl'),
             'units': 'mm', 'pose': {'position': [0.0, 0.0, height]}},
            {'name': 'puck', 'kind': 'deformable', 'mesh': str(folder / 'puck_mm.obj'),
             'units': 'mm', 'pose': {'position': [0.0, 0.0, 0.0105]}}]})
    sim = Simulation(scene, prepare_scene(scene, PreparedCache(folder / 'cache')))
    sim.substep_contact = substep_contact
    return sim, float(sim.physics.bodies[0].masses.sum())


@pytest.mark.parametrize('substep_contact', [True, False])
def test_a_light_ring_laid_on_a_puck_rim_rests_there_with_contact_in_the_substeps(
        tmp_path, substep_contact):
    # 0.175 kg, E 5e4 Pa: its lightest contact sets weigh 0.36 mg, so a force held over the
    # 1 ms cycle carries 8.9 N/m of the 637 N/m asked and the ring sinks through the rim
    # (held: ring centre 22 mm after 50 ms, on the ground at 15.3 mm after 0.3 s);
    # re-evaluated in the substeps the rim carries it at ~31 mm (tube centre 11 mm above
    # the 20.5 mm rim). Frictionless, that is an unstable equilibrium (the rim circle is
    # inside the tube's centre circle: a shifted ring's centre sinks), so it drifts sideways
    # (~0.1 mm at 0.1 s, doubling every ~40 ms) and slides off after ~0.25 s: its kinetic
    # energy then grows, from the height it loses.
    sim, mass = resting_ring_on_puck(tmp_path, substep_contact)
    ring = sim.physics.bodies[0]
    heights, lifts, kinetic, centres = [], [], [], []
    start = float(ring.masses @ ring.positions[:, 2]) / mass
    for k in range(180 if substep_contact else 60):
        sim.cycle()
        centres.append(float(ring.masses @ ring.positions[:, 2]) / mass)
        heights.append(float(sim.physics.coarse_positions(0)[:, 2].mean()))
        lifts.append(float(ring._buffers.contact_force(1e-3)[2]))
        v = sim.physics.coarse_velocities(0)
        kinetic.append(0.5 * float((ring.masses[:, None] * v ** 2).sum()))
    if not substep_contact:
        assert heights[-1] < 0.025, 'the held force carried the ring (update the docstrings)'
        return
    assert min(heights[60:]) > 0.028, f'the ring sank to {min(heights[60:]) * 1e3:.1f} mm'
    weight = mass * 9.81
    lift = float(np.mean(lifts[60:]))
    assert 0.8 * weight < lift < 1.2 * weight, f'the rim carries {lift:.3f} N of {weight:.3f}'
    # nothing is thrown: the kinetic energy stays below the height the ring lost (it lands
    # from 33 mm with ~2 mJ; the planes that followed each vertex pushed it up instead)
    gained = max(e - weight * (start - h) for e, h in zip(kinetic, centres))
    assert gained < 1e-4, f'kinetic energy exceeds the height lost by {gained:.2e} J'
    c = sim.physics.counters
    assert sum(c.blowups) == 0 and sum(c.refused_steps) == 0 and c.contact_vertices[0] > 0


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_a_ring_resting_on_a_puck_settles_with_contact_in_the_substeps(tmp_path, integrator):
    # the ring laid 0.2 mm above a wide puck's flat top (both soft, the puck on the ground):
    # it lands, rings down and rests. Its kinetic energy decays (it did not, and a ring on
    # a rim slid off, while the contact planes moved with each vertex's own velocity and
    # RK4's normal speeds were rewritten to their substep means), the puck carries its
    # weight, and the total energy (kinetic, elastic, gravity) never rises.
    sim, mass = resting_ring_on_puck(tmp_path, True, integrator, puck_radius=60.0,
                                     height=0.0357)
    ring = sim.physics.bodies[0]
    lifts, kinetic, totals, reported, held = [], [], [], [], []
    for _ in range(250):
        cycle = sim.cycle()
        lifts.append(float(ring._buffers.contact_force(1e-3)[2]))
        reported.append(float(cycle.net_force(0)[2]))   # what the loop reports
        held.append(float(cycle.answer.objects[0].net_force[2]))
        v = sim.physics.coarse_velocities(0)
        glide = ring.masses @ v[:, :2] / mass   # frictionless: it may glide on the top
        kinetic.append(0.5 * float((ring.masses[:, None] * v ** 2).sum())
                       - 0.5 * mass * float(glide @ glide))
        totals.append(total_energy(sim))
    early, late = max(kinetic[:50]), max(kinetic[200:])
    assert late < 0.1 * early, f'kinetic energy {early:.2e} J early, {late:.2e} J late'
    weight = mass * 9.81
    lift = float(np.mean(lifts[200:]))
    assert abs(lift - weight) < 0.02 * weight, f'the puck carries {lift:.3f} N of {weight:.3f}'
    # the reported force is the one that acted (the mean over the substeps), not the
    # answer's held force (which the mass over the cycle caps far below the weight here)
    # (the first step binds the body's kernel buffers: its contact is held, and reported so)
    assert reported[0] == pytest.approx(held[0], rel=1e-12) and lifts[0] == 0.0
    np.testing.assert_allclose(reported[1:], lifts[1:], rtol=1e-12, atol=1e-12)
    assert abs(float(np.mean(held[200:]))) < 0.5 * weight
    # after the puck has landed on the ground (its stiff ground springs' energy swings by
    # mJ over the first ~40 cycles): below 6 % of the ring's weight times 1 mm
    rise = max(np.max(np.array(totals[k:]) - totals[k]) for k in range(50, 250, 10))
    assert rise < 1e-4, f'the total energy rose by {rise:.2e} J'
    c = sim.physics.counters
    assert sum(c.blowups) == 0 and sum(c.refused_steps) == 0 and c.contact_vertices[0] > 0
