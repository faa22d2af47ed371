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
``DIR/error_vs_tests.png``. Columns and plots are explained in ``doc/reports.md``.
"""

import gc
from pathlib import Path
import time
from typing import Dict, List, Sequence

from dftc_ros.core.errors import DftcError
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.world import CollisionWorld
from dftc_ros.reports._recording import (aggregate, ALL_SCENES, CLOCKS, compare, machine_load,
                                         markdown_table, record_run, reference_answer,
                                         resolve_scenes, split_list, write_csv)
import numpy as np

DESCRIPTION = ('Error of the time-critical answer (vs exhaustive and exact dense contact) '
               'against its run time, BFS and DFS: CSV, markdown, plots.')

ORDERS = ('breadth_first', 'depth_first')
CLOCK_TEXT = {'wall': 'wall (perf_counter): deadlines and times are what a caller gets, '
                      'preemption by other processes included',
              'cpu': "cpu (this thread's CPU time): deadlines and times leave out the time "
                     'other processes held the core (what a quiet machine would give)'}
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


# ---------------------------------------------------------------------------------- plots

def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


STYLE = {'breadth_first': {'color': 'tab:blue', 'marker': 'o', 'linestyle': '-', 'label': 'BFS'},
         'depth_first': {'color': 'tab:red', 'marker': 's', 'linestyle': '--', 'label': 'DFS'}}


def _series(rows, scene, order, x, y):
    chosen = [r for r in rows if r['scene'] == scene and r['order'] == order]
    return np.array([r[x] for r in chosen]), np.array([r[y] for r in chosen])


def plot_error_vs_time(path: Path, binned_rows, scenes: Sequence[str]) -> None:
    """Plot per scene: force, coarse / dense contact and depth errors vs the actual query time.

    binned_rows: :func:`binned` rows (every measured query, binned by its own elapsed time).
    One row of panels per scene, BFS and DFS as two curves; the force error on a
    symmetric-log axis.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(scenes), 4, figsize=(17, 3.3 * len(scenes)), squeeze=False)
    titles = ('forces vs exhaustive answer', 'coarse contact vertices vs dense truth',
              'dense contact vertices vs dense truth', 'deepest overlap vs dense penetration')
    for i, scene in enumerate(scenes):
        ax_force, ax_coarse, ax_dense, ax_depth = axes[i]
        for order in ORDERS:
            style = STYLE[order]
            x, force = _series(binned_rows, scene, order, 'elapsed_median_s', 'force_error_rel')
            x = x * 1e6
            ax_force.plot(x, force, **style)
            for ax, prefix in ((ax_coarse, 'contact'), (ax_dense, 'dense')):
                _, recall = _series(binned_rows, scene, order, 'elapsed_median_s',
                                    f'{prefix}_recall')
                _, precision = _series(binned_rows, scene, order, 'elapsed_median_s',
                                       f'{prefix}_precision')
                ax.plot(x, recall, **dict(style, label=f'{style["label"]} recall'))
                ax.plot(x, precision, **dict(style, linestyle=':', marker='x',
                                             label=f'{style["label"]} precision'))
                ax.set_ylim(-0.03, 1.03)
            _, depth = _series(binned_rows, scene, order, 'elapsed_median_s',
                               'max_penetration_error')
            ax_depth.plot(x, depth * 1e3, **style)
        ax_force.set_yscale('symlog', linthresh=0.01)
        ax_force.set_ylim(bottom=0.0)
        ax_force.set_ylabel(f'{scene}\nforce error (rel. L2)')
        ax_coarse.set_ylabel('recall / precision')
        ax_dense.set_ylabel('recall / precision')
        ax_depth.set_ylabel('|max depth error| (mm)')
        for ax in axes[i]:
            if ax.has_data():  # a log axis of no data cannot scale
                ax.set_xscale('log')
            ax.grid(True, which='both', alpha=0.3)
        if i == 0:
            for ax, title in zip(axes[i], titles):
                ax.set_title(title, fontsize=10)
            ax_force.legend(fontsize=8)
            ax_coarse.legend(fontsize=7)
        if i == len(scenes) - 1:
            for ax in axes[i]:
                ax.set_xlabel('actual query time (us, bin median)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_overshoot(path: Path, rows, scenes: Sequence[str]) -> None:
    """Per scene: elapsed p50 / p99 against the deadline (with y = x), and overshoot p99."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(scenes), 2, figsize=(10, 3.2 * len(scenes)), squeeze=False)
    for i, scene in enumerate(scenes):
        ax_time, ax_over = axes[i]
        for order in ORDERS:
            style = STYLE[order]
            deadline, p50 = _series(rows, scene, order, 'deadline_s', 'elapsed_p50_s')
            _, p99 = _series(rows, scene, order, 'deadline_s', 'elapsed_p99_s')
            _, over = _series(rows, scene, order, 'deadline_s', 'overshoot_p99_s')
            ax_time.plot(deadline, p50, **dict(style, label=f'{style["label"]} p50'))
            ax_time.plot(deadline, p99, **dict(style, linestyle=':', marker='x',
                                               label=f'{style["label"]} p99'))
            ax_over.plot(deadline, over, **style)
        low = min(r['deadline_s'] for r in rows if r['scene'] == scene)
        ax_time.plot([low, 1.0], [low, 1.0], color='0.5', linewidth=0.8, label='deadline')
        ax_time.set_xscale('log')
        ax_time.set_yscale('log')
        ax_time.set_ylabel(f'{scene}\nwhole query time (s)')
        ax_over.set_xscale('log')
        ax_over.set_yscale('symlog', linthresh=1e-6)
        ax_over.set_ylim(bottom=0.0)
        ax_over.set_ylabel('overshoot p99 (s)')
        for ax in axes[i]:
            ax.grid(True, which='both', alpha=0.3)
        if i == 0:
            ax_time.legend(fontsize=7)
            ax_over.legend(fontsize=8)
        if i == len(scenes) - 1:
            ax_time.set_xlabel('deadline (s)')
            ax_over.set_xlabel('deadline (s)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_error_vs_tests(path: Path, rows, scenes: Sequence[str]) -> None:
    """Plot per scene: force error and contact recall / precision vs the sphere-test budget."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(scenes), 2, figsize=(11, 3.0 * len(scenes)), squeeze=False)
    for i, scene in enumerate(scenes):
        ax_force, ax_contact = axes[i]
        for order in ORDERS:
            style = STYLE[order]
            budget, force = _series(rows, scene, order, 'test_budget', 'force_error_rel')
            budget = np.maximum(budget, 1)
            ax_force.plot(budget, force, **style)
            for column, line, marker, what in (
                    ('dense_recall', '-', style['marker'], 'dense recall'),
                    ('dense_precision', ':', 'x', 'dense precision'),
                    ('contact_recall', '-.', '+', 'coarse recall')):
                _, values = _series(rows, scene, order, 'test_budget', column)
                ax_contact.plot(budget, values, **dict(style, linestyle=line, marker=marker,
                                                       label=f'{style["label"]} {what}'))
        ax_force.set_ylabel(f'{scene}\nforce error (rel. L2)')
        ax_contact.set_ylabel('contact vertices')
        ax_contact.set_ylim(-0.03, 1.03)
        for ax in axes[i]:
            ax.set_xscale('log')
            ax.grid(True, which='both', alpha=0.3)
        if i == 0:
            ax_force.legend(fontsize=8)
            ax_contact.legend(fontsize=7)
        if i == len(scenes) - 1:
            ax_force.set_xlabel('sphere-test budget')
            ax_contact.set_xlabel('sphere-test budget')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ------------------------------------------------------------------------------- markdown

def _us(seconds: float) -> str:
    return f'{seconds * 1e6:.0f} us' if seconds >= 1e-4 else f'{seconds * 1e6:.1f} us'


def _scene_findings(facts: Dict, rows: List[Dict], test_rows: List[Dict],
                    clock: str = 'wall') -> List[str]:
    """Sentences with numbers on one scene's rows."""
    bfs = [r for r in rows if r['order'] == 'breadth_first']
    dfs = [r for r in rows if r['order'] == 'depth_first']
    lines = []
    low = bfs[0]
    if low['sphere_tests'] == 0.0:
        what = ('the traversal gets no time (no sphere test): the response uses the root '
                'pair left in PAIRLIST, assumed colliding')
    else:
        what = (f'{low["sphere_tests"]:.1f} sphere tests on average, mean deepest overlapping '
                f'level {low["level_reached"]:.2f}')
    lines.append(
        f'- Query floor: at the smallest deadline ({low["deadline_s"]:.3g} s) the whole query '
        f'still takes p50 {_us(low["elapsed_p50_s"])} (sphere update '
        f'{_us(low["update_p50_s"])}, broad phase {_us(low["broadphase_p50_s"])}, traversal '
        f'call {_us(low["traversal_p50_s"])}, response {_us(low["response_p50_s"])}: the '
        f'deadline covers all of it), so {what}. That answer has force error '
        f'{low["force_error_rel"]:.3g}, coarse recall {low["contact_recall"]:.3f} / precision '
        f'{low["contact_precision"]:.3f}, dense recall {low["dense_recall"]:.3f} / precision '
        f'{low["dense_precision"]:.3f} and depth error '
        f'{low["max_penetration_error"] * 1e3:.2f} mm.')
    complete = []
    for row in reversed(bfs):   # the deadlines from which on no BFS query was cut
        if row['interrupted_fraction'] > 0.0:
            break
        complete.insert(0, row)
    if complete:
        first = complete[0]
        share = ', '.join(f'{100.0 * v:.0f} %' for v in facts['leaf_surface_share'])
        lines.append(
            f'- Complete answer: from a deadline of {first["deadline_s"]:.3g} s on, BFS was '
            f'never interrupted (p50 {_us(first["elapsed_p50_s"])}, '
            f'{first["sphere_tests"]:.0f} tests on average) and its force error is '
            f'{first["force_error_rel"]:.3g} (the exhaustive answer itself). Against the dense '
            f'truth this complete sphere answer has coarse recall '
            f'{first["contact_recall"]:.3f} / precision {first["contact_precision"]:.3f}, dense '
            f'recall {first["dense_recall"]:.3f} / precision {first["dense_precision"]:.3f} and '
            f'depth error {first["max_penetration_error"] * 1e3:.2f} mm (bias '
            f'{first["max_penetration_bias"] * 1e3:+.2f} mm): the sphere model\'s own error, '
            'which no deadline removes. Of the associated coarse vertices V_i of the leaf '
            f'spheres, {share} (per object) are surface vertices; only those steer dense '
            'vertices, so forces on interior V_i count as misses in the coarse recall.')
    else:
        lines.append('- No deadline let BFS finish every query: the complete answer was never '
                     'reached.')
    partial = [(b, d) for b, d in zip(bfs, dfs)
               if (b['interrupted_fraction'] > 0.0 or d['interrupted_fraction'] > 0.0)
               and b['sphere_tests'] >= 1.0 and d['sphere_tests'] >= 1.0]
    if partial:
        better = sum(1 for b, d in partial if b['force_error_rel'] < d['force_error_rel'])
        recall_better = sum(1 for b, d in partial if b['dense_recall'] >= d['dense_recall'])
        b, d = max(partial, key=lambda pair: abs(pair[0]['force_error_rel']
                                                 - pair[1]['force_error_rel']))
        lines.append(
            f'- Interrupted after some tests ({len(partial)} deadlines): BFS had the lower force '
            f'error at {better} and at least the dense recall of DFS at {recall_better}. The '
            f'widest gap is at {b["deadline_s"]:.3g} s: BFS force error '
            f'{b["force_error_rel"]:.3g}, dense recall {b["dense_recall"]:.3f} '
            f'({b["sphere_tests"]:.0f} tests, level {b["level_reached"]:.2f}) against DFS '
            f'{d["force_error_rel"]:.3g}, dense recall {d["dense_recall"]:.3f} '
            f'({d["sphere_tests"]:.0f} tests, level {d["level_reached"]:.2f}).')
    else:
        lines.append('- No wall-clock deadline interrupted the traversal after it had started '
                     'testing: between the query floor and the complete answer there is no '
                     'deadline in the grid; the deterministic budgets below show that regime.')
    timed = [r for r in bfs + dfs if r['deadline_s'] >= 1e-4 - 1e-12]
    if timed:
        worst = max(timed, key=lambda r: r['overshoot_p99_s'])
        text = (f'- Overshoot of the whole query for deadlines >= 100 us: p99 at most '
                f'{_us(worst["overshoot_p99_s"])} (at {worst["deadline_s"]:.3g} s, '
                f'{worst["order"]})')
        reachable = [r for r in timed if r['deadline_s'] >= 2.0 * low['elapsed_p50_s']]
        if reachable:
            worst_ok = max(reachable, key=lambda r: r['overshoot_p99_s'])
            missed = max(r['missed_fraction'] for r in reachable)
            p50 = max(r['overshoot_p50_s'] for r in reachable)
            text += (f'; for deadlines of at least twice the floor, p99 at most '
                     f'{_us(worst_ok["overshoot_p99_s"])}, p50 at most {_us(p50)}, and at most '
                     f'{100.0 * missed:.1f} % of the queries missed their deadline')
            if clock == 'wall':
                text += ' (on a loaded machine the wall-clock p99 is that of preemption)'
        lines.append(text + '.')
    starved = [r for r in bfs + dfs
               if r['deadline_s'] >= 2.0 * low['elapsed_p50_s'] and r['no_test_fraction'] > 0]
    if starved:
        worst = max(starved, key=lambda r: r['no_test_fraction'])
        lines.append(
            f'- Starved queries: at {len(starved)} (deadline, order) rows of at least twice the '
            f'floor some queries tested nothing (at most {100.0 * worst["no_test_fraction"]:.1f} '
            f'%, at {worst["deadline_s"]:.3g} s, {worst["order"]}): the query reserves time for '
            'the response in proportion to the rows it will hold (the p90 of the last 32 '
            'responses, capped, so one preempted response does not raise it); when many '
            'recent responses were slow (a loaded machine) it exceeds the time left, for a '
            'few queries.')
    tbfs = [r for r in test_rows if r['order'] == 'breadth_first']
    tdfs = [r for r in test_rows if r['order'] == 'depth_first']
    largest = facts['exhaustive_tests_max']
    chosen = [(b, d) for b, d in zip(tbfs, tdfs) if 0 < b['test_budget'] <= 0.2 * largest]
    if chosen:
        b, d = chosen[-1]
        better = sum(1 for x, y in zip(tbfs, tdfs)
                     if x['interrupted_fraction'] > 0.0 and x['force_error_rel']
                     < y['force_error_rel'])
        interrupted = sum(1 for x in tbfs if x['interrupted_fraction'] > 0.0)
        lines.append(
            f'- Deterministic budgets: BFS had the lower force error at {better} of the '
            f'{interrupted} interrupting budgets. With {b["test_budget"]} sphere tests (the '
            f'largest complete traversal needs {largest}): BFS force error '
            f'{b["force_error_rel"]:.3g}, dense recall {b["dense_recall"]:.3f}, level '
            f'{b["level_reached"]:.2f}; DFS {d["force_error_rel"]:.3g}, dense recall '
            f'{d["dense_recall"]:.3f}, level {d["level_reached"]:.2f}.')
    return [f'### {facts["scene"]}', ''] + lines + ['']


def write_markdown(path: Path, results: List[Dict], skipped: List[str], settings: Dict,
                   load_before: str, load_after: str, command: str) -> None:
    """Write DIR/error_vs_time.md: setup, scene facts, tables and findings."""
    lines = ['# Error against run time (time-critical collision answer)', '',
             f'Command: `{command}`', '',
             f'Machine: {load_before} before, {load_after} after (two cores shared with other '
             'work: the wall-clock rows depend on the load; the test-budget rows do not).', '',
             f'Clock: {CLOCK_TEXT[settings["clock"]]}.', '',
             'Every scene was run closed loop with the exhaustive (complete) answer and its '
             'contact states recorded; the states kept (shallow to deep, evenly spaced ranks of '
             'the dense penetration) were then replayed under every deadline. Replaying '
             'recorded states, rather than re-simulating each deadline, isolates the collision '
             'error from diverging dynamics: every deadline answers exactly the same states. '
             'Each deadline had one settling pass over the states (discarded: the traversal '
             'learns its test rate and the query its response reserve) and '
             f'{settings["repeats"]} measured passes, with the Python garbage collector '
             'paused (its pauses over the recorded data belong to the report, not the query). '
             'Errors are against the exhaustive answer '
             'of the same state (forces) and against the exact contact of the dense meshes '
             '(recall / precision of the coarse vertices in contact, deepest penetration). '
             'The deadline covers the whole query (sphere update, broad phase, traversal, '
             'response); elapsed and overshoot are of the whole query (CollisionAnswer.total_s).',
             '']
    if skipped:
        lines += ['Skipped:', ''] + [f'- {s}' for s in skipped] + ['']
    lines += ['## Scenes', '']
    header = ['scene', 'cycles', 'contact cycles', 'states', 'dense depth mm',
              'complete tests (max)', 'complete query p50 us', 'spheres per level',
              'tree update']
    table = []
    for result in results:
        f = result['facts']
        table.append([f['scene'], f['cycles'],
                      f'{f["contact_cycles"]} ({f["first_contact"]}..{f["last_contact"]})',
                      f['states'],
                      f'{f["dense_depth_min"] * 1e3:.2f}..{f["dense_depth_max"] * 1e3:.2f}',
                      f['exhaustive_tests_max'], f'{f["exhaustive_s_p50"] * 1e6:.0f}',
                      ' / '.join('-'.join(str(n) for n in lv) for lv in f['levels']),
                      f['tree_update']])
    lines += markdown_table(header, table) + ['']
    lines += ['## Findings', '']
    for result in results:
        lines += _scene_findings(result['facts'], result['rows'], result['test_rows'],
                                 settings['clock'])
    lines += ['## Wall-clock deadlines', '',
              'BFS = breadth-first (the paper), DFS = depth-first with the same interrupt. '
              'elapsed / overshoot in microseconds; force = force_error_rel; recall / prec. = '
              'contact_recall / contact_precision (coarse vertices); dense rec. / prec. = '
              'dense_recall / dense_precision; depth = max_penetration_error in mm; interr. = '
              'interrupted_fraction. Deadlines marked * are the refined ones, placed between '
              'the query floor and the complete answer time of the scene.', '']
    header = ['deadline s', 'BFS p50 us', 'BFS p99 over us', 'BFS tests', 'BFS level',
              'BFS interr.', 'BFS force', 'BFS recall', 'BFS prec.', 'BFS dense rec.',
              'BFS dense prec.', 'BFS depth mm', 'DFS tests', 'DFS interr.', 'DFS force',
              'DFS recall', 'DFS dense rec.', 'DFS depth mm']
    for result in results:
        rows = result['rows']
        bfs = [r for r in rows if r['order'] == 'breadth_first']
        dfs = [r for r in rows if r['order'] == 'depth_first']
        table = [[f'{b["deadline_s"]:.3g}' + ('*' if b['grid'] == 'refined' else ''),
                  b['elapsed_p50_s'] * 1e6, b['overshoot_p99_s'] * 1e6,
                  b['sphere_tests'], b['level_reached'], b['interrupted_fraction'],
                  b['force_error_rel'], b['contact_recall'], b['contact_precision'],
                  b['dense_recall'], b['dense_precision'], b['max_penetration_error'] * 1e3,
                  d['sphere_tests'], d['interrupted_fraction'], d['force_error_rel'],
                  d['contact_recall'], d['dense_recall'], d['max_penetration_error'] * 1e3]
                 for b, d in zip(bfs, dfs)]
        lines += [f'### {result["facts"]["scene"]}', ''] + markdown_table(header, table) + ['']
    lines += ['## Deterministic budgets (sphere tests)', '',
              'The same states under budgets counted in sphere tests: the answers, errors, '
              'list sizes and levels are identical on every run and machine (only elapsed '
              'times vary).', '']
    header = ['tests budget', 'BFS level', 'BFS interr.', 'BFS pairlist', 'BFS force',
              'BFS recall', 'BFS dense rec.', 'BFS dense prec.', 'DFS level', 'DFS interr.',
              'DFS force', 'DFS recall', 'DFS dense rec.', 'DFS dense prec.']
    for result in results:
        rows = result['test_rows']
        bfs = [r for r in rows if r['order'] == 'breadth_first']
        dfs = [r for r in rows if r['order'] == 'depth_first']
        table = [[b['test_budget'], b['level_reached'], b['interrupted_fraction'],
                  b['pairlist'], b['force_error_rel'], b['contact_recall'], b['dense_recall'],
                  b['dense_precision'], d['level_reached'], d['interrupted_fraction'],
                  d['force_error_rel'], d['contact_recall'], d['dense_recall'],
                  d['dense_precision']] for b, d in zip(bfs, dfs)]
        lines += [f'### {result["facts"]["scene"]}', ''] + markdown_table(header, table) + ['']
    lines += ['## Plots', '',
              '- `error_vs_time.png`: one row per scene; force error against the exhaustive '
              'answer, recall and precision of the coarse and of the dense contact vertices '
              'against the dense truth, and the depth error, each against the *actual* query '
              'time: every measured query of every deadline is binned by its own elapsed time '
              '(16 log-spaced bins, bins with at least 4 queries; `error_vs_time_binned.csv`); '
              'BFS solid, DFS dashed. Deep states take longer than shallow ones, so the bins '
              'do not hold the states in equal shares.',
              '- `overshoot.png`: whole-query p50 / p99 time against the deadline (the grey '
              'line is elapsed = deadline: points above it missed the deadline) and the p99 '
              'overshoot (symmetric-log axis, linear below 1 us).',
              '- `error_vs_tests.png`: force error, and dense recall / precision and coarse '
              'recall, against the sphere-test budget (deterministic).', '']
    path.write_text('\n'.join(lines))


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
