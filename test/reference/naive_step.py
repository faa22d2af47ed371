"""Plain numpy/Python reference of one explicit DeformableBody step (no ground).

The rules of dftc_ros.core.physics.explicit_step.explicit_step written out naively: the
stable substep from the element bounds, the rest spectrum and the top-mode estimate
through the exact stability solver (integrators.explicit_step_limit), the substep count,
RK4 or leapfrog with the reference element forces, the energy of the end state and the
energy growth of the step.
Only for bodies without ground (the per-vertex ground correction has its own reference in
naive_fem).
"""

import math

from dftc_ros.core.physics.integrators import explicit_step_limit
from dftc_ros.core.physics.step_limit import SPECTRUM_MARGIN
import numpy as np
from reference import naive_fem


def planned_substeps(integrator, dt, health, rest_omega_squared, rest_damping_rate, safety,
                     plan_factor=1.0):
    """Return (stable substep s, substeps) of the plan from an ElementHealth.

    With a top-mode estimate, at most SPECTRUM_MARGIN times the larger of it and the rest
    value (step_limit.planned_omega_squared).
    """
    omega_sq = min(health.omega_squared_bound, rest_omega_squared * health.stiffness_factor)
    if health.omega_squared_estimate > 0.0:
        omega_sq = min(omega_sq, SPECTRUM_MARGIN * max(health.omega_squared_estimate,
                                                       rest_omega_squared))
    rate = min(health.damping_rate_bound, rest_damping_rate * health.stretch_factor)
    stable = safety * plan_factor * explicit_step_limit(integrator, math.sqrt(omega_sq), rate)
    return stable, max(1, math.ceil(dt / stable - 1e-9))


def step(integrator, rest, tets, masses, lam, mu, phi, psi, x, v, dt, substeps, constant,
         kappa=0.0, j_threshold=0.6):
    """Return (x, v) after ``substeps`` steps of dt / substeps under tet + constant forces."""
    sub_dt = dt / substeps

    def acceleration(positions, velocities):
        forces = constant + naive_fem.mesh_forces(rest, tets, positions, velocities, lam, mu,
                                                  phi, psi, kappa, j_threshold)
        return forces / masses[:, None]

    if integrator == 'symplectic':
        return naive_fem.leapfrog_run(x, v, sub_dt, substeps, acceleration,
                                      lambda xx, vv: (xx, vv))
    for _ in range(substeps):
        x, v = naive_fem.rk4_step(x, v, sub_dt, acceleration)
    return x, v


def mechanical_energy(rest, tets, masses, lam, mu, gravity, x, v, kappa=0.0, j_threshold=0.6):
    """Return kinetic + elastic + gravity energy (J) of (x, v)."""
    kinetic = 0.5 * float(np.sum(masses[:, None] * v * v))
    elastic = naive_fem.mesh_energy(rest, tets, x, lam, mu, kappa, j_threshold)
    gravity_energy = -float(np.sum(masses * (x @ np.asarray(gravity, dtype=np.float64))))
    return kinetic + elastic + gravity_energy


def energy_growth(start_energy, end_energy, work, scale):
    """Return the step's energy growth as a fraction of its scale (as the kernel does)."""
    return (end_energy - start_energy - work) / max(scale, abs(work))
