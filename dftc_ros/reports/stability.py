"""``dftc report stability``: numerical stability of the coarse FEM on stiff and extreme cases.

A fixed matrix of cases x integrators (rk4, symplectic, implicit). Every case is a 10 cm cube
of 4 x 4 x 4 Kuhn cells (384 tets, 125 vertices) unless it says otherwise, run through
:class:`dftc_ros.core.physics.deformable.DeformableBody` at a fixed requested step for a fixed
simulated time, exactly as the physics node would. Per run the study records the requested
and predicted stable steps, the substeps, the energy balance, the element health, whether a
NaN/inf was ever seen (the body must never produce one), the outcome of the steps (ok,
adapted to another integrator, recovered after a stopped blow-up, refused) with the reasons,
and the wall time per simulated second.

Writes ``DIR/stability.csv``, ``DIR/stability.md`` and ``DIR/stability.png``.
"""

import csv
import math
from pathlib import Path
import time
from typing import Callable, Dict, List, NamedTuple, Optional

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.deformable import DEFAULT_SAFETY, DeformableBody
from dftc_ros.core.physics.fem import prepare_tets, volume_ratios
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.integrators import INTEGRATORS
from dftc_ros.core.physics.material import Material
import numpy as np

DESCRIPTION = ('Stability of the coarse FEM on stiff and extreme cases x integrators: '
               'CSV, markdown and a plot.')

EDGE = 0.1        # m, cube edge
CELLS = (4, 4, 4)
CYCLE = 1e-3      # s, the requested step of most cases (one physics cycle)
GROUND = GroundPlane(0.0, 2.0e4, 20.0)


def _material(youngs_modulus=1e5, poisson_ratio=0.3, psi=2.0, phi=0.0):
    return Material(youngs_modulus, poisson_ratio, 1000.0, damping_phi=phi, damping_psi=psi)


class Case(NamedTuple):
    """One row group of the study.

    name, description: for the tables. material: Material. setup: returns
    (rest (M, 3), tets (T, 4), positions (M, 3), velocities (M, 3)). ground: GroundPlane or
    None. gravity: (3,) m/s^2. dt: requested step, s; a callable(body, integrator) -> s for the
    cases defined relative to the stability limit. options: extra DeformableBody options.
    """

    name: str
    description: str
    material: Material
    setup: Callable
    ground: Optional[GroundPlane] = GROUND
    gravity: tuple = (0.0, 0.0, -9.81)
    dt: object = CYCLE
    options: Dict = {}


def _cube(lift=0.005):
    rest, tets = box_tet_mesh((EDGE, EDGE, EDGE), CELLS, (-EDGE / 2, -EDGE / 2, lift))
    return rest, tets


def _resting(lift=0.005, speed=0.0):
    def setup():
        rest, tets = _cube(lift)
        velocities = np.zeros_like(rest)
        velocities[:, 2] = -speed
        return rest, tets, rest.copy(), velocities
    return setup


def _scaled(factors, lift=0.005):
    def setup():
        rest, tets = _cube(lift)
        centre = rest.mean(axis=0)
        positions = centre + (rest - centre) * np.asarray(factors)
        return rest, tets, positions, np.zeros_like(rest)
    return setup


def _pre_inverted():
    rest, tets = _cube()
    positions = rest.copy()
    corner = np.argmin(rest.sum(axis=1))
    # past the far corner of its cell: the six tets of that cell start inverted (J = -0.25)
    positions[corner] += 1.25 * EDGE / CELLS[0] * np.ones(3)
    return rest, tets, positions, np.zeros_like(rest)


def _slivers():
    """Return a cube whose flattest tets are slivers (radius ratio ~1e-3).

    The interior vertices are displaced as far as possible with every tet keeping a positive
    volume.
    """
    rest, tets = _cube(0.0)
    h = EDGE / CELLS[0]
    interior = np.all(np.abs(rest[:, :2]) < EDGE / 2 - 1e-9, axis=1) \
        & (rest[:, 2] > 1e-9) & (rest[:, 2] < EDGE - 1e-9)
    rng = np.random.default_rng(7)
    direction = np.clip(rng.standard_normal((int(interior.sum()), 3)), -1.0, 1.0)
    moved = rest.copy()
    for amplitude in np.arange(0.6, 0.0, -0.0025):
        moved[interior] = rest[interior] + amplitude * h * direction
        corners = moved[tets]
        signed = np.einsum('ij,ij->i', corners[:, 1] - corners[:, 0],
                           np.cross(corners[:, 2] - corners[:, 0],
                                    corners[:, 3] - corners[:, 0]))
        if signed.min() > 0.0:
            break
    return moved, tets, moved.copy(), np.zeros_like(rest)


