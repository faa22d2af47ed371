"""How often the machine itself stalls a running thread, on the clocks the deadlines use.

A deadline can only be as tight as the platform lets a thread run. On a virtual machine the
hypervisor takes the virtual CPU away now and then (interrupts, steal time), and the guest
may charge those microseconds to the running thread's CPU clock as well as to the wall clock:
a fixed 12 us numba loop then reads 100-300 us on ``time.thread_time`` in about 1 of 700 runs
on the 2-core CI machine while nothing else runs. A query hit by such a stall after its last
look at the clock ends late by the stall, whatever the query does. :func:`platform_stalls`
measures the stalls' rate and size with a fixed kernel, so `dftc bench collision` can put the
overshoot it measures beside what the platform alone would cause.
"""

import math
from typing import Callable, Dict

from numba import njit
import numpy as np


@njit(cache=True, nogil=True)
def fixed_work(values):
    """Return a sum over ``values``: a fixed amount of arithmetic (~12 us for 20,000 values)."""
    total = 0.0
    for i in range(values.shape[0]):
        total += values[i] * 1.0000001
    return total


def platform_stalls(clock: Callable[[], float], seconds: float = 1.0,
                    threshold_s: float = 50e-6, work=fixed_work,
                    size: int = 20000) -> Dict[str, float]:
    """Run ``work`` back to back for ``seconds`` of ``clock`` and count the stalled runs.

    A run is stalled when it took more than its median plus ``threshold_s``. Returns
    run_s (median run), runs, stalls, stalls_per_s (per second of ``clock``), largest_s (the
    longest stall beyond the median), lost_fraction (stalled time beyond the median over all
    time).
    """
    if not seconds > 0.0 or not threshold_s > 0.0:
        raise ValueError(f'platform_stalls: seconds and threshold_s must be > 0, got '
                         f'{seconds!r}, {threshold_s!r}')
    values = np.linspace(0.0, 1.0, size)
    work(values)
    durations = []
    began = clock()
    while True:
        start = clock()
        work(values)
        end = clock()
        durations.append(end - start)
        if end - began >= seconds:
            break
    runs = np.asarray(durations)
    median = float(np.median(runs))
    excess = runs - median
    stalled = excess > threshold_s
    total = float(runs.sum())
    return {'run_s': median, 'runs': int(runs.size), 'stalls': int(stalled.sum()),
            'stalls_per_s': float(stalled.sum()) / total if total > 0.0 else 0.0,
            'largest_s': float(excess.max()) if runs.size else 0.0,
            'lost_fraction': float(excess[stalled].sum()) / total if total > 0.0 else 0.0}


def hit_probability(stalls_per_s: float, exposed_s: float) -> float:
    """Probability that at least one stall (Poisson at ``stalls_per_s``) falls in ``exposed_s``."""
    return 1.0 - math.exp(-max(0.0, stalls_per_s) * max(0.0, exposed_s))
