"""``dftc report table1``: the paper's Table 1 and Fig. 9 reproduced on our system.

For every critical time (default 0.0001, 0.001, 0.01, 0.1 and 1 s) and scene (default:
``dragon_dragon``, ``bunny_bunny``, ``bunny_dragon`` -- the paper's three interactions -- and
our procedural ``default`` scene; the bunny/dragon scenes are skipped, and said so, when the
shared models are absent) the scene runs closed loop from its initial state, every collision
query under a wall-clock deadline equal to the critical time (physics + collision, exactly
:meth:`dftc_ros.core.world.Simulation.cycle`), until ``settle`` cycles after the contact ended
or ``--cycles``.

Per run:

* PAIRLIST and COLLISIONLIST sizes *at the deepest contact*: the cycle whose exhaustive answer
  (computed on the side, on the same state, outside the timed loop) has the deepest leaf
  sphere overlap -- or, in a run where the bodies never touch because the inner spheres'
  response pushed them apart first, the cycle whose own answer used the deepest overlap
  (``touched`` = no); also their means over the contact cycles (cycles where the exhaustive
  or the timed answer has an active contact), the peak PAIRLIST and the pairs queued in all
  at the deepest contact;
* frames per second of the loop: cycles / sum of the cycles' wall time (physics step and
  collision query; the side query and the bookkeeping are outside it); the collision query's
  p50 / p99 time and the physics step's p50;
* a picture like the paper's Fig. 9 per critical time (``fig9-CT.png``, one panel per scene):
  the dense meshes at the deepest contact with the spheres used by the response in red.

Writes ``DIR/table1.csv``, ``DIR/table1.md`` (our numbers beside the paper's, and why they
differ) and the pictures. Python's garbage collector is paused during each run.
"""

import gc
from pathlib import Path
import time
from typing import Dict, List, Optional, Sequence

from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.errors import DftcError
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.world import CollisionWorld, prepare_scene, Simulation
from dftc_ros.reports._recording import (CLOCKS, DenseFollower, machine_load, markdown_table,
                                         resolve_scenes, split_list, write_csv)
import numpy as np

DESCRIPTION = ("The paper's Table 1 (pairList, collisionList, FPS per critical time) and "
               'Fig. 9 (spheres used, in red) on our system, beside the paper.')

CRITICAL_TIMES = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
SCENES = ('dragon_dragon', 'bunny_bunny', 'bunny_dragon', 'default')
# The paper's Table 1: critical time -> (pairList, collisionList, FPS) per interaction.
PAPER = {
    'dragon_dragon': {1e-4: (3, 0, 60), 1e-3: (17, 0, 60), 1e-2: (30, 0, 42),
                      1e-1: (41, 6, 35), 1.0: (1345, 30, 25)},
    'bunny_bunny': {1e-4: (3, 0, 52), 1e-3: (25, 0, 48), 1e-2: (44, 0, 37),
                    1e-1: (61, 11, 30), 1.0: (1405, 36, 22)},
    'bunny_dragon': {1e-4: (3, 0, 56), 1e-3: (21, 0, 51), 1e-2: (33, 0, 42),
                     1e-1: (52, 12, 33), 1.0: (1387, 28, 23)},
}
PAPER_NAMES = {'dragon_dragon': 'Dragon-Dragon', 'bunny_bunny': 'Bunny-Bunny',
               'bunny_dragon': 'Bunny-Dragon'}
