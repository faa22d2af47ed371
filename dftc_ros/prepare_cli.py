"""``dftc prepare [SCENE]``: build (or load from cache) every object a scene needs."""

from pathlib import Path
import time

from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.resources import estimate_object
from dftc_ros.core.scene import find_scene, load_scene
from dftc_ros.core.world import plan_scene, prepare_scene
from dftc_ros.progress import Progress

DESCRIPTION = ('Prepare every object of a scene (dense mesh, coarse tets, sphere tree), '
               'cached on disk, and print what each stage cost.')


def add_arguments(parser):
    parser.add_argument('scene', nargs='?', default='default',
                        help='scene file, or the name of a shipped scene (default: default)')
    parser.add_argument('--cache-dir', default=None,
                        help='cache folder (default: $DFTC_CACHE_DIR or ~/.cache/dftc_ros)')
    parser.add_argument('--no-cache', action='store_true',
                        help='rebuild everything and write nothing to the cache')
    parser.add_argument('--all-trees', action='store_true',
                        help='build the sphere tree of every object, also those in no '
                             'collision pair')


def _quality(value: float) -> str:
    """Three decimals, or scientific notation for values below 0.01 (8.7e-04, not 0.001)."""
    return f'{value:.3f}' if value >= 0.01 or value == 0.0 else f'{value:.1e}'


def format_table(prepared) -> str:
    header = ('object', 'kind', 'dense V', 'dense F', 'coarse V', 'tets', 'min q', 'spheres',
              'dense s', 'coarse s', 'tree s', 'cache')
    rows = [header]
    for p in prepared:
        def stage(name):
            s = p.stages.get(name)
            return '-' if s is None else f'{s.seconds:.3f}'
        hits = [name for name, s in p.stages.items() if s.cache_hit]
        cache = 'hit' if len(hits) == len(p.stages) else ('miss' if not hits else
                                                          'partial: ' + ','.join(hits))
        rows.append((p.name, p.spec.kind, str(p.dense.vertices.shape[0]),
                     str(p.dense.faces.shape[0]), str(p.coarse.vertices.shape[0]),
                     str(p.coarse.tets.shape[0]), _quality(p.coarse.min_radius_ratio),
                     '-' if p.tree is None else str(p.tree.sphere_count),
                     stage('dense'), stage('coarse'), stage('tree'), cache))
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ['  '.join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def run(args) -> int:
    path = find_scene(args.scene)
    scene = load_scene(path)
    root = None if args.cache_dir is None else Path(args.cache_dir) / 'prepared'
    cache = PreparedCache(root, enabled=not args.no_cache)
    start = time.perf_counter()
    plan = plan_scene(scene)
    for spec in scene.objects:  # what each build will take, judged before any work
        print(f'  {spec.name}: estimate {estimate_object(spec).describe()}', flush=True)
    progress = Progress('prepare')
    prepared = prepare_scene(scene, cache, plan, all_trees=args.all_trees, progress=progress)
    progress.done(f'{len(prepared)} objects')
    print(f'scene {scene.name} ({path}): {len(prepared)} objects, '
          f'cache {cache.root if cache.enabled else "disabled"}')
    print(format_table(prepared))
    for line in plan.describe():
        if args.all_trees:
            line = line.replace('no sphere tree built (dftc prepare --all-trees or '
                                'sphere_tree.build: always builds it)',
                                'its sphere tree is built (--all-trees) but not used for '
                                'contact')
        print(f'  plan: {line}')
    for p in prepared:
        for note in p.dense.repairs + p.coarse.notes:
            print(f'  {p.name}: {note}')
    kernels = sum(p.kernels_s for p in prepared)
    print(f'prepared in {time.perf_counter() - start:.2f} s (q = tet radius ratio, 1 = regular); '
          f'of which {kernels:.2f} s compiling or loading the numba kernels (once per process, '
          'not in the stage times)')
    return 0
