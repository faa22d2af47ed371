"""``dftc report error-vs-time``: how wrong the time-critical answer is, against how long it took.

For every scene (default: ``default``, ``bunny_bunny``, ``dragon_dragon``, ``bunny_dragon``;
the bunny/dragon scenes are skipped, and said so, when the shared models are absent):

1. run the scene closed loop with the exhaustive answer and record its contact states, then
   keep ``--states`` of them from shallow to deep (:func:`dftc_ros.reports._recording.record_run`);
2. compute, once per state, the exhaustive (complete) answer and the exact contact of the
   dense meshes (:mod:`dftc_ros.core.collision.exact_contact`);
3. replay every state under every deadline (log spaced, 1e-6 .. 1 s, plus ``--refine``
   deadlines between the query's floor and its complete time, where the clock cuts the
   traversal), with the breadth-first traversal (the paper's) and the depth-first one (the
   counter-example), a settling pass then ``--repeats`` measured passes, and score each
   answer: force error against the exhaustive answer, contact recall / precision of the
   coarse and dense vertices and penetration error against the dense truth, the whole
   query's elapsed time and overshoot (``--clock wall``, the default, or ``cpu``: this
   thread's CPU time, without preemption by other processes);
4. the same with deterministic budgets counted in sphere tests (machine-independent: the
   answers and errors are identical on every run and machine; only the elapsed times vary).

Replaying recorded states, rather than re-simulating each deadline, isolates the collision
error from diverging dynamics: every deadline answers exactly the same states.

Writes ``DIR/error_vs_time.csv``, ``DIR/error_vs_time_binned.csv`` (every measured query
binned by its own elapsed time: the data of the error-vs-time plot), ``DIR/error_vs_tests.csv``,
``DIR/states.csv``,
``DIR/error_vs_time.md`` and the plots ``DIR/error_vs_time.png``, ``DIR/overshoot.png``,
``DIR/error_vs_tests.png``. Columns and plots are explained in ``doc/reports.md``. The plots
are drawn by :mod:`dftc_ros.reports._error_vs_time_plots`, the markdown written by
:mod:`dftc_ros.reports._error_vs_time_markdown`.
"""

import gc
from pathlib import Path
import time
from typing import Dict, List, Sequence

from dftc_ros.core.errors import DftcError
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.world import CollisionWorld
from dftc_ros.reports._error_vs_time_markdown import write_markdown
from dftc_ros.reports._error_vs_time_plots import (plot_error_vs_tests, plot_error_vs_time,
                                                   plot_overshoot)
from dftc_ros.reports._recording import (aggregate, ALL_SCENES, CLOCKS, compare, machine_load,
                                         record_run, reference_answer, resolve_scenes,
                                         split_list, write_csv)
import numpy as np

DESCRIPTION = ('Error of the time-critical answer (vs exhaustive and exact dense contact) '
               'against its run time, BFS and DFS: CSV, markdown, plots.')

ORDERS = ('breadth_first', 'depth_first')
METRICS = ['elapsed_p50_s', 'elapsed_p99_s', 'overshoot_p50_s', 'overshoot_p99_s',
           'missed_fraction', 'sphere_tests', 'pairlist',
           'collisionlist', 'level_reached', 'interrupted_fraction', 'no_test_fraction',
           'force_error_rel',
           'force_error_rel_median', 'net_force_error_rel', 'contact_recall',
           'contact_precision', 'dense_recall', 'dense_precision', 'max_penetration_error',
           'max_penetration_bias', 'update_p50_s', 'broadphase_p50_s', 'traversal_p50_s',
           'response_p50_s']
COLUMNS = ['scene', 'order', 'deadline_s', 'grid', 'clock', 'states', 'queries'] + METRICS
TEST_COLUMNS = ['scene', 'order', 'test_budget', 'clock', 'states', 'queries'] + METRICS
BINNED_COLUMNS = ['scene', 'order', 'clock', 'elapsed_low_s', 'elapsed_high_s',
                  'elapsed_median_s', 'queries', 'sphere_tests', 'interrupted_fraction',
                  'force_error_rel', 'net_force_error_rel', 'contact_recall',
                  'contact_precision', 'dense_recall', 'dense_precision',
                  'max_penetration_error']
