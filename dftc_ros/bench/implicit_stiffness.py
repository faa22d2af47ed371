"""``dftc bench implicit-stiffness``: RK4 against the implicit integrator over a stiffness sweep.

The scene of ``dftc bench fem`` section 2 (the bunny and the dragon coarse models dropped 2 mm
on the ground, 1 ms cycle, nu 0.3, rho 1000 kg/m^3, psi 2 Pa s, ground k 2e4 N/m, c 20 N s/m)
with Young's modulus swept (default 5e4, the scenes' material, to 5e7 Pa). RK4 needs more
substeps per 1 ms step the stiffer the body (as the square root of E); the implicit
integrator takes one. Per model and modulus, in ``--rounds`` interleaved rounds (so a change
of the machine's load hits both alike): simulated seconds per wall second of rk4 (substeps as
the body plans them), implicit (as shipped: the factored preconditioner once block-Jacobi
CG is slow, implicit.py) and implicit with block-Jacobi CG only (what it was before);
``implicit / rk4`` is the median of the per-round ratios of thread CPU time per step.

Accuracy: every run starts from the same state and is compared, step by step, with a
reference run of RK4 at 0.1 of its stable substep (9x finer than shipped): the RMS over the
run of the distance of the centroids and the largest vertex distance at the end, mm.
Backward Euler at 1 ms is first order and damps what it cannot resolve (the bounces): its
error is that of the time step, not of the linear solve.

Prints a table and writes ``--csv`` (default ``implicit_stiffness.csv``).
"""

import csv
import math
import os
from pathlib import Path
import time

from dftc_ros.bench.fem import CYCLE, GROUND, load_models
from dftc_ros.core.errors import DftcError
from dftc_ros.core.mesh.mesh_io import shared_mesh_folder
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.material import Material
import numpy as np

DESCRIPTION = ('RK4 against the implicit integrator over a stiffness sweep: sim s per wall s '
               'and accuracy against a fine RK4 reference.')

MODULI = (5e4, 5e5, 5e6, 5e7)
WARM_UP = 20            # untimed steps (compilation, first contact); compared all the same
REFERENCE_SAFETY = 0.1  # of the stable substep, for the reference run
#: (label, integrator, factor_after_iterations of the implicit integrator; 0: default)
VARIANTS = (('rk4', 'rk4', 0), ('implicit', 'implicit', 0),
            ('implicit block-Jacobi', 'implicit', None))
COLUMNS = ('model', 'tets', 'youngs_modulus', 'variant', 'substeps_mean', 'cpu_ms_per_step',
           'sim_s_per_wall_s', 'cpu_ratio_to_rk4', 'cg_iterations_per_solve', 'factorizations',
           'centroid_rms_error_mm', 'end_max_error_mm', 'ok')


def add_arguments(parser) -> None:
    parser.add_argument('--meshes', default=None,
                        help='folder with bunny-5000.obj and dragon-5000.obj (default: '
                             '$DFTC_MESH_DIR, else ../shared/meshes beside the repository)')
    parser.add_argument('--moduli', default=','.join(f'{e:g}' for e in MODULI),
                        help="Young's moduli to sweep, Pa, comma-separated (default "
                             '%(default)s)')
    parser.add_argument('--seconds', type=float, default=0.3,
                        help='simulated seconds per timed run (default 0.3)')
    parser.add_argument('--rounds', type=int, default=3, help='interleaved timing rounds')
    parser.add_argument('--csv', default='implicit_stiffness.csv', help='CSV to write')


def _body(model, youngs_modulus, integrator, safety=0.9, factor_after=0, reference=False):
    material = Material(youngs_modulus, 0.3, 1000.0, damping_phi=0.0, damping_psi=2.0)
    # the reference never hands a step to another integrator, however many substeps
    options = {'max_substeps': 10 ** 6, 'fallback': None} if reference else {}
    body = DeformableBody(model.vertices, model.tets, material, integrator=integrator,
                          ground=GROUND, safety=safety, name=model.name,
                          positions=model.vertices + np.array([0.0, 0.0, model.lift]),
                          **options)
    if integrator == 'implicit' and factor_after != 0:
        body._integrator('implicit').factor_after_iterations = factor_after
    return body


def run_body(body, steps):
    """Step ``body`` WARM_UP + steps cycles; return (positions (S, M, 3), cpu s, wall s, stats).

    Times only the steps after WARM_UP. stats: mean substeps, ok, implicit counters.
    """
    trajectory = np.empty((WARM_UP + steps,) + body.positions.shape)
    substeps = []
    ok = True
    cpu = wall = 0.0
    for k in range(WARM_UP + steps):
        began, began_cpu = time.perf_counter(), time.thread_time()
        report = body.step(CYCLE)
        if k >= WARM_UP:
            cpu += time.thread_time() - began_cpu
            wall += time.perf_counter() - began
            substeps.append(report.substeps)
        ok = ok and report.ok
        trajectory[k] = body.positions
    stats = {'substeps': float(np.mean(substeps)),
             'ok': ok and bool(np.all(np.isfinite(trajectory)))}
    if body.integrator_name == 'implicit':
        implicit = body._integrator('implicit')
        stats['cg'] = implicit.cg_iterations_total / max(implicit.solves, 1)
        stats['factorizations'] = getattr(implicit, 'factorizations', 0)
    return trajectory, cpu / steps, wall / steps, stats


