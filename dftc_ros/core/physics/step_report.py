"""What a deformable body's step reports, and the input checks of its public methods.

EnergyTerms and StepReport are the result types of deformable.DeformableBody.step; the
helpers turn user input into checked arrays or raise DftcError naming the field.
"""

from typing import NamedTuple, Tuple

from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.fem import REAL_DTYPE
import numpy as np

#: Energy growth (fraction of the energy scale) in an accepted step that is reported as an
#: event: the step is kept (below energy_tolerance) but the report says energy was gained.
ENERGY_NOTICE = 0.01

OUTCOMES = ('ok', 'adapted', 'recovered', 'refused')


class EnergyTerms(NamedTuple):
    """Mechanical energy of a body, J.

    kinetic, elastic, gravity (relative to the origin, along g), ground (penalty springs) and
    their total.
    """

    kinetic: float
    elastic: float
    gravity: float
    ground: float
    total: float


class StepReport(NamedTuple):
    """What one DeformableBody.step did.

    ok: the state advanced by dt (outcome is not 'refused').
    outcome: 'ok' (as planned), 'adapted' (planned integrator needed more than max_substeps:
    fallback used), 'recovered' (an attempt blew up, was stopped and a retry succeeded) or
    'refused' (no attempt succeeded; the state is unchanged).
    dt: requested step, s. integrator: the integrator of the accepted attempt (the planned
    one when refused). substeps: substeps of the accepted attempt.
    stable_dt: predicted stable substep (s) of the configured integrator at the step start
    (with the safety factor; inf for 'implicit').
    energy: EnergyTerms at the end. energy_growth: (energy change - work in) / energy scale
    of the accepted attempt (<= 0 means dissipation). min_volume_ratio, inverted_count:
    element health at the end. max_speed: m/s at the end. attempts: how many were run.
    events: what happened, in words.
    ground_force: N, mean normal force of the ground over the step (its impulse / dt).
    monitoring_fraction: share of this step's wall time spent monitoring (energy, element
    health, stable-step prediction, bounds, bookkeeping), see DeformableBody.step.
    """

    ok: bool
    outcome: str
    dt: float
    integrator: str
    substeps: int
    stable_dt: float
    energy: EnergyTerms
    energy_growth: float
    min_volume_ratio: float
    inverted_count: int
    max_speed: float
    attempts: int
    events: Tuple[str, ...]
    ground_force: float = 0.0
    monitoring_fraction: float = 0.0


def index_array(indices, count: int, what: str) -> np.ndarray:
    """Return ``indices`` as (k,) int64, each in [0, count), or raise DftcError naming ``what``."""
    array = np.asarray(indices).reshape(-1)
    if array.size and not np.issubdtype(array.dtype, np.integer):
        raise DftcError(f'{what}: indices have dtype {array.dtype}; expected integers')
    array = array.astype(np.int64)
    bad = np.flatnonzero((array < 0) | (array >= count))
    if bad.size:
        raise DftcError(f'{what}: index {int(array[bad[0]])} out of range; expected '
                        f'0 <= index < {count}')
    return array


def finite_vectors(values, shape, what: str) -> np.ndarray:
    """Return ``values`` as float64 of ``shape`` with finite entries, or raise DftcError."""
    array = np.asarray(values, dtype=REAL_DTYPE)
    if array.shape != shape:
        raise DftcError(f'{what}: shape {array.shape}; expected {shape}')
    if not np.all(np.isfinite(array)):
        row = int(np.argwhere(~np.isfinite(array))[0, 0])
        raise DftcError(f'{what}: row {row} is not finite ({array[row].tolist()})')
    return array
