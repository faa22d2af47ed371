"""``dftc bench scale``: cost of one collision query against the number of objects and shards.

Crowds of 2 to 64 soft blobs (the shipped ``crowd`` scene's blob, so one preparation serves
every size) packed on a grid so that neighbours touch, every pair allowed: the broad phase has
N (N - 1) / 2 pairs to rule out and the traversal one global FIFO over the pairs in contact.
Each blob is deformed a little differently for every query (a random smooth squash, fixed
seed), and the whole query (sphere update, broad phase, traversal, response) is answered under
a wall-clock deadline. Per crowd size: median / p99 query time, the fraction of queries that
met the deadline, and the query floor (a query whose traversal gets no time, measured at
warm-up). Writes ``scale.csv`` (one row per size and shard count) and ``scale.png`` (query
cost against objects) into ``--out``.

Shards (``--shards 1,2``): with n > 1 the crowd's pairs are split the way ``n`` collision nodes
with ``shard: [k, n]`` split them (:mod:`dftc_ros.core.collision.shard_split`: slabs of the
layout, each shard the pairs of its region; ``--shard-split modulo``: pair i to shard i mod n,
the former rule) and every shard runs in its own process, as the nodes do: a
``CollisionWorld`` holding that shard's pairs (``pair_subset``), answering the same states in
lockstep (all shards start a query together and the physics node waits for the last one). A
query's time is that of its slowest shard; it met the deadline when every shard did. Only the
transport between the nodes is left out. ``--clock cpu`` puts the deadline on each process's
thread CPU clock instead of the wall clock (for a shared machine, where preemption would
otherwise decide the deadline-met fraction).

Complete answers: a query cut by the deadline takes the whole deadline however few pairs a
shard holds, so the time sharding saves shows in the queries that finish their work. After
the deadline queries every size and shard count answers the same states once more without a
deadline (every pair traversed to its leaves), timed on ``--clock``: ``scale_complete.csv``
has the same columns (``deadline_met_fraction``: complete answers within the deadline), and
the ratio of the slowest shard's median to one shard's is what the 0.6 x target reads.
"""

import multiprocessing
import os
from pathlib import Path
import time

from dftc_ros.bench._states import CLOCKS, write_csv
from dftc_ros.core.collision.shard_split import scene_shard_pairs, SPLITS
from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.errors import DftcError
from dftc_ros.core.scene import find_scene, scene_from_mapping
from dftc_ros.core.world import CollisionWorld, prepare_scene
import numpy as np
import yaml

DESCRIPTION = ('Collision query cost against the number of objects (2 to 64 soft blobs, '
               'whole queries under a deadline): scale.csv and scale.png.')

COLUMNS = ('objects', 'pairs', 'shards', 'query_ms_p50', 'query_ms_p99',
           'deadline_met_fraction', 'floor_ms')
SIZES = (2, 4, 8, 16, 32, 48, 64)
SPACING = 0.056   # metres between grid neighbours: the 0.03 m blobs touch and press a little


def add_arguments(parser) -> None:
    parser.add_argument('--out', default='out/bench_scale', help='folder for scale.csv/.png')
    parser.add_argument('--sizes', default=','.join(str(s) for s in SIZES),
                        help='comma-separated object counts (2..64)')
    parser.add_argument('--deadline', type=float, default=1e-3,
                        help='wall-clock deadline of every query, seconds')
    parser.add_argument('--queries', type=int, default=300, help='timed queries per size')
    parser.add_argument('--template', default='crowd',
                        help='scene whose first object is copied (default: the shipped crowd)')
    parser.add_argument('--cache-dir', default=None,
                        help='prepared-object cache root (default: the usual one)')
    parser.add_argument('--shards', default='1,2',
                        help='comma-separated shard counts (1..4); n > 1 runs n processes')
    parser.add_argument('--clock', default='wall', choices=tuple(CLOCKS),
                        help="the deadline's clock: 'wall' (what a caller gets) or 'cpu' (the "
                             "thread's CPU time: preemption by other processes not counted, "
                             'for a shared machine)')
    parser.add_argument('--states', default='arrays', choices=('arrays', 'buffers'),
                        help="'arrays': every query gets new per-object arrays (joined by "
                             "the query); 'buffers': each state is written into the "
                             "world's kept state buffers first (CollisionWorld."
                             'state_buffers: no join, no per-object checks in the query)')
    parser.add_argument('--shard-split', default='spatial', choices=SPLITS,
                        help="'spatial': each shard the pairs of its region of the layout, "
                             "as the collision nodes' shard: [k, n] does; 'modulo': pair i "
                             'to shard i mod n (the former rule)')