COLUMNS = ['scene', 'critical_time_s', 'clock', 'cycles', 'contact_cycles', 'deepest_step',
           'touched', 'deepest_overlap_m', 'pairlist', 'collisionlist', 'peak_pairlist',
           'pairs_queued', 'sphere_tests', 'level_reached', 'interrupted', 'spheres_used',
           'pairlist_mean', 'collisionlist_mean', 'interrupted_fraction', 'no_test_fraction',
           'fps', 'fps_contact', 'cycle_p50_s', 'collision_p50_s', 'collision_p99_s',
           'overshoot_p99_s', 'physics_p50_s', 'paper_pairlist', 'paper_collisionlist',
           'paper_fps']


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--scenes', default=','.join(SCENES),
                        help='comma-separated shipped scene names or YAML paths')
    parser.add_argument('--critical-times', default=','.join(f'{t:g}' for t in CRITICAL_TIMES),
                        help='comma-separated critical times (collision deadlines), seconds')
    parser.add_argument('--meshes', default=None,
                        help='folder of the shared models (sets DFTC_MESH_DIR; default: the '
                             "scenes' own ${DFTC_MESH_DIR:-../../shared/meshes})")
    parser.add_argument('--cycles', type=int, default=None,
                        help="cycles per run at most (default: the scene's duration; quick "
                             '250)')
    parser.add_argument('--settle', type=int, default=None,
                        help='stop this many cycles after the last contact (default 100, '
                             'quick 30)')
    parser.add_argument('--clock', default='wall', choices=sorted(CLOCKS),
                        help="what the critical time and the FPS measure: 'wall' "
                             "(perf_counter) or 'cpu' (this thread's CPU time: no preemption "
                             'by other processes)')
    parser.add_argument('--cache', default=None,
                        help='prepared-object cache folder (default: the user cache)')
    parser.add_argument('--quick', action='store_true',
                        help='shorter runs (the first contact only): a smoke run')


def paper_value(scene: str, critical_time: float, index: int) -> Optional[int]:
    """Return the paper's pairList (0), collisionList (1) or FPS (2); None if not in Table 1."""
    for time_s, values in PAPER.get(scene, {}).items():
        if abs(time_s - critical_time) <= 1e-9 * time_s:
            return values[index]
    return None


# ------------------------------------------------------------------------------------ runs

def run_once(scene, prepared, critical_time: float, cycles: int, settle: int,
             clock: str = 'wall') -> Dict:
    """One closed-loop run under ``critical_time``; returns its row and the deepest moment.

    clock: 'wall' or 'cpu' (see :data:`dftc_ros.reports._recording.CLOCKS`): what the
    deadline, the cycle times and hence the FPS measure.
    """
    simulation = Simulation(scene, prepared, clock=CLOCKS[clock])
    simulation.warm_up()
    side = CollisionWorld(scene, simulation.prepared, simulation.plan)
    side.warm_up()
    budget = simulation.collision.budget(deadline=critical_time, mode='wall')
    exhaustive = Budget.exhaustive()
    wall, collision, overshoot = [], [], []
    contact_wall, pairlists, collisionlists, interrupted, no_test = [], [], [], [], []
    deepest = None
    last = -1
    gc.collect()
    gc.disable()
    try:
        for step in range(cycles):
            positions, velocities = simulation.physics.coarse_states()
            report = simulation.cycle(budget)
            answer = report.answer
            wall.append(report.wall_s)
            collision.append(answer.total_s)
            overshoot.append(answer.overshoot_s)
            reference = side.answer(positions, velocities, exhaustive)
            if reference.contact_count == 0 and answer.contact_count == 0:
                if last >= 0 and step - last >= settle:
                    break
                continue
            last = step
            stats = answer.statistics()
            contact_wall.append(report.wall_s)
            pairlists.append(stats['pairlist'])
            collisionlists.append(stats['collisionlist'])
            interrupted.append(answer.interrupted)
            no_test.append(answer.traversal is not None and answer.traversal.tests == 0)
            # the moment: deepest exhaustive leaf overlap; before any exhaustive contact the
            # deepest overlap the timed answer itself used (ranked below every true contact)
            if reference.contact_count:
                key = (1, float(reference.response.depth.max()))
            else:
                key = (0, float(answer.response.depth.max()))
            if deepest is None or key > deepest['key']:
                traversal = answer.traversal
                queued = 0 if traversal is None else int(traversal.pairs.shape[0]
                                                         + traversal.pair_pushed.sum())
                deepest = {'step': step, 'key': key, 'stats': stats, 'queued': queued,
                           'positions': positions,
                           'spheres': [(o.spheres_used.copy(), o.sphere_centers.copy(),
                                        o.sphere_radii.copy()) for o in answer.objects]}
    finally:
        gc.enable()
    if deepest is None:
        raise DftcError(f'{scene.name}: no contact in {len(wall)} cycles under critical time '
                        f'{critical_time:g} s; run more cycles (--cycles) or check the scene')
    stats = deepest['stats']
    physics = np.array(wall) - np.array(collision)
    row = {
        'scene': scene.name, 'critical_time_s': float(critical_time), 'clock': clock,
        'cycles': len(wall),
        'contact_cycles': len(contact_wall), 'deepest_step': deepest['step'],
        'touched': bool(deepest['key'][0]), 'deepest_overlap_m': deepest['key'][1],
        'pairlist': int(stats['pairlist']),
        'collisionlist': int(stats['collisionlist']),
        'peak_pairlist': int(stats['peak_pairlist']), 'pairs_queued': deepest['queued'],
        'sphere_tests': int(stats['sphere_tests']), 'level_reached': int(stats['level_reached']),
        'interrupted': bool(stats['interrupted']),
        'spheres_used': int(sum(s[0].shape[0] for s in deepest['spheres'])),
        'pairlist_mean': float(np.mean(pairlists)),
        'collisionlist_mean': float(np.mean(collisionlists)),
        'interrupted_fraction': float(np.mean(interrupted)),
        'no_test_fraction': float(np.mean(no_test)),
        'fps': len(wall) / float(np.sum(wall)),
        'fps_contact': len(contact_wall) / float(np.sum(contact_wall)),
        'cycle_p50_s': float(np.median(wall)),
        'collision_p50_s': float(np.median(collision)),
        'collision_p99_s': float(np.percentile(collision, 99)),
        'overshoot_p99_s': float(np.percentile(overshoot, 99)),
        'physics_p50_s': float(np.median(physics))}
    for index, name in enumerate(('paper_pairlist', 'paper_collisionlist', 'paper_fps')):
        value = paper_value(scene.name, critical_time, index)
        row[name] = '' if value is None else value
    return {'row': row, 'deepest': deepest, 'simulation': simulation}


