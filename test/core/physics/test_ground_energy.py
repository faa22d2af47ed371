"""The explicit ground (ground.vertex_ground_correction) never gains energy (issue 9 a)."""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.material import Material
import numpy as np
import pytest


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_a_bouncing_cube_never_gains_energy_and_comes_to_rest(integrator):
    # A lightly damped cube dropped 2 cm onto a stiff, damped ground: over the landing, the
    # bounces and the rest, its mechanical energy (kinetic, elastic, gravity, ground springs)
    # never rises above where it was (the ground only dissipates), and the kinetic energy of
    # the resting cube decays to ~0 (a normal speed rewritten to its substep mean after RK4
    # created energy here: the resting cube kept vibrating).
    rest, tets = box_tet_mesh((0.05, 0.05, 0.05), (3, 3, 3), origin=(0.0, 0.0, 0.02))
    material = Material(5e4, 0.3, 1000.0, damping_psi=5.0)
    body = DeformableBody(rest, tets, material, integrator,
                          ground=GroundPlane(0.0, 3e4, 10.0))
    weight = body.total_mass * 9.81
    energies = [body.energy().total]
    kinetic = []
    for _ in range(1500):
        report = body.step(1e-3)
        assert report.ok
        energies.append(report.energy.total)
        kinetic.append(report.energy.kinetic)
    energies = np.array(energies)
    drop = weight * 0.02
    # never above any earlier level (a running maximum), within round-off of the drop energy
    gained = energies[1:] - np.maximum.accumulate(energies)[:-1]
    assert gained.max() < 1e-6 * drop
    assert max(kinetic[:200]) > 0.5 * drop  # it did fall and hit the ground
    # the lightly damped cube still rings after 1.5 s, but its kinetic energy decays and
    # the ground carries its weight (main before this fix, RK4: 0.73 x the drop energy
    # gained, 3e-4 of it left moving, a ground force of 3.7 x the weight)
    assert kinetic[-1] < 1e-4 * drop
    assert kinetic[-1] < 0.5 * kinetic[-500]
    assert report.ground_force == pytest.approx(weight, rel=0.02)
