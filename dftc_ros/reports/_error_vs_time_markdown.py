"""The markdown summary of ``dftc report error-vs-time``: ``error_vs_time.md``.

Setup, the scenes' facts, findings in words with numbers, the tables of the wall-clock and the
deterministic (sphere-test) budgets, and what the plots show
(:mod:`dftc_ros.reports.error_vs_time` computes the rows).
"""

from pathlib import Path
from typing import Dict, List

from dftc_ros.reports._recording import markdown_table

CLOCK_TEXT = {'wall': 'wall (perf_counter): deadlines and times are what a caller gets, '
                      'preemption by other processes included',
              'cpu': "cpu (this thread's CPU time): deadlines and times leave out the time "
                     'other processes held the core (what a quiet machine would give)'}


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
