"""The leave-out section of ``dftc bench loop``: whether leaving work out saves what it should.

The one-process lockstep cycle of a base scene and of variants where a leave-out rule applies
or stops applying (see :func:`leave_out_section`). One pass per variant is at the mercy of
the machine's other load, so the variants run in interleaved rounds and the table gives
medians, the spread, and per row what leaving out should save and whether the medians show
it.
"""

import copy
import math
from pathlib import Path
from typing import Dict, List, Sequence

from dftc_ros.bench.loop import one_process_cycle
from dftc_ros.bench.loop_support import Rclpy, scene_mapping, write_scene
import numpy as np


def _leave_out_variants(base: Dict, names: List[str]):
    """Return (label, scene mapping, subscriptions, what it should save) per variant."""
    from dftc_ros.nodes import qos
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    dense = [(PointCloud2, f'{name}/dense_points', qos.dense_cloud_qos()) for name in names]
    markers = [(MarkerArray, f'{name}/spheres', qos.markers_qos()) for name in names]
    variants = [('as shipped (dense and markers left out: nobody listens)', base, (), 'base'),
                ('+ a dense_points subscriber per object (steering + publication)', base,
                 dense, 'dense'),
                ('+ a spheres (markers) subscriber per object', base, markers, 'markers')]
    if len(names) >= 2:
        static = copy.deepcopy(base)
        static['objects'][1]['kind'] = 'static'
        for key in ('velocity', 'material', 'integrator', 'fixed_below', 'motion'):
            static['objects'][1].pop(key, None)
        variants.append((f'{names[1]} static (its FEM left out)', static, (), 'static'))
        apart = copy.deepcopy(base)
        for index, item in enumerate(apart['objects']):
            for key in ('velocity', 'motion', 'fixed_below'):
                item.pop(key, None)
            item['pose'] = {'position': [10.0 * index, 0.0, 0.0]}
        apart['gravity'] = [0.0, 0.0, 0.0]
        apart['ground'] = None
        variants.append(('objects far apart at rest (broad phase rules every pair out)',
                         apart, (), 'apart'))
        no_pairs = copy.deepcopy(base)
        no_pairs.setdefault('collision', {})['pairs'] = []
        variants.append(('no collision pair (no sphere trees, no query work)', no_pairs, (),
                         'no_pairs'))
    return variants


def _number(value: float) -> str:
    """Return ``value`` with 3 decimals, or '-' when nothing was measured (NaN)."""
    return f'{value:.3f}' if math.isfinite(value) else '-'


def _spread_percent(values: Sequence[float]) -> float:
    """Return (max - min) / median of ``values`` in percent."""
    median = float(np.median(values))
    return 100.0 * (max(values) - min(values)) / median if median > 0 else math.nan


def _leave_out_verdict(kind: str, run: Dict, base: Dict, spreads: Dict) -> str:
    """Say what leaving out should save in variant ``kind`` and whether it does.

    run / base: medians (cycle_ms, world_step_ms, query_ms) and the first sample's facts
    (fem_tets, traversed_share, query_floor_ms). spreads: per measure the larger relative
    spread (0..1) of the two, the margin within which a difference is not called one.
    """
    if kind == 'base':
        return (f'reference; pair traversed in {100 * base["traversed_share"]:.0f} % of the '
                'queries')
    step = run['world_step_ms'] / base['world_step_ms'] - 1.0
    cycle = run['cycle_ms'] / base['cycle_ms'] - 1.0
    measure = {'static': 'world_step_ms', 'apart': 'query_ms'}.get(kind, 'cycle_ms')
    margin = max(spreads.get(measure, 0.0), 0.05)

    def judged(saving: float, expected: float) -> str:
        """Compare a relative change with the expected one (negative: cheaper)."""
        if margin > 0.5:
            return 'cannot tell at this spread'
        if abs(saving - expected) <= margin:
            return 'saves what it should' if expected < -margin else 'as expected'
        return 'does NOT save it' if saving > expected else 'saves more than expected'

    if kind in ('dense', 'markers'):
        rate = 'at dense_rate (30 Hz wall)' if kind == 'dense' else 'with every answer'
        return (f'adds work published {rate}: cycle {100 * cycle:+.0f} % '
                f'({"within" if abs(cycle) <= margin else "beyond"} the spread)')
    if kind == 'static':
        tets = base['fem_tets']
        share = tets[1] / sum(tets) if sum(tets) else 0.0
        return (f'should cut the physics world step by about its share of the FEM tets, '
                f'{100 * share:.0f} %: {100 * step:+.0f} % ({judged(step, -share)})')
    if kind == 'apart':
        query = run['query_ms'] / base['query_ms'] - 1.0 if base['query_ms'] > 0 else 0.0
        if base['traversed_share'] < 0.05:
            expect = 'as shipped the pair is ruled out already: nothing left to save'
            ok = abs(query) <= margin
        else:
            expect = (f'should cut the query to about its floor '
                      f'({base["query_floor_ms"]:.3f} ms)')
            ok = run['query_ms'] <= base['query_floor_ms'] * (1.0 + margin) + 0.02
        return (f'{expect}: query {100 * query:+.0f} %, physics world step '
                f'{100 * step:+.0f} % (at rest: the FEM does the same work); '
                + ('as expected' if ok else 'NOT as expected'))
    if kind == 'no_pairs':
        query_ms = run['query_ms'] if math.isfinite(run['query_ms']) else 0.0  # none ran
        ok = query_ms <= 0.05 * max(base['query_ms'], 1e-9) + 0.01
        verdict = 'saves what it should' if ok else 'does NOT save it'
        return (f'should leave no query work: query {query_ms:.3f} ms, cycle '
                f'{100 * cycle:+.0f} %; {verdict}')
    return ''


