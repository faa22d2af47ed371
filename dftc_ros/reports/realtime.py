"""``dftc report realtime``: how much faster than real time the closed loop runs, and how safely.

One row per shipped scene (``config/*.yaml``: default, tool_press, bunny_bunny, dragon_dragon,
bunny_dragon; the last three need the shared bunny/dragon models and are skipped with a line
when they are absent) x explicit integrator, plus two procedural scenes of the default blobs
scaled to 1 cm and 1 m (contact settings ``auto``). Each row runs the scene's closed loop without
ROS (:class:`dftc_ros.core.world.Simulation`: collision query, then the physics step) for the
scene's duration after a warm-up, and records

* ``core_rtf``: simulated seconds per wall-clock second of those cycles;
* ``substeps_mean``: FEM substeps per step, averaged over the deformable objects;
* ``monitoring_fraction``: share of the FEM step time spent monitoring (energy, element health,
  stable-step prediction, blow-up bounds): the body's own account when it keeps one
  (``monitoring_seconds`` / ``step_seconds``), else timed here around those passes; NaN when
  neither is possible (realtime.md adds the median of the steps' own shares). The kernel
  path's account is timed inside the step kernel (explicit_step.OUT_MONITOR_SECONDS: the
  plan, the bounds, the saved step start, the checks after each substep, the end-state pass
  beyond the force evaluation it saves the next step, the energy balance) over the step's
  wall time from the Python call to its report;
* ``blowups`` / ``refused_steps``: summed over the objects (core.world.PhysicsCounters);
* the coarse model: objects, coarse vertices, tets and the worst tet radius ratio.

The FEM step of an explicit body is one numba call (core.physics.explicit_step); scenes whose
explicit bodies hold at least core.physics.batch_step.PARALLEL_MIN_TETS tets step them on two
threads unless ``DFTC_FEM_THREADS=1`` (then serial): realtime.md says which applied.

Writes ``DIR/realtime.csv`` (exactly the columns of :data:`COLUMNS`) and ``DIR/realtime.md``.
Targets (a quiet 2-core machine): core_rtf >= 2 on default and tool_press, >= 1 on bunny_dragon
with rk4; blowups 0 everywhere.
"""

import copy
import csv
import math
import os
from pathlib import Path
import time
from typing import Dict, List, Optional, Tuple

from dftc_ros.core.coarse.coarse import tet_radius_ratio
from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.batch_step import FEM_THREADS, PARALLEL_MIN_TETS
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.integrators import EXPLICIT_INTEGRATORS
from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.scene import find_scene, load_scene, Scene, scene_from_mapping
import numpy as np
import yaml

DESCRIPTION = ('Core closed-loop real-time factor, substeps, monitoring share and blow-ups per '
               'shipped scene x explicit integrator (+ 1 cm / 1 m blobs): CSV and markdown.')

COLUMNS = ('scene', 'objects', 'coarse_vertices', 'tets', 'min_radius_ratio', 'integrator',
           'substeps_mean', 'monitoring_fraction', 'core_rtf', 'blowups', 'refused_steps')
SHIPPED = ('default', 'tool_press', 'bunny_bunny', 'dragon_dragon', 'bunny_dragon')
PROCEDURAL = {'blobs_1cm': (0.01, 0.04, 0.5), 'blobs_1m': (1.0, 0.4, 2.5)}
#: (scene, integrator, minimum core_rtf) of the issue's targets.
TARGETS = (('default', 'rk4', 2.0), ('tool_press', 'rk4', 2.0), ('bunny_dragon', 'rk4', 1.0))


def add_arguments(parser) -> None:
    """Add the report's options."""
    parser.add_argument('--out', default='out/realtime',
                        help='folder for realtime.csv and realtime.md (default: out/realtime)')
    parser.add_argument('--scenes', nargs='+', default=list(SHIPPED) + list(PROCEDURAL),
                        help='shipped scene names or scene files, and blobs_1cm / blobs_1m '
                             '(default: all of them)')
    parser.add_argument('--integrators', nargs='+', choices=EXPLICIT_INTEGRATORS,
                        default=list(EXPLICIT_INTEGRATORS),
                        help='explicit integrators to run (default: all)')
    parser.add_argument('--duration', type=float, default=None,
                        help="simulated seconds per row (default: each scene's duration)")
    parser.add_argument('--warmup', type=int, default=20,
                        help='cycles run before timing starts (default: 20)')
    parser.add_argument('--contact', choices=('held', 'substep'), default='held',
                        help="FEM contact: 'held' (the collision answer's forces held over "
                             "the cycle) or 'substep' (re-evaluated in the FEM substeps, "
                             'core.world.Simulation.substep_contact; default: held)')
    parser.add_argument('--cache-dir', default=None,
                        help='prepared-object cache root (default: $DFTC_CACHE_DIR or '
                             '~/.cache/dftc_ros)')


