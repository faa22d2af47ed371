"""Shared pieces of the deadline benchmarks: contact states of a scene, timed whole queries.

:func:`contact_states` runs a scene closed loop with the exhaustive answer (the trajectory does
not depend on the machine) and keeps evenly spaced states that have a contact;
:func:`time_queries` answers such states under one deadline and returns per-query figures of
the *whole* collision query (sphere update, broad phase, traversal, response), which is what
the deadline promises.
"""

import time
from typing import Dict, List, Sequence, Tuple

from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.world import CollisionWorld, Simulation
import numpy as np

CLOCKS = {'wall': time.perf_counter, 'cpu': time.thread_time}


def contact_states(simulation: Simulation, cycles: int, keep: int
                   ) -> List[Tuple[List[np.ndarray], List[np.ndarray]]]:
    """Run ``cycles`` exhaustive cycles; return up to ``keep`` states with a contact."""
    found = []
    for _ in range(cycles):
        positions, velocities = simulation.physics.coarse_states()
        report = simulation.cycle(Budget.exhaustive())
        if report.answer.contact_count:
            found.append((positions, velocities))
    if len(found) > keep:
        picks = np.unique(np.round(np.linspace(0, len(found) - 1, keep)).astype(int))
        found = [found[i] for i in picks]
    return found


def time_queries(world: CollisionWorld, states: Sequence, budget: Budget, repeats: int,
                 settle: int = 10) -> Dict[str, np.ndarray]:
    """Answer the states round robin ``repeats`` times under ``budget`` (after ``settle``).

    Returns arrays: total_s (on the budget's clock), overshoot_s, interrupted (bool),
    candidate_pairs, root_level (bool), skipped_rows.
    """
    for k in range(settle):
        positions, velocities = states[k % len(states)]
        world.answer(positions, velocities, budget)
    out = {key: np.empty(repeats) for key in ('total_s', 'overshoot_s', 'interrupted',
                                              'candidate_pairs', 'root_level',
                                              'skipped_rows')}
    for k in range(repeats):
        positions, velocities = states[k % len(states)]
        answer = world.answer(positions, velocities, budget)
        out['total_s'][k] = answer.total_s
        out['overshoot_s'][k] = answer.overshoot_s
        out['interrupted'][k] = answer.interrupted
        out['candidate_pairs'][k] = answer.candidate_pairs.shape[0]
        out['root_level'][k] = answer.root_level
        out['skipped_rows'][k] = answer.skipped_rows
    return out


def write_csv(path, columns: Sequence[str], rows: Sequence[Dict]) -> None:
    """Write ``rows`` (dicts with at least ``columns``) as CSV with exactly those columns."""
    lines = [','.join(columns)]
    for row in rows:
        cells = []
        for key in columns:
            value = row[key]
            cells.append(f'{value:.9g}' if isinstance(value, float) else str(value))
        lines.append(','.join(cells))
    path.write_text('\n'.join(lines) + '\n')
