"""``dftc bench scale``: cost of one collision query against the number of objects.

Crowds of 2 to 64 soft blobs (the shipped ``crowd`` scene's blob, so one preparation serves
every size) packed on a grid so that neighbours touch, every pair allowed: the broad phase has
N (N - 1) / 2 pairs to rule out and the traversal one global FIFO over the pairs in contact.
Each blob is deformed a little differently for every query (a random smooth squash, fixed
seed), and the whole query (sphere update, broad phase, traversal, response) is answered under
a wall-clock deadline. Per crowd size: median / p99 query time, the fraction of queries that
met the deadline, and the query floor (a query whose traversal gets no time, measured at
warm-up). Writes ``scale.csv`` (one row per size, ``shards`` = 1: one collision world holds
every pair) and ``scale.png`` (query cost against objects) into ``--out``.

A collision world can also hold a subset of the pairs (``CollisionWorld(..., pair_subset=)``),
which is how sharded collision nodes split a crowd.
"""

import os
from pathlib import Path
import time

from dftc_ros.bench._states import write_csv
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


def measure(count: int, deadline: float, queries: int, cache, template: str = 'crowd') -> dict:
    scene = crowd_scene(count, deadline, template)
    prepared = prepare_scene(scene, cache)
    world = CollisionWorld(scene, prepared)
    world.warm_up()
    rest = [p.coarse.vertices + spec.pose.position
            for p, spec in zip(prepared, scene.objects)]
    centers = [r.mean(axis=0) for r in rest]
    rng = np.random.default_rng(count)
    velocities = [np.zeros_like(r) for r in rest]
    budget = Budget.seconds(deadline)
    times, pairs = [], []
    for k in range(queries + 10):
        positions = [squashed(r, c, rng) for r, c in zip(rest, centers)]
        answer = world.answer(positions, velocities, budget)
        if k >= 10:
            times.append(answer.total_s)
            pairs.append(answer.candidate_pairs.shape[0])
    times = np.array(times)
    return {'objects': count, 'pairs': int(np.median(pairs)), 'shards': 1,
            'query_ms_p50': float(np.percentile(times, 50) * 1e3),
            'query_ms_p99': float(np.percentile(times, 99) * 1e3),
            'deadline_met_fraction': float(np.mean(times <= deadline)),
            'floor_ms': float(world.query_floor_s * 1e3),
            'allowed_pairs': count * (count - 1) // 2}


def plot(path: Path, rows, deadline: float) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    objects = [r['objects'] for r in rows]
    figure, axes = plt.subplots(figsize=(6.0, 4.0))
    axes.plot(objects, [r['query_ms_p50'] for r in rows], 'o-', label='query p50')
    axes.plot(objects, [r['query_ms_p99'] for r in rows], 's-', label='query p99')
    axes.plot(objects, [r['floor_ms'] for r in rows], '^--', label='floor (no traversal)')
    axes.axhline(deadline * 1e3, color='grey', linestyle=':', label='deadline')
    axes.set_xlabel('objects (1 shard)')
    axes.set_ylabel('whole collision query (ms)')
    axes.set_title('collision query cost against objects')
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def run(args) -> int:
    from dftc_ros.core.prepare import PreparedCache

    sizes = [int(v) for v in args.sizes.split(',') if v.strip()]
    if not sizes or min(sizes) < 2 or max(sizes) > 64:
        raise DftcError(f'--sizes {args.sizes!r}: expected object counts in 2..64')
    if not (np.isfinite(args.deadline) and 1e-5 <= args.deadline <= 1.0):
        raise DftcError(f'--deadline {args.deadline!r}: expected seconds in [1e-5, 1]')
    if args.queries < 10:
        raise DftcError(f'--queries {args.queries}: expected at least 10')
    cache = PreparedCache(Path(args.cache_dir) / 'prepared') if args.cache_dir else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'dftc bench scale: deadline {args.deadline * 1e3:g} ms, {args.queries} queries per '
          f'size; load average {load:.2f} on {os.cpu_count()} cores (figures are only '
          'comparable on a quiet machine)')
    print(f'{"objects":>7s} {"allowed":>7s} {"pairs":>5s} {"p50 ms":>7s} {"p99 ms":>7s} '
          f'{"met":>6s} {"floor ms":>8s} {"us/pair p50":>11s}')
    rows = []
    started = time.perf_counter()
    for count in sizes:
        row = measure(count, args.deadline, args.queries, cache, args.template)
        rows.append(row)
        per_pair = row['query_ms_p50'] * 1e3 / max(row['pairs'], 1)
        print(f'{count:7d} {row["allowed_pairs"]:7d} {row["pairs"]:5d} '
              f'{row["query_ms_p50"]:7.3f} {row["query_ms_p99"]:7.3f} '
              f'{row["deadline_met_fraction"]:6.3f} {row["floor_ms"]:8.3f} {per_pair:11.1f}')
    largest = rows[-1]
    print(f'{largest["objects"]} objects: deadline met in '
          f'{100 * largest["deadline_met_fraction"]:.1f} % of queries (target >= 99 % at 64 '
          f'objects, 1 ms); floor grows from {rows[0]["floor_ms"]:.3f} to '
          f'{largest["floor_ms"]:.3f} ms')
    write_csv(out / 'scale.csv', COLUMNS, rows)
    plot(out / 'scale.png', rows, args.deadline)
    print(f'wrote {out / "scale.csv"} and {out / "scale.png"} in '
          f'{time.perf_counter() - started:.1f} s')
    return 0
