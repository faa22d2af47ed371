"""Tabulated stable-step limits of the explicit integrators (the step planner needs one a step).

integrators.explicit_step_limit solves the RK4 stability condition numerically (a scan and a
bisection, ~0.1 ms): too slow for every step. The limit of a mode ``x'' + c x' + w^2 x = 0``
scales exactly: the roots of ``s^2 + c s + w^2`` are ``|s|max`` times a shape that depends only
on ``u = c / (c + 2 w)`` in [0, 1], so ``h(w, c) = g(u) / |s|max`` with one function ``g``.
:func:`rk4_limit_table` tabulates ``g`` at RK4_TABLE_SIZE points of ``u`` (once per process,
~0.2 s); :func:`tabulated_step_limit` (numba, callable from the step kernel) takes the
smaller of the two table entries around ``u``: within the table spacing of the exact limit and
never above it by more than ``g`` varies inside one cell (checked against the exact solver in
test_integrators). Symplectic (leapfrog) has a closed form.
"""

import functools
import math

from dftc_ros.core.physics.integrators import _rk4_step_limit
from numba import njit
import numpy as np

#: Points of the RK4 table in u = c / (c + 2 w).
RK4_TABLE_SIZE = 513

#: Integrator codes of tabulated_step_limit.
RK4_CODE = 0
SYMPLECTIC_CODE = 1
INTEGRATOR_CODES = {'rk4': RK4_CODE, 'symplectic': SYMPLECTIC_CODE}


@njit(cache=True, nogil=True)
def _largest_root(omega, c):
    """Return the largest |s| over the roots of s^2 + c s + omega^2 (omega, c >= 0)."""
    if c <= 2.0 * omega:
        return omega
    return 0.5 * (c + math.sqrt(c * c - 4.0 * omega * omega))


@njit(cache=True)
def _rk4_table(size):
    table = np.empty(size)
    for k in range(size):
        u = k / (size - 1)
        omega = 1.0 - u
        c = 2.0 * u
        table[k] = _rk4_step_limit(omega, c) * _largest_root(omega, c)
    return table


@functools.lru_cache(maxsize=1)
def rk4_limit_table() -> np.ndarray:
    """Return (RK4_TABLE_SIZE,) float64: g(u), the RK4 limit times the largest root modulus."""
    table = _rk4_table(RK4_TABLE_SIZE)
    table.flags.writeable = False
    return table


@njit(cache=True, nogil=True)
def tabulated_step_limit(integrator_code, omega, c, table):
    """Return the largest stable step (s) of an explicit integrator for (omega, c).

    integrator_code: RK4_CODE or SYMPLECTIC_CODE; omega: rad/s >= 0; c: damping rate 1/s
    >= 0; table: rk4_limit_table(). ``inf`` when both are zero.
    """
    if not (omega > 0.0 or c > 0.0):
        return np.inf
    if integrator_code == SYMPLECTIC_CODE:
        return 4.0 / (c + math.sqrt(c * c + 4.0 * omega * omega))
    u = c / (c + 2.0 * omega)
    last = table.shape[0] - 1
    k = min(int(u * last), last - 1)
    return min(table[k], table[k + 1]) / _largest_root(omega, c)


#: Margin on the top-mode estimate in the plan: the estimate is a lower bound refreshed every
#: few steps (integrators.SPECTRUM_*), and between refreshes the state may stiffen up to the
#: health triggers. Measured: the estimate within 1 % of the exact highest eigenvalue on
#: the bunny and dragon dropped on the ground (0.991-1.008 over 300 steps); it lags a
#: spectrum that changes fast (test_top_mode: a crushed box, a box rocking on a corner).
SPECTRUM_MARGIN = 1.1


@njit(cache=True, nogil=True)
def planned_omega_squared(omega_squared_bound, stiffness_factor, rest_omega_squared, estimate):
    """Return the omega^2 (rad^2/s^2) the stable step is planned for.

    The rest spectrum times the worst element's stiffening, capped by the element bound;
    with a converged top-mode estimate (``estimate`` > 0, health.top_mode_estimate) no more
    than SPECTRUM_MARGIN times the larger of it and the rest value: the stiffening of the
    worst element is a bound for the mode that lives in it, not for the mesh.
    """
    omega_sq = min(omega_squared_bound, rest_omega_squared * stiffness_factor)
    if estimate > 0.0:
        omega_sq = min(omega_sq, SPECTRUM_MARGIN * max(estimate, rest_omega_squared))
    return omega_sq


@njit(cache=True, nogil=True)
def estimate_idle(integrator_code, dt, scale, omega_squared_bound, stiffness_factor,
                  rest_omega_squared, rate, table):
    """Say whether no top-mode estimate could lower the substeps of a step of ``dt`` s.

    scale: the factor on the stable step (safety, and the symplectic accuracy factor);
    rate: the damping rate of the plan (1/s). The best an estimate can give is
    SPECTRUM_MARGIN times the rest spectrum.
    """
    bound = min(omega_squared_bound, rest_omega_squared * stiffness_factor)
    best = min(bound, SPECTRUM_MARGIN * rest_omega_squared)
    if not (bound > 0.0 and best > 0.0 and dt > 0.0):
        return True
    plain = scale * tabulated_step_limit(integrator_code, math.sqrt(bound), rate, table)
    least = scale * tabulated_step_limit(integrator_code, math.sqrt(best), rate, table)
    return math.ceil(dt / plain - 1e-9) <= math.ceil(dt / least - 1e-9)


def cached_step_limit(integrator: str, omega: float, damping_rate: float) -> float:
    """Return the stable step (s) of 'rk4' or 'symplectic' from the table (see module)."""
    from dftc_ros.core.physics.integrators import explicit_step_limit

    if integrator not in INTEGRATOR_CODES or not (math.isfinite(omega)
                                                  and math.isfinite(damping_rate)):
        return explicit_step_limit(integrator, omega, damping_rate)
    return float(tabulated_step_limit(INTEGRATOR_CODES[integrator], float(omega),
                                      float(damping_rate), rk4_limit_table()))