def _relative_dt(multiple):
    def dt(body, integrator):
        name = integrator if integrator != 'implicit' else 'rk4'
        return multiple * body.stable_time_step(integrator=name)
    return dt


CASES = [
    Case('soft', 'E=5e4 Pa, dropped from 5 mm', _material(5e4), _resting()),
    Case('rubber', 'E=5e6 Pa, dropped from 5 mm', _material(5e6, psi=20.0), _resting()),
    Case('stiff', 'E=5e8 Pa, dropped from 5 mm', _material(5e8, psi=200.0), _resting()),
    Case('nu0.45', 'E=1e5 Pa, nu=0.45', _material(1e5, 0.45), _resting()),
    Case('nu0.49', 'E=1e5 Pa, nu=0.49', _material(1e5, 0.49), _resting()),
    Case('nu0.499', 'E=1e5 Pa, nu=0.499', _material(1e5, 0.499), _resting()),
    Case('compress50', 'released from 50 % uniaxial compression', _material(1e5),
         _scaled((1.0, 1.0, 0.5)), None, (0.0, 0.0, 0.0)),
    Case('stretch200', 'released from 200 % uniaxial stretch', _material(1e5),
         _scaled((2.0, 1.0, 1.0)), None, (0.0, 0.0, 0.0)),
    Case('pre-inverted', 'corner vertex pushed through: its tets start inverted',
         _material(1e5), _pre_inverted, None, (0.0, 0.0, 0.0)),
    Case('slivers', 'interior vertices displaced: sliver tets (radius ratio ~1e-3), dropped',
         _material(1e5), _slivers),
    Case('impact10', '10 m/s onto the ground', _material(1e5), _resting(0.002, 10.0)),
    Case('stiff-penalty', 'ground stiffness 1e7 N/m, dropped from 5 mm', _material(1e5),
         _resting(), GroundPlane(0.0, 1.0e7, 1.0e3)),
    Case('dt10x', 'requested step 10x the predicted limit', _material(1e5),
         _scaled((1.2, 1.0, 1.0)), None, (0.0, 0.0, 0.0), _relative_dt(10.0)),
    Case('dt100x', 'requested step 100x the predicted limit', _material(1e5),
         _scaled((1.2, 1.0, 1.0)), None, (0.0, 0.0, 0.0), _relative_dt(100.0)),
    Case('dt100x-no-fallback', '100x the limit, max_substeps=20, no fallback',
         _material(1e5), _scaled((1.2, 1.0, 1.0)), None, (0.0, 0.0, 0.0), _relative_dt(100.0),
         {'max_substeps': 20, 'fallback': None}),
]

COLUMNS = ['case', 'integrator', 'requested_dt_s', 'predicted_stable_dt_s',
           'rk4_limit_s', 'substeps_max', 'substeps_mean', 'steps_run', 'steps_ok',
           'steps_adapted', 'steps_recovered', 'steps_refused', 'max_rel_energy_growth',
           'min_volume_ratio', 'inverted_at_end', 'max_penetration_m', 'nan_seen', 'outcome',
           'reason',
           'wall_s_per_sim_s']


def add_arguments(parser) -> None:
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--duration', type=float, default=0.2,
                        help='simulated seconds per run (default 0.2)')
    parser.add_argument('--cases', default='all',
                        help='comma-separated case names (default: all): '
                             + ', '.join(c.name for c in CASES))
    parser.add_argument('--integrators', default=','.join(INTEGRATORS),
                        help='comma-separated integrators')