def crowd_scene(count: int, deadline: float, template_scene: str = 'crowd'):
    """Return a scene of ``count`` copies of the crowd blob on a grid, all pairs allowed."""
    template = yaml.safe_load(find_scene(template_scene).read_text())
    blob = dict(template['objects'][0])
    side = int(np.ceil(count ** (1.0 / 3.0)))
    objects = []
    for k in range(count):
        i, j, m = k % side, (k // side) % side, k // (side * side)
        spec = dict(blob)
        spec['name'] = f'blob_{k:02d}'
        spec['pose'] = {'position': [float(i * SPACING), float(j * SPACING),
                                     float(m * SPACING)]}
        spec['velocity'] = {'linear': [0.0, 0.0, 0.0]}
        objects.append(spec)
    return scene_from_mapping({
        'name': f'scale_{count}', 'time_step': 1e-3, 'gravity': [0.0, 0.0, 0.0],
        'contact': template['contact'],
        'collision': {'deadline': deadline, 'budget_mode': 'wall', 'pairs': 'all'},
        'objects': objects})


def squashed(rest, center, rng) -> np.ndarray:
    """Return rest vertices (M, 3) squashed by a random few percent along each axis."""
    scale = 1.0 + rng.uniform(-0.04, 0.04, size=3)
    return center + (rest - center) * scale


def _world_and_states(count: int, deadline: float, queries: int, cache, template: str,
                      subset=None):
    """Return (world warmed up, per-query positions, velocities) of the ``count`` crowd.

    subset: the pairs this world answers (a shard), None: all of them.
    """
    scene = crowd_scene(count, deadline, template)
    prepared = prepare_scene(scene, cache)
    world = CollisionWorld(scene, prepared, pair_subset=subset)
    world.warm_up()
    rest = [p.coarse.vertices + spec.pose.position
            for p, spec in zip(prepared, scene.objects)]
    centers = [r.mean(axis=0) for r in rest]
    rng = np.random.default_rng(count)
    velocities = [np.zeros_like(r) for r in rest]
    states = [[squashed(r, c, rng) for r, c in zip(rest, centers)]
              for _ in range(queries + 10)]
    return world, states, velocities


def _time_states(world, states, velocities, deadline, wait=None, clock='wall',
                 buffers=False):
    """Answer every state; return (seconds, candidate pairs) of the timed ones.

    deadline: seconds (the answer's own total_s is the time), or None: no deadline, every
    pair to its leaves, timed around the call. clock: 'wall' or 'cpu' (bench._states.CLOCKS),
    the deadline's and the times' clock. buffers: write each state into the world's kept
    state buffers before its query (a caller that keeps its states there) instead of
    handing over per-object arrays the query joins.
    """
    read = CLOCKS[clock]
    budget = Budget.exhaustive() if deadline is None else Budget.seconds(deadline, read)
    times, pairs = [], []
    views, speeds = world.state_buffers() if buffers else (None, None)
    if buffers:
        for view, speed in zip(speeds, velocities):
            view[...] = speed
    for k, positions in enumerate(states):
        if buffers:
            for view, state in zip(views, positions):
                view[...] = state
            positions, velocities = views, speeds
        if wait is not None:
            wait()
        began = read()
        answer = world.answer(positions, velocities, budget)
        took = read() - began
        if k >= 10:
            times.append(took if deadline is None else answer.total_s)
            pairs.append(answer.candidate_pairs.shape[0])
    return np.array(times), np.array(pairs)


def _time_both(world, states, velocities, deadline, wait=None, clock='wall', buffers=False):
    """Return (deadline times, candidate pairs, complete-answer times) of the same states."""
    times, pairs = _time_states(world, states, velocities, deadline, wait, clock, buffers)
    complete, _ = _time_states(world, states, velocities, None, wait, clock, buffers)
    return times, pairs, complete


def _shard_worker(count, deadline, queries, cache_root, template, subset, barrier, results,
                  clock='wall', buffers=False):
    """Process body of one shard: its world, the same states, lockstep with the others."""
    from dftc_ros.core.prepare import PreparedCache

    cache = PreparedCache(cache_root) if cache_root else None
    try:
        world, states, velocities = _world_and_states(count, deadline, queries, cache,
                                                      template, subset)
        barrier.wait()
        times, pairs, complete = _time_both(world, states, velocities, deadline,
                                            barrier.wait, clock, buffers)
        results.put((times, pairs, world.query_floor_s, complete,
                     len(world.tree_objects), None))
    except Exception as error:   # reported by the parent, which would otherwise hang
        barrier.abort()
        results.put((None, None, 0.0, None, 0, f'{type(error).__name__}: {error}'))


def measure(count: int, deadline: float, queries: int, cache, template: str = 'crowd',
            shards: int = 1, split: str = 'spatial', clock: str = 'wall',
            buffers: bool = False):
    """Time ``queries`` whole queries of the ``count`` crowd answered by ``shards`` shards.

    Returns (scale.csv row with 'allowed_pairs' and 'objects_per_shard', the same row of
    the complete answers), or None when a shard would get no pair.
    """
    if shards == 1:
        world, states, velocities = _world_and_states(count, deadline, queries, cache,
                                                      template)
        times, pairs, complete = _time_both(world, states, velocities, deadline, clock=clock,
                                            buffers=buffers)
        floor, objects = world.query_floor_s, [len(world.tree_objects)]
    else:
        measured = _measure_shards(count, deadline, queries, cache, template, shards, split,
                                   clock, buffers)
        if measured is None:
            return None
        times, pairs, floor, complete, objects = measured

    def row(seconds):
        return {'objects': count, 'pairs': int(np.median(pairs)), 'shards': shards,
                'query_ms_p50': float(np.percentile(seconds, 50) * 1e3),
                'query_ms_p99': float(np.percentile(seconds, 99) * 1e3),
                'deadline_met_fraction': float(np.mean(seconds <= deadline)),
                'floor_ms': float(floor * 1e3),
                'allowed_pairs': count * (count - 1) // 2, 'objects_per_shard': objects}
    return row(times), row(complete)


def _measure_shards(count, deadline, queries, cache, template, shards, split, clock='wall',
                    buffers=False):
    """Run ``shards`` shard processes in lockstep; per query the slowest shard's time.

    Returns (times, candidate pairs of all shards, largest floor, complete-answer times,
    tree objects per shard), or None when a shard would get no pair.
    """
    scene = crowd_scene(count, deadline, template)
    prepared = prepare_scene(scene, cache)
    pairs = CollisionWorld(scene, prepared).pairs
    subsets = [scene_shard_pairs(scene, prepared, pairs, k, shards, split)
               for k in range(shards)]
    context = multiprocessing.get_context('spawn')
    barrier = context.Barrier(shards)
    results = context.Queue()
    root = str(cache.root) if cache is not None else None
    workers = [context.Process(target=_shard_worker, args=(
        count, deadline, queries, root, template, subset, barrier, results, clock, buffers),
        daemon=True)
        for subset in subsets if subset]
    if len(workers) != shards:
        return None   # a shard without pairs: no such deployment
    for worker in workers:
        worker.start()
    try:
        answers = [results.get(timeout=900) for _ in workers]
    finally:
        for worker in workers:
            worker.join(timeout=30)
            if worker.is_alive():
                worker.terminate()
    failed = [a[5] for a in answers if a[5] is not None]
    if failed:
        raise DftcError(f'shard process failed: {failed[0]}')
    times = np.max(np.stack([a[0] for a in answers]), axis=0)
    found = np.sum(np.stack([a[1] for a in answers]), axis=0)
    complete = np.max(np.stack([a[3] for a in answers]), axis=0)
    return times, found, max(a[2] for a in answers), complete, sorted(a[4] for a in answers)


def plot(path: Path, rows, deadline: float, complete=()) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7.0, 4.5))
    for shards in sorted({r['shards'] for r in rows}):
        mine = [r for r in rows if r['shards'] == shards]
        objects = [r['objects'] for r in mine]
        tag = '' if shards == 1 else f', {shards} shards (slowest)'
        axes.plot(objects, [r['query_ms_p50'] for r in mine], 'o-', label=f'query p50{tag}')
        axes.plot(objects, [r['query_ms_p99'] for r in mine], 's-', label=f'query p99{tag}')
        axes.plot(objects, [r['floor_ms'] for r in mine], '^--',
                  label=f'floor (no traversal){tag}')
        done = [r for r in complete if r['shards'] == shards]
        if done:
            axes.plot([r['objects'] for r in done], [r['query_ms_p50'] for r in done], 'x:',
                      label=f'complete answer p50 (no deadline){tag}')
    axes.axhline(deadline * 1e3, color='grey', linestyle=':', label='deadline')
    axes.set_xlabel('objects')
    axes.set_ylabel('whole collision query (ms)')
    axes.set_title('collision query cost against objects')
    axes.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _print_row(row, what: str) -> None:
    per_pair = row['query_ms_p50'] * 1e3 / max(row['pairs'], 1)
    objects = '+'.join(str(o) for o in row['objects_per_shard'])
    print(f'{row["objects"]:7d} {row["shards"]:6d} {what:>8s} {row["allowed_pairs"]:7d} '
          f'{row["pairs"]:5d} {objects:>9s} {row["query_ms_p50"]:7.3f} '
          f'{row["query_ms_p99"]:7.3f} {row["deadline_met_fraction"]:6.3f} '
          f'{row["floor_ms"]:8.3f} {per_pair:11.1f}')