STATE_COLUMNS = ['scene', 'step', 'time_s', 'dense_depth_m', 'sphere_depth_m',
                 'triangle_pairs', 'truth_vertices', 'exhaustive_tests',
                 'exhaustive_force_n', 'exhaustive_elapsed_s']


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--scenes', default=','.join(ALL_SCENES),
                        help='comma-separated shipped scene names or YAML paths')
    parser.add_argument('--meshes', default=None,
                        help='folder of the shared models (sets DFTC_MESH_DIR; default: the '
                             "scenes' own ${DFTC_MESH_DIR:-../../shared/meshes})")
    parser.add_argument('--states', type=int, default=None,
                        help='contact states kept per scene, shallow to deep (default 40, '
                             'quick 8)')
    parser.add_argument('--deadlines', default=None,
                        help='comma-separated deadlines in seconds (default 19 log-spaced '
                             'from 1e-6 to 1, quick 7)')
    parser.add_argument('--refine', type=int, default=None,
                        help='extra deadlines per scene between the query floor and the '
                             'complete answer time, where the wall clock cuts the traversal '
                             '(default 6, quick 3; 0: none)')
    parser.add_argument('--test-budgets', default=None,
                        help='comma-separated sphere-test budgets (default 13 log-spaced from '
                             '1 to the largest complete traversal of the scene, quick 7)')
    parser.add_argument('--repeats', type=int, default=None,
                        help='measured passes over the states per deadline, after one '
                             'settling pass (default 4, quick 2)')
    parser.add_argument('--cycles', type=int, default=None,
                        help="cycles to record at most (default: the scene's duration; "
                             'quick 300)')
    parser.add_argument('--clock', default='wall', choices=sorted(CLOCKS),
                        help="what the deadlines and timings measure: 'wall' (perf_counter, "
                             "what a caller gets) or 'cpu' (this thread's CPU time: the "
                             'query without preemption by other processes)')
    parser.add_argument('--cache', default=None,
                        help='prepared-object cache folder (default: the user cache)')
    parser.add_argument('--quick', action='store_true',
                        help='fewer states, deadlines and passes: a smoke run')


def _settings(args) -> Dict:
    quick = bool(args.quick)
    states = args.states if args.states is not None else (8 if quick else 40)
    repeats = args.repeats if args.repeats is not None else (2 if quick else 4)
    if states < 1 or repeats < 1:
        raise DftcError(f'need --states >= 1 and --repeats >= 1, got {states} and {repeats}')
    if args.deadlines:
        deadlines = sorted(split_list(args.deadlines, float, 'deadline'))
    else:
        deadlines = list(np.logspace(-6.0, 0.0, 7 if quick else 19))
    if any(not (np.isfinite(d) and d > 0.0) for d in deadlines):
        raise DftcError(f'deadlines must be positive seconds, got {deadlines}')
    budgets = (sorted(split_list(args.test_budgets, int, 'test budget'))
               if args.test_budgets else None)
    if budgets is not None and min(budgets) < 0:
        raise DftcError(f'test budgets must be >= 0, got {budgets}')
    cycles = args.cycles if args.cycles is not None else (300 if quick else None)
    refine = args.refine if args.refine is not None else (3 if quick else 6)
    if refine < 0:
        raise DftcError(f'--refine must be >= 0, got {refine}')
    return {'states': states, 'repeats': repeats, 'deadlines': deadlines,
            'budgets': budgets, 'budget_count': 7 if quick else 13, 'cycles': cycles,
            'refine': refine, 'clock': args.clock}


def default_test_budgets(largest: int, count: int) -> List[int]:
    """Log-spaced sphere-test budgets from 1 to ``largest`` (included), unique integers."""
    largest = max(int(largest), 1)
    values = np.unique(np.round(np.logspace(0.0, np.log10(largest), count)).astype(int))
    return sorted(set(values.tolist()) | {largest})


def leaf_surface_share(prepared) -> float:
    """Share of the leaf spheres' associated coarse vertices V_i that are surface vertices.

    Only surface vertices steer dense vertices (rigid links), so a force on an interior V_i
    moves the contact region only through the FEM.
    """
    tree = prepared.tree
    surface = np.zeros(prepared.coarse.vertices.shape[0], dtype=bool)
    surface[np.asarray(prepared.coarse.surface_vertices).reshape(-1)] = True
    leaves = np.flatnonzero(tree.child_count == 0)
    chosen = np.concatenate([tree.assoc_vertices[tree.assoc_start[s]:tree.assoc_start[s + 1]]
                             for s in leaves])
    return float(surface[chosen].mean()) if chosen.size else 0.0