# --------------------------------------------------------------------------------- scenes

def blob_scene_mapping(size: float, speed: float, duration: float) -> Dict:
    """Return the default scene's blobs scaled to ``size`` (m, diameter) meeting at ``speed``."""
    tree = {'branching': 8, 'depth': 3, 'surface_samples': 6000, 'medial_samples': 1000,
            'adaptive_rounds': 1}
    objects = []
    for name, side, seed in (('blob_left', -1.0, 1), ('blob_right', 1.0, 2)):
        objects.append({
            'name': name, 'kind': 'deformable',
            'shape': {'type': 'blob', 'radius': 0.5 * size, 'noise': 0.2, 'seed': seed,
                      'subdivisions': 4},
            'pose': {'position': [0.65 * size * side, 0.05 * size * (seed - 1), 0.0]},
            'velocity': {'linear': [-speed * side, 0.0, 0.0]},
            'material': {'youngs_modulus': 3.0e4, 'poisson_ratio': 0.3, 'density': 1000.0,
                         'damping_psi': 20.0 * size},
            'coarse': {'target_faces': 300}, 'sphere_tree': dict(tree)})
    label = f'{size * 100:g} cm' if size < 1.0 else f'{size:g} m'
    return {'name': f'blobs_{label.replace(" ", "")}',
            'description': f'the default blobs at {label}, auto contact',
            'time_step': 1e-3, 'duration': duration, 'gravity': [0.0, 0.0, 0.0],
            'contact': {'stiffness': 'auto', 'damping': 'auto'}, 'objects': objects}


def with_integrator(raw: Dict, integrator: str) -> Dict:
    """Return a copy of a scene mapping whose deformable objects all use ``integrator``."""
    raw = copy.deepcopy(raw)
    raw['integrator'] = integrator
    for item in raw.get('objects', []):
        if item.get('kind', 'deformable') == 'deformable':
            item['integrator'] = integrator
    return raw


def load_variant(name: str, integrator: str) -> Tuple[Optional[Scene], str]:
    """Return (scene, '') for ``name`` with ``integrator``, or (None, why it was skipped)."""
    if name in PROCEDURAL:
        return scene_from_mapping(with_integrator(blob_scene_mapping(*PROCEDURAL[name]),
                                                  integrator)), ''
    try:
        path = find_scene(name)
        scene = load_scene(path)
    except DftcError as error:
        return None, f'{name}: skipped, the scene does not load ({error})'
    missing = [spec.mesh for spec in scene.objects
               if spec.mesh is not None and not Path(spec.mesh).is_file()]
    if missing:
        return None, (f'{name}: skipped, mesh {missing[0]} not found (set DFTC_MESH_DIR to a '
                      'folder with the bunny and dragon models)')
    raw = yaml.safe_load(Path(path).read_text())
    return scene_from_mapping(with_integrator(raw, integrator), str(path)), ''


# ------------------------------------------------------------------------------ measuring

class _MonitorClock:
    """Time spent in a body's monitoring passes, for bodies that do not account it themselves.

    Wraps the bound methods ``health``, ``_energy`` and ``_bounds`` and ``step`` of one
    DeformableBody instance (its class is untouched).
    """

    PASSES = ('health', '_energy', '_bounds')

    def __init__(self, body):
        self.monitoring_s = 0.0
        self.step_s = 0.0
        self.available = all(hasattr(body, name) for name in self.PASSES + ('step',))
        if not self.available:
            return
        for name in self.PASSES:
            setattr(body, name, self._timed(getattr(body, name), 'monitoring_s'))
        body.step = self._timed(body.step, 'step_s')

    def _timed(self, method, total: str):
        def wrapper(*args, **kwargs):
            started = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                setattr(self, total, getattr(self, total) + time.perf_counter() - started)
        return wrapper


def _own_account(body) -> Optional[Tuple[float, float]]:
    """Return (monitoring_s, step_s) as the body accounts them itself, or None."""
    monitoring = getattr(body, 'monitoring_seconds', None)
    step = getattr(body, 'step_seconds', None)
    if isinstance(monitoring, float) and isinstance(step, float):
        return monitoring, step
    return None