# ------------------------------------------------------------------------------- pictures

def _camera(direction=(0.35, 1.0, -0.4), up=(0.0, 0.0, 1.0)):
    """Return (right, up, forward) unit rows of a camera looking along ``direction``."""
    forward = np.asarray(direction, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return right, np.cross(right, forward), forward


def draw_contact(ax, meshes, spheres, title: str) -> None:
    """Draw dense meshes (painter's algorithm, flat shading) and red spheres on ``ax``.

    meshes: list of (vertices (N, 3) m, faces (F, 3), rgb); spheres: (centres (U, 3),
    radii (U,)) metres, drawn in red over the meshes.
    """
    from matplotlib.collections import PatchCollection, PolyCollection
    from matplotlib.patches import Circle

    right, up, forward = _camera()
    light = -forward + 0.6 * up
    light /= np.linalg.norm(light)
    polygons, colors, depths = [], [], []
    for vertices, faces, rgb in meshes:
        corners = vertices[faces]                       # (F, 3, 3)
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        lengths = np.linalg.norm(normals, axis=1)
        keep = (lengths > 0.0) & (normals @ forward < 0.0)   # front faces of closed meshes
        corners, normals = corners[keep], normals[keep] / lengths[keep, None]
        shade = 0.35 + 0.65 * np.clip(normals @ light, 0.0, 1.0)
        polygons.append(np.stack([corners @ right, corners @ up], axis=2))
        colors.append(shade[:, None] * np.asarray(rgb)[None, :])
        depths.append((corners @ forward).mean(axis=1))
    polygons = np.concatenate(polygons)
    colors = np.concatenate(colors)
    order = np.argsort(-np.concatenate(depths))         # farthest first
    ax.add_collection(PolyCollection(polygons[order], facecolors=colors[order],
                                     edgecolors='none'))
    centers, radii = spheres
    if radii.shape[0]:
        circles = [Circle((c @ right, c @ up), r) for c, r in zip(centers, radii)]
        alpha = float(np.clip(6.0 / radii.shape[0], 0.05, 0.35))   # many spheres: fainter
        ax.add_collection(PatchCollection(circles, facecolor=(0.9, 0.05, 0.05, alpha),
                                          edgecolor=(0.6, 0.0, 0.0, min(1.0, 3 * alpha)),
                                          linewidth=0.4))
    points = np.concatenate([polygons.reshape(-1, 2)]
                            + ([np.stack([centers @ right, centers @ up], axis=1)]
                               if radii.shape[0] else []))
    margin = 0.05 * float(np.ptp(points, axis=0).max())
    ax.set_xlim(points[:, 0].min() - margin, points[:, 0].max() + margin)
    ax.set_ylim(points[:, 1].min() - margin, points[:, 1].max() + margin)
    ax.set_aspect('equal')
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)