def run(args) -> int:
    from dftc_ros.core.prepare import PreparedCache

    sizes = [int(v) for v in args.sizes.split(',') if v.strip()]
    if not sizes or min(sizes) < 2 or max(sizes) > 64:
        raise DftcError(f'--sizes {args.sizes!r}: expected object counts in 2..64')
    if not (np.isfinite(args.deadline) and 1e-5 <= args.deadline <= 1.0):
        raise DftcError(f'--deadline {args.deadline!r}: expected seconds in [1e-5, 1]')
    if args.queries < 10:
        raise DftcError(f'--queries {args.queries}: expected at least 10')
    try:
        shard_counts = sorted({int(v) for v in args.shards.split(',') if v.strip()})
    except ValueError:
        shard_counts = []
    if not shard_counts or min(shard_counts) < 1 or max(shard_counts) > 4:
        raise DftcError(f'--shards {args.shards!r}: expected shard counts in 1..4')
    cache = PreparedCache(Path(args.cache_dir) / 'prepared') if args.cache_dir else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'dftc bench scale: deadline {args.deadline * 1e3:g} ms ({args.clock} clock), '
          f'states as {args.states}, {args.queries} queries per '
          f'size; shards {shard_counts} (split {args.shard_split}, one process each, the '
          f'slowest counts); load average {load:.2f} on {os.cpu_count()} cores (figures are '
          'only comparable on a quiet machine); "complete": the same states without a '
          'deadline, every pair to its leaves')
    print(f'{"objects":>7s} {"shards":>6s} {"answers":>8s} {"allowed":>7s} {"pairs":>5s} '
          f'{"trees":>9s} {"p50 ms":>7s} {"p99 ms":>7s} {"met":>6s} {"floor ms":>8s} '
          f'{"us/pair p50":>11s}')
    rows, complete = [], []
    started = time.perf_counter()
    for count in sizes:
        for shards in shard_counts:
            measured = measure(count, args.deadline, args.queries, cache, args.template,
                               shards, args.shard_split, args.clock,
                               args.states == 'buffers')
            if measured is None:
                print(f'{count:7d} {shards:6d}   skipped: a shard would get no pair')
                continue
            rows.append(measured[0])
            complete.append(measured[1])
            _print_row(measured[0], 'deadline')
            _print_row(measured[1], 'complete')
    single = [r for r in rows if r['shards'] == shard_counts[0]]
    largest = single[-1]
    print(f'{largest["objects"]} objects, {largest["shards"]} shard(s): deadline met in '
          f'{100 * largest["deadline_met_fraction"]:.1f} % of queries (target >= 99 % at 64 '
          f'objects, 1 ms); floor grows from {single[0]["floor_ms"]:.3f} to '
          f'{largest["floor_ms"]:.3f} ms')
    one = [r for r in complete if r['shards'] == shard_counts[0]][-1]
    for shards in shard_counts[1:]:
        mine = [r for r in rows if r['shards'] == shards and r['objects'] == largest['objects']]
        done = [r for r in complete
                if r['shards'] == shards and r['objects'] == largest['objects']]
        if not mine:
            continue
        ratio = mine[0]['query_ms_p50'] / largest['query_ms_p50']
        done_ratio = done[0]['query_ms_p50'] / one['query_ms_p50']
        print(f'{largest["objects"]} objects, {shards} shards: complete answer of the slowest '
              f'shard p50 {done[0]["query_ms_p50"]:.3f} ms = {done_ratio:.2f} x one shard\'s '
              f'{one["query_ms_p50"]:.3f} ms (target <= 0.6 x for 2 shards); under the '
              f'deadline {mine[0]["query_ms_p50"]:.3f} ms = {ratio:.2f} x (queries cut by the '
              'deadline take it whole whatever the shards)')
    write_csv(out / 'scale.csv', COLUMNS, rows)
    write_csv(out / 'scale_complete.csv', COLUMNS, complete)
    plot(out / 'scale.png', rows, args.deadline, complete)
    print(f'wrote {out / "scale.csv"}, {out / "scale_complete.csv"} and {out / "scale.png"} '
          f'in {time.perf_counter() - started:.1f} s')
    return 0