def run_case(case: Case, integrator: str, duration: float) -> Dict:
    """Run one case with one integrator; return a row of COLUMNS."""
    rest, tets, positions, velocities = case.setup()
    options = dict(case.options)
    body = DeformableBody(rest, tets, case.material, integrator=integrator,
                          gravity=case.gravity, ground=case.ground, positions=positions,
                          velocities=velocities, name=case.name, **options)
    dt = case.dt(body, integrator) if callable(case.dt) else float(case.dt)
    rk4_limit = body.stable_time_step(integrator='rk4')
    start = body.energy()
    scale = max(start.kinetic + start.elastic + start.ground
                + body.total_mass * float(np.linalg.norm(body.gravity)) * body.rest_radius,
                1e-12)
    steps = max(1, int(round(duration / dt)))
    counts = dict.fromkeys(('ok', 'adapted', 'recovered', 'refused'), 0)
    substeps: List[int] = []
    growth = 0.0
    min_ratio = float(volume_ratios(positions, prepare_tets(rest, tets)).min())
    nan_seen = False
    penetration = 0.0
    reason = ''
    predicted = math.nan
    began = time.perf_counter()
    for _ in range(steps):
        report = body.step(dt)
        if math.isnan(predicted):
            predicted = report.stable_dt
        counts[report.outcome] += 1
        if report.ok:
            substeps.append(report.substeps)
        elif not reason:
            reason = report.events[-2] if len(report.events) > 1 else report.events[-1]
        if report.outcome in ('adapted', 'recovered') and not reason:
            reason = report.events[0]
        if not (np.all(np.isfinite(body.positions)) and np.all(np.isfinite(body.velocities))):
            nan_seen = True
            break
        growth = max(growth, (report.energy.total - start.total) / scale)
        min_ratio = min(min_ratio, report.min_volume_ratio)
        if case.ground is not None:
            depth = case.ground.height - float(body.positions[:, 2].min())
            penetration = max(penetration, depth)
    wall = time.perf_counter() - began
    simulated = dt * (counts['ok'] + counts['adapted'] + counts['recovered'])
    if counts['refused']:
        outcome = 'refused'
    elif counts['recovered']:
        outcome = 'recovered'
    elif counts['adapted']:
        outcome = 'adapted'
    else:
        outcome = 'stable'
    return {
        'case': case.name, 'integrator': integrator, 'requested_dt_s': dt,
        'predicted_stable_dt_s': predicted, 'rk4_limit_s': rk4_limit,
        'max_penetration_m': penetration,
        'substeps_max': max(substeps) if substeps else 0,
        'substeps_mean': float(np.mean(substeps)) if substeps else 0.0,
        'steps_run': steps, 'steps_ok': counts['ok'], 'steps_adapted': counts['adapted'],
        'steps_recovered': counts['recovered'], 'steps_refused': counts['refused'],
        'max_rel_energy_growth': growth, 'min_volume_ratio': min_ratio,
        'inverted_at_end': body.health().inverted_count, 'nan_seen': 'yes' if nan_seen else 'no',
        'outcome': outcome, 'reason': reason,
        'wall_s_per_sim_s': wall / simulated if simulated > 0 else math.inf,
    }


def _fmt(value) -> str:
    if isinstance(value, float):
        if math.isinf(value):
            return 'inf'
        return f'{value:.3g}'
    return str(value)


def write_csv(rows: List[Dict], path: Path) -> None:
    with open(path, 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v)
                             for k, v in row.items()})