MESH_COLORS = ((0.75, 0.78, 0.85), (0.85, 0.80, 0.68), (0.7, 0.85, 0.7), (0.85, 0.7, 0.85))


def figure9(path: Path, critical_time: float, runs: Sequence[Dict]) -> None:
    """One panel per scene: dense meshes at the deepest contact, spheres used in red."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(4.2 * len(runs), 4.4), squeeze=False)
    for ax, run in zip(axes[0], runs):
        simulation = run['simulation']
        deepest = run['deepest']
        objects = simulation.collision.tree_objects
        follower = DenseFollower(simulation.scene, simulation.prepared, objects)
        meshes = [(follower.dense(o, deepest['positions'][o]), simulation.prepared[o].dense.faces,
                   MESH_COLORS[k % len(MESH_COLORS)]) for k, o in enumerate(objects)]
        used = [deepest['spheres'][o] for o in objects]
        centers = np.concatenate([u[1] for u in used]).reshape(-1, 3)
        radii = np.concatenate([u[2] for u in used])
        levels = np.concatenate([simulation.prepared[o].tree.level[u[0]]
                                 for o, u in zip(objects, used)]).astype(int)
        per_level = ', '.join(f'L{lv}: {n}' for lv, n in
                              zip(*np.unique(levels, return_counts=True))) or 'none'
        row = run['row']
        title = (f'{row["scene"]}, cycle {row["deepest_step"]}\n{radii.shape[0]} red spheres '
                 f'({per_level})\npairList {row["pairlist"]}, collisionList '
                 f'{row["collisionlist"]}')
        draw_contact(ax, meshes, (centers, radii), title)
    fig.suptitle(f'critical time {critical_time:g} s: spheres used for the contact response '
                 '(red), at the deepest contact', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_name(critical_time: float) -> str:
    """File name of the Fig. 9 picture of one critical time."""
    return f'fig9-{critical_time:g}s.png'


# ------------------------------------------------------------------------------- markdown

def _ms(seconds: float) -> str:
    return f'{seconds * 1e3:.2f} ms'


def _why(rows: List[Dict], critical_times: Sequence[float], facts: Dict) -> List[str]:
    """Why our numbers differ from the paper's, with this run's numbers."""
    lines = ['## Why our numbers differ from those of the paper', '']
    complete = []
    for scene in dict.fromkeys(r['scene'] for r in rows):
        mine = sorted((r for r in rows if r['scene'] == scene),
                      key=lambda r: r['critical_time_s'])
        never = [r for r in mine if r['interrupted_fraction'] == 0.0]
        if never:
            complete.append((scene, never[0]['critical_time_s'], never[0]['collision_p50_s']))
    if complete:
        text = '; '.join(f'{scene}: from {ct:g} s on (query p50 {_ms(q)})'
                         for scene, ct, q in complete)
        lines.append(
            '- Our complete answer is fast: the whole collision query (sphere update, broad '
            'phase, full traversal to the leaves, response) finished in every contact cycle '
            f'for these critical times -- {text}. Larger critical times are never reached, so '
            'those rows are the same answer (only the trajectories differ a little by timing '
            'noise). The 2006 implementation of the paper needed 0.1 s and more to reach leaf '
            'pairs; the regime between "no time" and "complete" lies below 1 ms here and is '
            'studied by `dftc report error-vs-time`.')
    small = [r for r in rows if r['critical_time_s'] == min(critical_times)]
    if small:
        floor = max(r['collision_p50_s'] for r in small)
        tests = max(r['sphere_tests'] for r in small)
        lines.append(
            f'- At the smallest critical time ({min(critical_times):g} s) the query still takes '
            f'up to p50 {_ms(floor)} (our update, broad phase and response are outside the '
            f'traversal but inside the deadline) and the traversal did at most {tests} sphere '
            'tests at the deepest contact: PAIRLIST then holds what was queued but not '
            'tested, COLLISIONLIST is empty, as in the paper.')
    starved = [r for r in rows if r['no_test_fraction'] > 0.0
               and r['critical_time_s'] > 2.0 * r['collision_p50_s']]
    if starved:
        text = ', '.join(f'{r["scene"]} at {r["critical_time_s"]:g} s '
                         f'({100.0 * r["no_test_fraction"]:.0f} %)' for r in starved)
        lines.append(
            '- Starved queries: in some runs the traversal did not test even the root pair '
            'although the critical time was more than twice the p50 time of the query '
            f'({text} of the contact cycles). The query keeps a reserve for the response, '
            'learned from the previous responses (`CollisionWorld`: 1.5 times plus slack); a '
            'large response or one slow, preempted response (every few milliseconds on this '
            'shared machine) raises it above the time left, and until it decays the answer '
            'comes from the root pair, whose force can push the bodies apart before they '
            'touch.')
    peaks = [r for r in rows if r['critical_time_s'] == max(critical_times)]
    peak_text = ', '.join(f'{r["scene"]} {r["peak_pairlist"]} / {r["pairs_queued"]}'
                          for r in peaks)
    lines.append(
        '- pairList at 1 s: a complete traversal ends with an empty PAIRLIST, so the '
        '1345-1405 of the paper cannot be the pairs left untested at the end; its count '
        'seems to include pairs already processed. The closest quantities here are the peak '
        'PAIRLIST during the traversal and the pairs queued in all (peak / queued), at the '
        f'deepest contact under the largest critical time: {peak_text}.')
    if rows:
        physics = float(np.median([r['physics_p50_s'] for r in rows]))
        collision = float(np.median([r['collision_p50_s'] for r in rows]))
        spread = []
        for scene in dict.fromkeys(r['scene'] for r in rows):
            fps = [r['fps'] for r in rows if r['scene'] == scene]
            spread.append(f'{scene} {min(fps):.0f}..{max(fps):.0f}')
        larger = 'physics (coarse FEM step)' if physics >= collision else 'collision query'
        lines.append(
            f'- Frames per second: the median cycle spends {_ms(physics)} in the physics and '
            f'{_ms(collision)} in the collision query, so our loop is dominated by the '
            f'{larger}; our FPS across the critical times: {"; ".join(spread)}. The FPS of the '
            'paper fell from 52-60 to 22-25 as its collision time grew, and its FPS includes '
            'rendering; ours is the simulation loop alone, on a 2-core machine shared with '
            f'other work ({facts["load"]}).')
    lines.append(
        '- The moment: list sizes are taken at the deepest contact of each run (the cycle '
        'whose exhaustive answer, computed beside the loop on the same state, has the deepest '
        'leaf sphere overlap); the means over all contact cycles are in the second table. '
        'The paper does not say which moment its table shows.')
    lines.append(
        f'- Models and scenes: our sphere trees come from our medial builder '
        f'({facts["trees"]}); the bunny/dragon scenes are ours (two bodies pushed into each '
        'other at 0.25 m/s each, the dragon scaled to 0.2 m), not the unspecified '
        'interactions of the paper. '
        'Coarse meshes differ too (ours: quadric simplification + TetGen, '
        f'{facts["coarse"]} coarse vertices).')
    return lines + ['']


def write_markdown(path: Path, rows: List[Dict], critical_times, skipped, facts,
                   command: str) -> None:
    """Write DIR/table1.md: the table beside the paper's, details, reasons, pictures."""
    lines = ['# Table 1 of the paper on our system', '', f'Command: `{command}`', '',
             f'Machine: {facts["load"]} at the start, {facts["load_after"]} at the end.', '',
             f'Clock: {facts["clock"]} (critical times, cycle times and FPS; cpu = this '
             "thread's CPU time, leaving out preemption by other processes).", '',
             'Each scene ran closed loop from its initial state once per critical time: every '
             'collision query had a wall-clock deadline equal to the critical time (the '
             'deadline covers the whole query), and the physics stepped with its forces. '
             f'Runs stop at the cycle limit or {facts["settle"]} cycles after the contact '
             'ended. pairList / collisionList are '
             'the PAIRLIST (untested pairs, assumed colliding) and COLLISIONLIST (overlapping '
             'leaf pairs) sizes at the end of the query of the deepest contact cycle; FPS = '
             'cycles / total wall time of `Simulation.cycle` (physics step + collision query). '
             'The garbage collector was paused during the runs.', '']
    if skipped:
        lines += ['Skipped:', ''] + [f'- {s}' for s in skipped] + ['']
    header = ['critical time s', 'scene', 'pairList paper', 'pairList ours',
              'collisionList paper', 'collisionList ours', 'FPS paper', 'FPS ours']
    table = []
    for ct in critical_times:
        for row in rows:
            if row['critical_time_s'] != ct:
                continue
            paper = [row['paper_pairlist'], row['paper_collisionlist'], row['paper_fps']]
            paper = ['-' if v == '' else v for v in paper]
            name = PAPER_NAMES.get(row['scene'], row['scene'] + ' (ours only)')
            mark = '' if row['touched'] else ' *'
            table.append([f'{ct:g}', name, paper[0], f'{row["pairlist"]}{mark}', paper[1],
                          f'{row["collisionlist"]}{mark}', paper[2], f'{row["fps"]:.0f}'])
    lines += ['## Table 1', ''] + markdown_table(header, table) + ['']
    untouched = [r for r in rows if not r['touched']]
    if untouched:
        runs = ', '.join(f'{r["scene"]} at {r["critical_time_s"]:g} s' for r in untouched)
        lines += [f'\\* The dense bodies never touched in these runs ({runs}): the response on '
                  'the inner spheres (assumed colliding when the traversal is cut) pushed them '
                  'apart before their leaf spheres met, so the sizes are those of the cycle '
                  'whose own answer used the deepest sphere overlap.', '']
    header = ['critical time s', 'scene', 'cycles', 'contact cycles', 'deepest cycle',
              'tests', 'level', 'peak pairlist', 'pairs queued', 'red spheres',
              'pairlist mean', 'collisionlist mean', 'interrupted', 'no test',
              'collision p50 ms',
              'collision p99 ms', 'physics p50 ms', 'FPS in contact']
    table = [[f'{r["critical_time_s"]:g}', r['scene'], r['cycles'], r['contact_cycles'],
              r['deepest_step'], r['sphere_tests'], r['level_reached'], r['peak_pairlist'],
              r['pairs_queued'], r['spheres_used'], r['pairlist_mean'],
              r['collisionlist_mean'], r['interrupted_fraction'], r['no_test_fraction'],
              r['collision_p50_s'] * 1e3, r['collision_p99_s'] * 1e3,
              r['physics_p50_s'] * 1e3, r['fps_contact']]
             for ct in critical_times for r in rows if r['critical_time_s'] == ct]
    lines += ['## Details', '',
              'tests / level / peak pairlist / pairs queued / red spheres: at the deepest '
              'contact (level = deepest tree level of an overlapping tested pair, -1 when no '
              'pair was tested); means, the interrupted fraction and the no-test fraction '
              '(queries whose traversal did not test even the root pair): over the contact '
              'cycles.',
              ''] + markdown_table(header, table) + ['']
    lines += _why(rows, critical_times, facts)
    lines += ['## Fig. 9', '',
              'Per critical time, one panel per scene at its deepest contact: the dense meshes '
              'and, in red, the spheres the response used (COLLISIONLIST leaf pairs and '
              'overlapping PAIRLIST pairs). The panel titles give the count per tree level '
              '(L0 = root).', '']
    lines += [f'- `{figure_name(ct)}`' for ct in critical_times] + ['']
    path.write_text('\n'.join(lines))


