"""Which late collision queries a stall explains: stage times of late queries against typical.

A query under a deadline ends late for one of two reasons. A *stall* (the VM took the thread
away, :mod:`dftc_ros.bench.platform_stalls`, or the process was preempted) makes one stage
take much longer than it usually does, after the last clock reading could react. A
*structural* overshoot is work the reserves did not leave room for: every stage takes its
usual time and the query still ends late. :func:`staged_queries` answers states under a
budget and keeps every query's stage times (perf_counter seconds: update with the Python
before the kernel, broad phase, traversal, response, and the rest up to the answer handed
back); :func:`explain_late` compares each late query's stages with the median of the
queries on time: a late query is *explained* when its stages' excess over that median is at
least its overshoot, and *unexplained* (structural) otherwise.
"""

from typing import Dict, Sequence

import numpy as np

STAGES = ('update', 'broadphase', 'traversal', 'response', 'answer')


def staged_queries(world, states: Sequence, budget, repeats: int,
                   settle: int = 10) -> Dict[str, np.ndarray]:
    """Answer ``states`` round robin ``repeats`` times under ``budget`` (after ``settle``).

    Returns arrays: total_s (on the budget's clock), overshoot_s, interrupted (bool),
    root_level (bool), skipped_rows, stages (repeats, 5) seconds (:data:`STAGES`, wall).
    """
    import time

    for k in range(settle):
        positions, velocities = states[k % len(states)]
        world.answer(positions, velocities, budget)
    out = {key: np.empty(repeats) for key in ('total_s', 'overshoot_s', 'interrupted',
                                              'root_level', 'skipped_rows')}
    stages = np.empty((repeats, len(STAGES)))
    for k in range(repeats):
        positions, velocities = states[k % len(states)]
        began = time.perf_counter()
        answer = world.answer(positions, velocities, budget)
        wall = time.perf_counter() - began
        out['total_s'][k] = answer.total_s
        out['overshoot_s'][k] = answer.overshoot_s
        out['interrupted'][k] = answer.interrupted
        out['root_level'][k] = answer.root_level
        out['skipped_rows'][k] = answer.skipped_rows
        parts = (answer.update_s, answer.broadphase_s, answer.traversal_s, answer.response_s)
        stages[k, :4] = parts
        stages[k, 4] = max(0.0, wall - sum(parts))
    out['stages'] = stages
    return out


def explain_late(timed: Dict[str, np.ndarray]) -> Dict[str, object]:
    """Split the late queries of :func:`staged_queries` into explained and structural.

    Returns late, explained, unexplained (counts), unexplained_overshoot_p50_s /
    _max_s (0 without any), stage_of_excess: per stage of :data:`STAGES` the explained
    late queries whose largest excess was in it, typical_s: the median stage times of the
    queries on time.
    """
    over = np.asarray(timed['overshoot_s'])
    stages = np.asarray(timed['stages'])
    late = over > 0.0
    on_time = stages[~late] if (~late).any() else stages
    typical = np.median(on_time, axis=0)
    excess = np.clip(stages[late] - typical, 0.0, None)
    explained = excess.sum(axis=1) >= over[late]
    largest = np.argmax(excess, axis=1) if excess.size else np.zeros(0, dtype=int)
    structural = over[late][~explained]
    return {
        'late': int(late.sum()), 'explained': int(explained.sum()),
        'unexplained': int((~explained).sum()),
        'unexplained_overshoot_p50_s': float(np.median(structural)) if structural.size
        else 0.0,
        'unexplained_overshoot_max_s': float(structural.max()) if structural.size else 0.0,
        'stage_of_excess': {name: int(np.sum(largest[explained] == i))
                            for i, name in enumerate(STAGES)},
        'typical_s': {name: float(typical[i]) for i, name in enumerate(STAGES)}}


def describe(found: Dict[str, object]) -> str:
    """Return one line: late queries, how many a stall explains and in which stage."""
    if not found['late']:
        return 'no late query'
    where = ', '.join(f'{name} {n}' for name, n in found['stage_of_excess'].items() if n)
    text = (f'{found["late"]} late: {found["explained"]} explained by a stage taking longer '
            f'than typical ({where or "-"})')
    if found['unexplained']:
        text += (f'; {found["unexplained"]} structural (overshoot p50 '
                 f'{found["unexplained_overshoot_p50_s"] * 1e6:.1f} us, max '
                 f'{found["unexplained_overshoot_max_s"] * 1e6:.1f} us)')
    return text