def write_markdown(rows: List[Dict], path: Path, duration: float, cases: List[Case]) -> None:
    shown = ['case', 'integrator', 'requested_dt_s', 'predicted_stable_dt_s', 'substeps_max',
             'steps_run', 'max_rel_energy_growth', 'min_volume_ratio', 'inverted_at_end',
             'max_penetration_m', 'nan_seen', 'outcome', 'wall_s_per_sim_s']
    lines = ['# Stability of the coarse FEM', '',
             f'Each run: {duration:g} s simulated; 10 cm cube, {6 * int(np.prod(CELLS))} '
             'tets (Kuhn cells), density 1000 kg/m^3, shear viscosity psi 2 Pa s (20 rubber, '
             '200 stiff); ground k=2e4 N/m, c=20 N s/m where present, 5 mm below the cube '
             '(contact after 32 ms). predicted_stable_dt is the stable substep the body '
             "planned for its first step (the row's integrator, with the safety factor "
             f'{DEFAULT_SAFETY:g}; '
             'inf for implicit; the ground is implicit and does not limit it). '
             'max_penetration_m is the deepest vertex below the ground. '
             'max_rel_energy_growth is the '
             'largest rise of the total mechanical energy above its start, as a fraction of '
             'the energy scale (kinetic + elastic + ground + m g r); no case has external '
             'work, so a rise is numerical.', '',
             '| ' + ' | '.join(shown) + ' |', '|' + '---|' * len(shown)]
    for row in rows:
        lines.append('| ' + ' | '.join(_fmt(row[k]) for k in shown) + ' |')
    lines += ['', '## Cases', '']
    for case in cases:
        lines.append(f'- **{case.name}**: {case.description}')
    lines += ['', '## Reasons (first event of adapted, recovered or refused runs)', '']
    for row in rows:
        if row['reason']:
            lines.append(f'- {row["case"]} / {row["integrator"]} ({row["outcome"]}): '
                         f'{row["reason"]}')
    nan_rows = [r for r in rows if r['nan_seen'] == 'yes']
    lines += ['', f'NaN or inf seen in {len(nan_rows)} of {len(rows)} runs.', '']
    path.write_text('\n'.join(lines))


def write_plot(rows: List[Dict], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r['case'] for r in rows))
    integrators = list(dict.fromkeys(r['integrator'] for r in rows))
    markers = {'stable': 'o', 'adapted': 's', 'recovered': '^', 'refused': 'x'}
    figure, axes = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    width = 0.8 / max(1, len(integrators))
    for k, integrator in enumerate(integrators):
        for row in (r for r in rows if r['integrator'] == integrator):
            x = names.index(row['case']) + (k - (len(integrators) - 1) / 2) * width
            wall = row['wall_s_per_sim_s']
            if math.isfinite(wall):
                axes[0].scatter(x, wall, marker=markers[row['outcome']], color=f'C{k}')
            axes[1].scatter(x, max(row['max_rel_energy_growth'], 1e-9),
                            marker=markers[row['outcome']], color=f'C{k}')
        axes[0].scatter([], [], color=f'C{k}', label=integrator)
    for outcome, marker in markers.items():
        axes[0].scatter([], [], marker=marker, color='gray', label=outcome)
    axes[0].set_yscale('log')
    axes[0].set_ylabel('wall s per simulated s')
    axes[0].axhline(1.0, color='k', linewidth=0.5)
    axes[0].legend(ncol=7, fontsize=8)
    axes[1].set_yscale('log')
    axes[1].set_ylabel('max relative energy growth\n(<= 1e-9 drawn at 1e-9)')
    axes[1].set_xticks(range(len(names)))
    axes[1].set_xticklabels(names, rotation=30, ha='right')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    wanted = None if args.cases == 'all' else set(args.cases.split(','))
    cases = [c for c in CASES if wanted is None or c.name in wanted]
    integrators = [i for i in args.integrators.split(',') if i]
    unknown = [i for i in integrators if i not in INTEGRATORS]
    if unknown or (wanted and len(cases) != len(wanted)):
        print(f'unknown integrator or case: {unknown or sorted(wanted)}')
        return 2
    rows = []
    for case in cases:
        for integrator in integrators:
            row = run_case(case, integrator, args.duration)
            rows.append(row)
            print(f'{row["case"]:>20} {row["integrator"]:>10}  dt={_fmt(row["requested_dt_s"])}'
                  f'  substeps<={row["substeps_max"]}  growth={_fmt(row["max_rel_energy_growth"])}'
                  f'  minJ={_fmt(row["min_volume_ratio"])}  {row["outcome"]}'
                  f'  {_fmt(row["wall_s_per_sim_s"])} s/s', flush=True)
    write_csv(rows, out / 'stability.csv')
    write_markdown(rows, out / 'stability.md', args.duration, cases)
    write_plot(rows, out / 'stability.png')
    print(f'wrote {out / "stability.csv"}, {out / "stability.md"}, {out / "stability.png"}')
    return 1 if any(r['nan_seen'] == 'yes' for r in rows) else 0