# ------------------------------------------------------------------------------------ run

def run(args) -> int:
    critical_times = sorted(split_list(args.critical_times, float, 'critical time'))
    if any(not (np.isfinite(t) and t > 0.0) for t in critical_times):
        raise DftcError(f'critical times must be positive seconds, got {critical_times}')
    cycles_limit = args.cycles if args.cycles is not None else (250 if args.quick else None)
    settle = args.settle if args.settle is not None else (30 if args.quick else 100)
    if settle < 1 or (cycles_limit is not None and cycles_limit < 1):
        raise DftcError(f'need --settle >= 1 and --cycles >= 1, got {settle} and '
                        f'{cycles_limit}')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenes, skipped = resolve_scenes(split_list(args.scenes, str, 'scene'), args.meshes)
    for line in skipped:
        print(f'skipped {line}')
    if not scenes:
        raise DftcError('no scene left to run: ' + '; '.join(skipped))
    cache = PreparedCache(args.cache) if args.cache else PreparedCache()
    load = machine_load()
    print(f'table1: {len(scenes)} scenes x {len(critical_times)} critical times, {load}')
    started = time.perf_counter()
    runs: Dict[float, List[Dict]] = {ct: [] for ct in critical_times}
    trees, coarse = [], []
    for scene in scenes:
        prepared = prepare_scene(scene, cache)
        trees.append(f'{scene.name} ' + ' / '.join(
            '-'.join(str(n) for n in np.diff(p.tree.level_offsets)) for p in prepared
            if p.tree is not None))
        coarse.append(f'{scene.name} ' + ' / '.join(str(p.coarse.vertices.shape[0])
                                                    for p in prepared))
        cycles = cycles_limit or int(round(scene.duration / scene.time_step))
        warm = Simulation(scene, prepared)   # compile the physics kernels before timing
        warm.warm_up()
        for _ in range(2):
            warm.cycle(Budget.exhaustive())
        for ct in critical_times:
            begun = time.perf_counter()
            result = run_once(scene, prepared, ct, cycles, settle, args.clock)
            runs[ct].append(result)
            row = result['row']
            print(f'{scene.name} critical time {ct:g} s: {row["cycles"]} cycles in '
                  f'{time.perf_counter() - begun:.1f} s, deepest contact at cycle '
                  f'{row["deepest_step"]}: pairlist {row["pairlist"]}, collisionlist '
                  f'{row["collisionlist"]}, FPS {row["fps"]:.1f}')
    rows = [result['row'] for ct in critical_times for result in runs[ct]]
    write_csv(out / 'table1.csv', COLUMNS, rows)
    for ct in critical_times:
        figure9(out / figure_name(ct), ct, runs[ct])
    facts = {'load': load, 'load_after': machine_load(), 'settle': settle, 'clock': args.clock,
             'trees': '; '.join(trees), 'coarse': '; '.join(coarse)}
    command = ('dftc report table1 --out DIR' + (' --quick' if args.quick else '')
               + (f' --clock {args.clock}' if args.clock != 'wall' else ''))
    write_markdown(out / 'table1.md', rows, critical_times, skipped, facts, command)
    print(f'wrote {out}/table1.csv, table1.md and {len(critical_times)} pictures in '
          f'{time.perf_counter() - started:.1f} s')
    return 0
