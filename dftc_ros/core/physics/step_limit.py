"""Cached stable-step limits of the explicit integrators (the step planner calls it each step).

integrators.explicit_step_limit solves the RK4 stability condition numerically (a scan and a
bisection, ~0.1 ms). The planner needs it every step for slowly changing (omega, c), so
:func:`cached_step_limit` evaluates it on a geometric grid (ratio ``GRID`` in omega and in c)
at the corners of the grid cell holding (omega, c) and returns the smallest corner value: the
same limit to within the grid ratio, never above it by more than the variation inside one
cell, computed once per cell.
"""

import math

from dftc_ros.core.physics.integrators import explicit_step_limit

#: Grid ratio of the cache in omega and in the damping rate.
GRID = 1.01
_LOG = math.log(GRID)
_CACHE = {}
_CACHE_LIMIT = 100000


def _cell(value):
    return math.floor(math.log(value) / _LOG) if value > 0.0 else None


def _corner(index, offset):
    return 0.0 if index is None else GRID ** (index + offset)


def cached_step_limit(integrator: str, omega: float, damping_rate: float) -> float:
    """Return explicit_step_limit(integrator, omega, damping_rate) from the grid cache, s."""
    if integrator not in ('rk4', 'symplectic') or not (math.isfinite(omega)
                                                       and math.isfinite(damping_rate)):
        return explicit_step_limit(integrator, omega, damping_rate)
    key = (integrator, _cell(omega), _cell(damping_rate))
    value = _CACHE.get(key)
    if value is None:
        _, io, ic = key
        value = min(explicit_step_limit(integrator, _corner(io, a), _corner(ic, b))
                    for a in (0, 1) for b in (0, 1))
        if len(_CACHE) >= _CACHE_LIMIT:
            _CACHE.clear()
        _CACHE[key] = value
    return value