def leave_out_section(ros: Rclpy, args, folder: Path) -> List[str]:
    """One-process cycle of the base scene and its variants, interleaved repeats.

    Each of ``--repeats`` rounds runs every variant once, in an order rotated by one each
    round (so a slow spell of the machine falls on different variants); medians over the
    rounds, and the spread (max - min over median) that says how far to trust a difference.
    """
    base = scene_mapping(args.base_scene)
    names = [item['name'] for item in base['objects']]
    variants = _leave_out_variants(base, names)
    paths = [write_scene(folder, mapping, f'leave_out_{index}')
             for index, (_, mapping, _, _) in enumerate(variants)]
    samples: List[List[Dict]] = [[] for _ in variants]
    repeats = max(1, args.repeats)
    # one discarded run: the first nodes of a process pay imports and first-call costs
    one_process_cycle(ros, paths[0], args.steps, args.warmup, args.cache_dir)
    for round_index in range(repeats):
        order = list(range(len(variants)))
        shift = round_index % len(order)
        for index in order[shift:] + order[:shift]:
            samples[index].append(one_process_cycle(
                ros, paths[index], args.steps, args.warmup, args.cache_dir,
                subscribe=variants[index][2]))
    keys = ('cycle_ms', 'physics_step_ms', 'world_step_ms', 'query_ms')
    medians = [{**runs[0], **{key: float(np.median([r[key] for r in runs])) for key in keys}}
               for runs in samples]
    spreads = [{key: _spread_percent([r[key] for r in runs]) / 100.0 for key in keys}
               for runs in samples]
    lines = [f'## leave-out: one-process lockstep cycle of {base["name"]} and variants', '',
             f'Medians of {repeats} interleaved rounds (each variant once per round, order '
             'rotated, after one discarded run); spread = (max - min) / median of the cycle '
             '(each verdict uses the spread of the measure it judges); physics world step = '
             'the FEM / rigid / kinematic step alone.', '',
             '| variant | cycle ms | spread | vs as shipped | physics world step ms | '
             'query ms | what it should save, and whether it does |',
             '|---|---|---|---|---|---|---|']
    for (label, _, _, kind), run, spread in zip(variants, medians, spreads):
        noise = {key: max(value, spreads[0][key]) for key, value in spread.items()
                 if math.isfinite(value) and math.isfinite(spreads[0][key])}
        lines.append(f'| {label} | {run["cycle_ms"]:.3f} | {100 * spread["cycle_ms"]:.0f} % | '
                     f'{run["cycle_ms"] / medians[0]["cycle_ms"]:.2f} | '
                     f'{_number(run["world_step_ms"])} | {_number(run["query_ms"])} | '
                     f'{_leave_out_verdict(kind, run, medians[0], noise)} |')
    return lines + ['']