def refined_deadlines(floor_s: float, complete_s: float, count: int,
                      grid: Sequence[float]) -> List[float]:
    """``count`` deadlines between the query's floor and its complete time (log spaced).

    Between the two the wall clock interrupts the traversal after it has started; the log
    grid often has no point there. Deadlines already in ``grid`` (within 1 %) are left out.
    """
    if count < 1 or not complete_s > floor_s > 0.0:
        return []
    values = np.geomspace(0.95 * floor_s, 1.3 * complete_s, count)
    return [float(v) for v in values
            if all(abs(v - g) > 0.01 * g for g in grid)]


def binned(outcomes, bins: int = 16, minimum: int = 4) -> List[Dict]:
    """Aggregate queries by their own elapsed time: log-spaced bins from min to max.

    Returns one row per bin holding at least ``minimum`` queries: elapsed_low_s /
    elapsed_high_s (bin edges), elapsed_median_s and the :func:`aggregate` columns. A short
    run gets fewer bins (at most one per ``minimum`` queries), so its queries are not spread
    too thin for any bin to count.
    """
    elapsed = np.array([o.elapsed_s for o in outcomes])
    if elapsed.size == 0:
        return []
    bins = max(1, min(bins, elapsed.size // minimum))
    low, high = float(elapsed.min()), float(elapsed.max())
    if not high > low > 0.0:
        edges = np.array([low, high])
    else:
        edges = np.geomspace(low, high, bins + 1)
    which = np.clip(np.searchsorted(edges, elapsed, side='right') - 1, 0, len(edges) - 2)
    rows = []
    for b in range(len(edges) - 1):
        members = np.flatnonzero(which == b)
        if members.size < minimum:
            continue
        chosen = [outcomes[i] for i in members]
        rows.append({'elapsed_low_s': float(edges[b]), 'elapsed_high_s': float(edges[b + 1]),
                     'elapsed_median_s': float(np.median(elapsed[members])),
                     **aggregate(chosen)})
    return rows


def _replay(world: CollisionWorld, states, references, budget, passes: int, warm: int):
    """Answer every state ``warm + passes`` times; score the last ``passes`` passes.

    Python's cyclic garbage collector is paused meanwhile (and run before), so that its
    pauses over the report's own recorded data do not land inside timed queries.
    """
    outcomes = []
    gc.collect()
    gc.disable()
    try:
        for index in range(warm + passes):
            for state, reference in zip(states, references):
                answer = world.answer(state.positions, state.velocities, budget)
                if index >= warm:
                    outcomes.append(compare(answer, reference, state))
    finally:
        gc.enable()
    return outcomes


def study_scene(scene, settings: Dict, cache, progress=print) -> Dict:
    """Record one scene and replay its states under every budget; return the rows and facts."""
    recording = record_run(scene, cache=cache, max_cycles=settings['cycles'],
                           states=settings['states'], progress=progress)
    simulation = recording.simulation
    states = recording.states
    clock = CLOCKS[settings['clock']]
    worlds = {order: CollisionWorld(scene, simulation.prepared, simulation.plan, order=order,
                                    clock=clock)
              for order in ORDERS}
    for world in worlds.values():
        world.warm_up()
    reference_world = worlds['breadth_first']
    references, exhaustive_s = [], []
    for state in states:
        references.append(reference_answer(reference_world, state))
    for state in states:  # timed on a second pass, after the first settled the estimates
        exhaustive_s.append(reference_world.answer(state.positions, state.velocities,
                                                   reference_world.budget(mode='exhaustive'))
                            .total_s)
    state_rows = [{'scene': scene.name, 'step': s.step, 'time_s': s.time,
                   'dense_depth_m': s.truth.dense_depth, 'sphere_depth_m': s.sphere_depth,
                   'triangle_pairs': s.truth.triangle_pairs,
                   'truth_vertices': int(sum(int(t.sum()) for t in s.truth.touching)),
                   'exhaustive_tests': r.tests,
                   'exhaustive_force_n': float(np.linalg.norm(r.forces)),
                   'exhaustive_elapsed_s': e}
                  for s, r, e in zip(states, references, exhaustive_s)]
    common = {'scene': scene.name, 'clock': settings['clock'], 'states': len(states)}
    rows = []
    started = time.perf_counter()

    every = {order: [] for order in ORDERS}   # all measured queries, for the binned curves

    def measure(deadlines, grid):
        for deadline in deadlines:
            for order in ORDERS:
                world = worlds[order]
                outcomes = _replay(world, states, references,
                                   world.budget(deadline=deadline, mode='wall'),
                                   settings['repeats'], 1)
                every[order].extend(outcomes)
                rows.append({**common, 'order': order, 'deadline_s': float(deadline),
                             'grid': grid, **aggregate(outcomes)})

    measure(settings['deadlines'], 'log')
    floor = min(r['elapsed_p50_s'] for r in rows)
    extra = refined_deadlines(floor, float(np.median(exhaustive_s)), settings['refine'],
                              settings['deadlines'])
    measure(extra, 'refined')
    rows.sort(key=lambda r: (r['deadline_s'], ORDERS.index(r['order'])))
    wall_s = time.perf_counter() - started
    largest = max(r.tests for r in references)
    budgets = settings['budgets'] or default_test_budgets(largest, settings['budget_count'])
    test_rows = []
    for budget_tests in budgets:
        for order in ORDERS:
            world = worlds[order]
            outcomes = _replay(world, states, references,
                               world.budget(test_budget=budget_tests, mode='tests'), 1, 0)
            test_rows.append({**common, 'order': order, 'test_budget': int(budget_tests),
                              **aggregate(outcomes)})
    progress(f'{scene.name}: {len(settings["deadlines"])} deadlines x {len(ORDERS)} orders x '
             f'{settings["repeats"]} passes x {len(states)} states in {wall_s:.1f} s; '
             f'{len(budgets)} test budgets')
    trees = [simulation.prepared[o].tree for o in simulation.collision.tree_objects]
    surface_share = [leaf_surface_share(simulation.prepared[o])
                     for o in simulation.collision.tree_objects]
    facts = {'scene': scene.name, 'description': scene.description,
             'cycles': recording.cycles, 'contact_cycles': recording.contact_cycles,
             'first_contact': recording.first_contact, 'last_contact': recording.last_contact,
             'states': len(states),
             'dense_depth_min': min(s.truth.dense_depth for s in states),
             'dense_depth_max': max(s.truth.dense_depth for s in states),
             'exhaustive_tests_max': largest,
             'exhaustive_s_p50': float(np.median(exhaustive_s)),
             'exhaustive_s_max': float(np.max(exhaustive_s)),
             'spheres': [int(t.sphere_count) for t in trees],
             'levels': [np.diff(t.level_offsets).tolist() for t in trees],
             'tree_update': simulation.collision.tree_update,
             'leaf_surface_share': surface_share,
             'record_s': recording.seconds}
    binned_rows = [{**common, 'order': order, **row}
                   for order in ORDERS for row in binned(every[order])]
    return {'rows': rows, 'test_rows': test_rows, 'state_rows': state_rows, 'facts': facts,
            'binned_rows': binned_rows}


# ------------------------------------------------------------------------------------ run

def run(args) -> int:
    settings = _settings(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = split_list(args.scenes, str, 'scene')
    scenes, skipped = resolve_scenes(names, args.meshes)
    for line in skipped:
        print(f'skipped {line}')
    if not scenes:
        raise DftcError('no scene left to study: ' + '; '.join(skipped))
    cache = PreparedCache(args.cache) if args.cache else PreparedCache()
    load_before = machine_load()
    print(f'error-vs-time: {len(scenes)} scenes, {len(settings["deadlines"])} deadlines, '
          f'{load_before}')
    started = time.perf_counter()
    results = [study_scene(scene, settings, cache) for scene in scenes]
    load_after = machine_load()
    rows = [r for result in results for r in result['rows']]
    test_rows = [r for result in results for r in result['test_rows']]
    state_rows = [r for result in results for r in result['state_rows']]
    write_csv(out / 'error_vs_time.csv', COLUMNS, rows)
    write_csv(out / 'error_vs_tests.csv', TEST_COLUMNS, test_rows)
    write_csv(out / 'states.csv', STATE_COLUMNS, state_rows)
    binned_rows = [r for result in results for r in result['binned_rows']]
    write_csv(out / 'error_vs_time_binned.csv', BINNED_COLUMNS, binned_rows)
    scene_names = [result['facts']['scene'] for result in results]
    plot_error_vs_time(out / 'error_vs_time.png', binned_rows, scene_names)
    plot_overshoot(out / 'overshoot.png', rows, scene_names)
    plot_error_vs_tests(out / 'error_vs_tests.png', test_rows, scene_names)
    command = ('dftc report error-vs-time --out DIR' + (' --quick' if args.quick else '')
               + (f' --clock {args.clock}' if args.clock != 'wall' else ''))
    write_markdown(out / 'error_vs_time.md', results, skipped, settings, load_before,
                   load_after, command)
    print(f'wrote {out}/error_vs_time.csv, error_vs_time_binned.csv, error_vs_tests.csv, '
          f'states.csv, error_vs_time.md and 3 plots in {time.perf_counter() - started:.1f} s')
    return 0
