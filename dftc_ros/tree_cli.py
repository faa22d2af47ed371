"""``dftc tree MESH --out TREE.sph``: the sphere tree of a mesh file, as the toolkit writes it.

The tree is in the mesh's own coordinates and units (no metre range applies), written in the
toolkit's ``.sph`` layout with our evaluation as the trailer. A progress bar goes to stderr
(plain percentage lines when stderr is not a terminal); the fit report (worst / mean error per
level in toolkit units -- model scaled to largest extent 2000 -- and the uncovered surface)
goes to stdout, with the kernel compile time shown apart from the build time.
"""

from pathlib import Path

from dftc_ros.core.errors import DftcError

DESCRIPTION = ('Build the sphere tree of a mesh file in its own units and write it as a '
               'toolkit .sph file, with a fit report.')


def add_arguments(parser) -> None:
    """Add the tree command's options to an argparse parser."""
    from dftc_ros.core.spheretree.build import METHODS

    parser.add_argument('mesh', help='mesh file (.obj, .stl, .ply, .off), any unit')
    parser.add_argument('--out', required=True, help='the .sph file to write')
    parser.add_argument('--branching', type=int, default=8,
                        help='children per sphere, 2..16 (default 8, as the toolkit)')
    parser.add_argument('--depth', type=int, default=3,
                        help='levels below the root, 1..6 (default 3)')
    parser.add_argument('--method', choices=METHODS, default='medial',
                        help='medial (adaptive medial axis, default), octree or kmeans')
    parser.add_argument('--quiet', action='store_true', help='no progress output')


def format_report(result, budgets_text: str = '') -> str:
    """Return the fit report table of a :class:`StandaloneTree`."""
    lines = ['level  spheres  budget   worst (2000)  mean (2000)  uncovered']
    for fit in result.fits:
        lines.append(f'{fit.level:5d}  {fit.spheres:7d}  {fit.budget:6d}  {fit.worst:13.3f}  '
                     f'{fit.mean:11.3f}  {100.0 * fit.uncovered:8.4f} %')
    lines.append(f'kernels {result.compile_s:.2f} s (compile or cache load, once per process), '
                 f'build {result.build_s:.2f} s, evaluation {result.evaluate_s:.2f} s')
    return '\n'.join(lines)


def run(args) -> int:
    """Build and write the tree; return 0 (errors raise DftcError)."""
    from dftc_ros.core.errors import ParameterRangeError
    from dftc_ros.core.mesh.repair import load_for_tree
    from dftc_ros.core.spheretree.build import TreeParams
    from dftc_ros.core.spheretree.sph_format import write_sph
    from dftc_ros.core.spheretree.standalone import build_standalone
    from dftc_ros.progress import Progress

    out = Path(args.out)
    if out.suffix.lower() != '.sph':
        raise DftcError(f'--out {args.out}: expected a file name ending in .sph')
    try:
        params = TreeParams(branching=args.branching, depth=args.depth)
    except ParameterRangeError as error:
        raise DftcError(f'--{error.field}: {error.value!r}, expected {error.expected}') \
            from None
    dense = load_for_tree(args.mesh)
    progress = Progress(f'tree {Path(args.mesh).name}', enabled=not args.quiet)
    progress(0.0, 'compiling or loading the numba kernels')
    result = build_standalone(dense, params, args.method, progress)
    progress.done(f'{result.tree.sphere_count} spheres')
    out.parent.mkdir(parents=True, exist_ok=True)
    write_sph(out, result.to_sph(params.branching))
    print(f'{dense.source}: {dense.faces.shape[0]} faces, largest extent '
          f'{float(dense.extent):.6g} (file units); method {args.method}, branching '
          f'{params.branching}, depth {params.depth}')
    for note in dense.repairs:
        print(f'  repaired: {note}')
    print(format_report(result))
    print(f'wrote {out}')
    return 0