def coarse_summary(prepared) -> Dict[str, object]:
    """Objects, coarse vertices, tets and worst radius ratio of a prepared scene."""
    ratios = [float(tet_radius_ratio(p.coarse.vertices, p.coarse.tets).min())
              for p in prepared]
    return {'objects': len(prepared),
            'coarse_vertices': int(sum(p.coarse.vertices.shape[0] for p in prepared)),
            'tets': int(sum(p.coarse.tets.shape[0] for p in prepared)),
            'min_radius_ratio': min(ratios) if ratios else math.nan}


def measure(scene: Scene, integrator: str, cache: PreparedCache, duration: Optional[float],
            warmup: int, substep_contact: bool = False) -> Tuple[Dict[str, object], str]:
    """Run one row; return (CSV row, how monitoring_fraction was obtained).

    substep_contact: Simulation.substep_contact (contact re-evaluated in the FEM substeps).
    """
    from dftc_ros.core.world import Simulation

    simulation = Simulation(scene, cache=cache)
    simulation.substep_contact = substep_contact
    simulation.warm_up()
    physics = simulation.physics
    fem = [i for i, b in enumerate(physics.bodies) if isinstance(b, DeformableBody)]
    own = {i: _own_account(physics.bodies[i]) for i in fem}
    clocks = {i: _MonitorClock(physics.bodies[i]) for i in fem if own[i] is None}
    for _ in range(warmup):
        simulation.cycle()
    c = physics.counters
    start_substeps = [c.substeps[i] for i in fem]
    start_steps = [c.fem_steps[i] for i in fem]
    start_blowups, start_refused = sum(c.blowups), sum(c.refused_steps)
    start_own = {i: _own_account(physics.bodies[i]) for i in fem if own[i] is not None}
    for clock in clocks.values():
        clock.monitoring_s = clock.step_s = 0.0
    cycles = max(1, int(round((scene.duration if duration is None else duration)
                              / scene.time_step)))
    shares = []
    started = time.perf_counter()
    for _ in range(cycles):
        reports = simulation.cycle().physics.reports
        shares.extend(reports[i].monitoring_fraction for i in fem)
    wall = time.perf_counter() - started
    substeps = [(c.substeps[i] - s) / max(c.fem_steps[i] - n, 1)
                for i, s, n in zip(fem, start_substeps, start_steps)]
    monitoring = step = 0.0
    sources = set()
    for i in fem:
        if own[i] is not None:
            now = _own_account(physics.bodies[i])
            monitoring += now[0] - start_own[i][0]
            step += now[1] - start_own[i][1]
            sources.add('own')
        elif clocks[i].available:
            monitoring += clocks[i].monitoring_s
            step += clocks[i].step_s
            sources.add('timed')
        else:
            sources.add('none')
    fraction = monitoring / step if step > 0.0 and 'none' not in sources else math.nan
    source = 'none' if not fem else '+'.join(sorted(sources))
    row = {'scene': scene.name, **coarse_summary(simulation.prepared), 'integrator': integrator,
           'substeps_mean': float(np.mean(substeps)) if substeps else 0.0,
           'monitoring_fraction': fraction,
           'core_rtf': cycles * scene.time_step / wall,
           'blowups': int(sum(c.blowups) - start_blowups),
           'refused_steps': int(sum(c.refused_steps) - start_refused),
           'monitoring_median': float(np.median(shares)) if shares else math.nan}
    return row, source


# -------------------------------------------------------------------------------- writing

def _format(value) -> str:
    if isinstance(value, float):
        return 'NaN' if math.isnan(value) else f'{value:.4g}'
    return str(value)