def errors_mm(trajectory, reference):
    """Return (RMS centroid distance over the run, largest vertex distance at the end), mm."""
    centroid = np.linalg.norm(trajectory.mean(axis=1) - reference.mean(axis=1), axis=1)
    end = np.linalg.norm(trajectory[-1] - reference[-1], axis=1)
    return 1e3 * float(np.sqrt(np.mean(centroid ** 2))), 1e3 * float(end.max())


def sweep(models, moduli, seconds, rounds):
    """Return the CSV rows of the stiffness sweep, printing each."""
    steps = max(10, int(round(seconds / CYCLE)))
    rows = []
    print(f'{"model":>7} {"E Pa":>8} {"variant":>22} {"substeps":>8} {"cpu ms":>7} '
          f'{"sim s/wall s":>12} {"cpu / rk4":>9} {"CG/solve":>8} {"factors":>7} '
          f'{"centroid mm":>11} {"end max mm":>10}')
    for model in models:
        for modulus in moduli:
            reference, _, _, stats = run_body(
                _body(model, modulus, 'rk4', REFERENCE_SAFETY, reference=True), steps)
            if not stats['ok']:
                raise DftcError(f'{model.name} at E {modulus:g} Pa: the RK4 reference run '
                                'failed (blew up or was refused)')
            samples = {label: [] for label, _, _ in VARIANTS}
            for _ in range(rounds):
                for label, integrator, factor_after in VARIANTS:
                    samples[label].append(run_body(_body(model, modulus, integrator,
                                                         factor_after=factor_after), steps))
            rk4_cpu = [s[1] for s in samples['rk4']]
            for label, _, _ in VARIANTS:
                runs = samples[label]
                cpu = float(np.median([r[1] for r in runs]))
                wall = float(np.median([r[2] for r in runs]))
                ratio = float(np.median([a / r[1] for a, r in zip(rk4_cpu, runs)]))
                stats = runs[0][3]
                centroid, end = errors_mm(runs[0][0], reference)
                row = {'model': model.name, 'tets': len(model.tets),
                       'youngs_modulus': modulus, 'variant': label,
                       'substeps_mean': stats['substeps'], 'cpu_ms_per_step': 1e3 * cpu,
                       'sim_s_per_wall_s': CYCLE / wall, 'cpu_ratio_to_rk4': ratio,
                       'cg_iterations_per_solve': stats.get('cg', math.nan),
                       'factorizations': stats.get('factorizations', 0),
                       'centroid_rms_error_mm': centroid, 'end_max_error_mm': end,
                       'ok': all(r[3]['ok'] for r in runs)}
                rows.append(row)
                print(f'{model.name:>7} {modulus:>8.0e} {label:>22} {stats["substeps"]:>8.1f} '
                      f'{1e3 * cpu:>7.2f} {CYCLE / wall:>12.2f} {ratio:>8.2f}x '
                      f'{stats.get("cg", math.nan):>8.1f} {row["factorizations"]:>7d} '
                      f'{centroid:>11.3f} {end:>10.3f}' + ('' if row['ok'] else '  FAILED'),
                      flush=True)
    return rows


def run(args) -> int:
    folder = shared_mesh_folder(args.meshes, holding='bunny-5000.obj and dragon-5000.obj')
    try:
        moduli = [float(text) for text in args.moduli.split(',') if text.strip()]
    except ValueError:
        raise DftcError(f'--moduli {args.moduli!r}: expected comma-separated numbers (Pa)')
    if not moduli or not all(m > 0.0 for m in moduli):
        raise DftcError(f'--moduli {args.moduli!r}: expected positive moduli (Pa)')
    if args.rounds < 1 or not args.seconds > 0.0:
        raise DftcError('need --rounds >= 1 and --seconds > 0')
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else math.nan
    print(f'dftc bench implicit-stiffness: models from {folder}; load average {load:.2f} on '
          f'{os.cpu_count()} cores; {args.rounds} interleaved rounds of {args.seconds:g} '
          f'simulated s after {WARM_UP} untimed steps; errors against RK4 at '
          f'{REFERENCE_SAFETY:g} of its stable substep')
    rows = sweep(load_models(folder), moduli, args.seconds, args.rounds)
    path = Path(args.csv)
    with path.open('w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    print(f'wrote {path}')
    return 0