def write_markdown(path: Path, rows: List[Dict], skipped: List[str], sources: Dict[str, str],
                   load: Optional[Tuple[float, float, float]]) -> None:
    lines = ['# Real-time factor of the core closed loop', '',
             'Closed loop without ROS (core.world.Simulation: collision query, then the physics '
             "step), run for each scene's duration after a warm-up. core_rtf = simulated s / "
             'wall s; substeps_mean per FEM step; blowups = attempts stopped by the blow-up '
             'protection; refused_steps = steps not taken.', '']
    if load is not None:
        lines += [f'Machine load when the report started (1/5/15 min): '
                  f'{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on {os.cpu_count()} cores; '
                  'the targets are for a quiet machine.', '']
    lines += [f'FEM threads: up to {FEM_THREADS} (DFTC_FEM_THREADS) for scenes whose explicit '
              f'deformable bodies hold >= {PARALLEL_MIN_TETS} tets together; serial below.', '']
    lines += ['| ' + ' | '.join(COLUMNS) + ' |', '|' + '---|' * len(COLUMNS)]
    for row in rows:
        lines.append('| ' + ' | '.join(_format(row[k]) for k in COLUMNS) + ' |')
    lines += ['', '## Targets', '']
    by_key = {(r['scene'], r['integrator']): r for r in rows}
    for scene, integrator, target in TARGETS:
        row = by_key.get((scene, integrator))
        if row is None:
            lines.append(f'- {scene} {integrator}: core_rtf >= {target:g}: not measured')
        else:
            verdict = 'met' if row['core_rtf'] >= target else 'missed'
            lines.append(f'- {scene} {integrator}: core_rtf {row["core_rtf"]:.3g} against '
                         f'>= {target:g}: {verdict}')
    blown = [f'{r["scene"]} {r["integrator"]} ({r["blowups"]})' for r in rows if r['blowups']]
    lines.append('- blowups 0 everywhere: ' + ('met' if not blown else
                                               'missed: ' + ', '.join(blown)))
    lines += ['', '## monitoring_fraction', '']
    used = set(sources.values())
    if 'own' in '+'.join(used):
        lines.append("- own: the deformable body's own account (monitoring_seconds / "
                     'step_seconds) over the timed cycles: for the one-call explicit step the '
                     'kernel times its monitoring itself (plan, blow-up bounds, saved step '
                     'start, the checks after each substep, the end-state pass beyond the '
                     'force evaluation the next step reuses, energy balance); the step time '
                     'is the wall time from the Python call to its report.')
    if 'timed' in '+'.join(used):
        lines.append("- timed: measured here around the body's monitoring passes (element "
                     'health, energy, blow-up bounds) against its whole step; the timers add '
                     'a little overhead of their own.')
    if 'none' in '+'.join(used):
        lines.append('- NaN: the body neither accounts its monitoring nor has the passes this '
                     'report can time.')
    for key, source in sources.items():
        lines.append(f'  - {key}: {source}')
    lines += ['', 'monitoring_fraction is the total monitoring time over the total step time, '
              'so a step delayed by another process while monitoring counts in '
              'full; the median over the steps of their own share (StepReport.'
              'monitoring_fraction, same accounting) is less sensitive to that:', '']
    lines += [f'- {r["scene"]} {r["integrator"]}: {_format(r.get("monitoring_median", math.nan))}'
              for r in rows]
    if skipped:
        lines += ['', '## Skipped', ''] + [f'- {line}' for line in skipped]
    path.write_text('\n'.join(lines) + '\n')


def run(args) -> int:
    """Write realtime.csv and realtime.md into ``args.out``; return 0."""
    from dftc_ros.nodes.node_support import make_cache

    if args.duration is not None and not (math.isfinite(args.duration)
                                          and 0.0 < args.duration <= 1e4):
        raise DftcError(f'--duration {args.duration!r}: expected simulated seconds in '
                        '(0, 10000]')
    if args.warmup < 0:
        raise DftcError(f'--warmup {args.warmup}: expected >= 0 cycles')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = make_cache(args.cache_dir or '')
    load = os.getloadavg() if hasattr(os, 'getloadavg') else None
    rows, skipped, sources = [], [], {}
    for name in args.scenes:
        for integrator in args.integrators:
            scene, reason = load_variant(name, integrator)
            if scene is None:
                skipped.append(reason)
                print(reason)
                break
            row, source = measure(scene, integrator, cache, args.duration, args.warmup,
                                  getattr(args, 'contact', 'held') == 'substep')
            rows.append(row)
            sources[f'{row["scene"]} {integrator}'] = source
            print(f'{row["scene"]:>14} {integrator:>10}: core_rtf {row["core_rtf"]:.3g}, '
                  f'substeps {row["substeps_mean"]:.2f}, monitoring '
                  f'{_format(row["monitoring_fraction"])}, blowups {row["blowups"]}, '
                  f'refused {row["refused_steps"]}', flush=True)
    with open(out / 'realtime.csv', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in COLUMNS})
    write_markdown(out / 'realtime.md', rows, skipped, sources, load)
    for scene, integrator, target in TARGETS:
        row = next((r for r in rows if (r['scene'], r['integrator']) == (scene, integrator)),
                   None)
        if row is not None:
            print(f'target {scene} {integrator}: core_rtf {row["core_rtf"]:.3g} vs >= '
                  f'{target:g}')
    print(f'wrote {out / "realtime.csv"} and {out / "realtime.md"}')
    return 0
