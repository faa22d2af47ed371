"""``dftc demo``: run a scene through both ROS nodes in one process, summarize it, draw it.

The demo is the product as a user meets it: a :class:`dftc_ros.nodes.simulation.Simulation`
(the physics node and the collision node on one executor, talking over their topics) runs the
scene in lockstep as fast as it can for ``--duration`` simulated seconds, with a progress bar
on stderr. Then it prints a summary (steps, real-time factor, deadline met, contacts, peak
force) and writes ``demo.png`` (the moment of peak contact force and the final state, the
contact spheres in red as in the paper's Fig. 9) and ``cycles.csv`` (one row per collision
query) into ``--out``.

Its nodes are on the caller's ROS domain with discovery limited to this machine unless
``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise, so RViz on the same machine can watch.
"""

import math
import os
from pathlib import Path
import sys
import time
from typing import Dict, List, Optional

from dftc_ros.core.errors import DftcError
from dftc_ros.core.scene import BUDGET_MODES, find_scene, load_scene
from dftc_ros.progress import Progress
import numpy as np

DESCRIPTION = ('Run a scene (default: two soft blobs colliding) through the physics and '
               'collision nodes in one process; print a summary and draw the contact.')

#: Stop if the simulation makes no progress for this long (wall-clock seconds).
STALL_TIMEOUT_S = 60.0


def add_arguments(parser) -> None:
    """Add the demo's options to an argparse parser."""
    parser.add_argument('--scene', default='default',
                        help='scene file, or the name of a shipped scene (default: default)')
    parser.add_argument('--deadline', type=float, default=None,
                        help="seconds per collision query (default: the scene's)")
    parser.add_argument('--budget-mode', choices=BUDGET_MODES, default=None,
                        help="'wall' (deadline) or 'tests' (deterministic sphere-test count; "
                             "default: the scene's)")
    parser.add_argument('--duration', type=float, default=None,
                        help="simulated seconds (default: the scene's duration)")
    parser.add_argument('--out', default='out/demo',
                        help='folder for demo.png and cycles.csv (default: out/demo)')
    parser.add_argument('--cache-dir', default=None,
                        help='prepared-object cache root (default: $DFTC_CACHE_DIR or '
                             '~/.cache/dftc_ros)')


class _Recorder:
    """What the demo keeps from each collision answer, and the peak-force snapshot."""

    def __init__(self, physics, collision):
        self.physics = physics
        self.collision = collision
        self.names = [spec.name for spec in physics.scene.objects]
        self.rows: List[Dict[str, float]] = []
        self.peak_force = 0.0
        self.peak_object = ''
        self.peak: Optional[Dict[str, object]] = None
        self._last = None

    def poll(self) -> None:
        answer = self.collision.last_answer
        if answer is None or answer is self._last:
            return
        self._last = answer
        stats = answer.statistics()
        if self.physics.params['substep_contact']:  # the force that acted (physics_springs)
            forces = [self.physics.contact_statistics(i)['contact_force_n']
                      for i in range(len(answer.objects))]
        else:
            forces = [float(np.linalg.norm(o.net_force)) for o in answer.objects]
        row = {'sim_time_s': self.collision.last_answer_stamp_ns * 1e-9,
               'total_s': answer.total_s, 'interrupted': int(answer.interrupted),
               'contacts': answer.contact_count, 'level_reached': stats['level_reached'],
               'contact_level': stats['contact_level'],
               'root_level': int(stats['root_level']),
               'sphere_tests': stats['sphere_tests']}
        row.update({f'force_{name}_n': f for name, f in zip(self.names, forces)})
        self.rows.append(row)
        strongest = int(np.argmax(forces))
        if forces[strongest] > self.peak_force:
            self.peak_force = forces[strongest]
            self.peak_object = self.names[strongest]
            self.peak = snapshot(self.physics, self.collision, answer, row['sim_time_s'])


def snapshot(physics, collision, answer, sim_time: float) -> Dict[str, object]:
    """Copy the dense meshes and the deepest contact spheres of this moment (for the picture).

    Of the spheres in an active contact only the deepest level of each object's tree is kept
    (an interrupted answer also holds inner spheres, which would hide the surface); the
    snapshot says which level that is (``levels``: per object the level drawn, -1 for none),
    how deep the trees go (``leaf_level``) and whether the answer was interrupted.
    """
    world = physics.world
    meshes = []
    for index, prep in enumerate(world.prepared):
        meshes.append((np.array(world.dense_vertices(index)), prep.dense.faces))
    spheres = []
    levels = []
    leaf_level = -1
    if answer is not None:
        for index, contact in enumerate(answer.objects):
            tree = collision.prepared[index].tree
            keep = np.ones(contact.spheres_used.shape[0], dtype=bool)
            level = -1
            if tree is not None:
                leaf_level = max(leaf_level, int(tree.level.max()))
            if tree is not None and contact.spheres_used.size:
                drawn = tree.level[contact.spheres_used]
                level = int(drawn.max())
                keep = drawn == level
            levels.append(level)
            spheres.append((contact.sphere_centers[keep].copy(),
                            contact.sphere_radii[keep].copy()))
    return {'time': sim_time, 'meshes': meshes, 'spheres': spheres, 'levels': levels,
            'leaf_level': leaf_level,
            'interrupted': bool(answer is not None and answer.interrupted)}


def sphere_label(shot: Dict[str, object], shown: int) -> str:
    """Say truthfully what the red spheres of a snapshot are: how many, which tree level."""
    if shown == 0:
        return 'no contact spheres'
    drawn = sorted({level for level in shot.get('levels', []) if level >= 0})
    leaf = shot.get('leaf_level', -1)
    where = ', '.join(str(level) for level in drawn)
    text = f'{shown} contact spheres at tree level {where} of {leaf}'
    if drawn and max(drawn) == 0:
        text += ' (root spheres)'
    elif drawn and min(drawn) == leaf:
        text += ' (leaves)'
    if shot.get('interrupted'):
        text += ', interrupted answer'
    return text


class _Progress:
    """A plain-text progress bar on stderr: redrawn in place on a terminal, else every 10 %."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.interactive = bool(getattr(self.stream, 'isatty', lambda: False)())
        self._last_time = 0.0
        self._last_tenth = -1

    def show(self, fraction: float, text: str, final: bool = False) -> None:
        fraction = min(max(fraction, 0.0), 1.0)
        now = time.monotonic()
        if self.interactive:
            if not final and now - self._last_time < 0.2:
                return
            start, end = '\r', '\n' if final else ''
        else:
            tenth = int(fraction * 10)
            if not final and (tenth == self._last_tenth or tenth == 10):
                return
            self._last_tenth = tenth
            start, end = '', '\n'
        self._last_time = now
        width = 30
        filled = int(round(width * fraction))
        self.stream.write(f'{start}[{"#" * filled}{"." * (width - filled)}] '
                          f'{100 * fraction:5.1f}% {text}{end}')
        self.stream.flush()


def panel_limits(shot) -> np.ndarray:
    """(2, 3) lower / upper corner of a cube around the objects of a snapshot.

    The objects in contact (those with spheres) when there are any, else every object; the
    spheres never widen it (an interrupted answer's inner spheres can be much larger).
    """
    chosen = [m for m, (c, _) in zip(shot['meshes'], shot['spheres']) if len(c)]
    boxes = [v for v, _ in (chosen or shot['meshes'])]
    low = np.min([v.min(axis=0) for v in boxes], axis=0)
    high = np.max([v.max(axis=0) for v in boxes], axis=0)
    span = 1.05 * float((high - low).max()) or 1.0
    middle = (high + low) / 2.0
    return np.stack([middle - span / 2.0, middle + span / 2.0])


def draw(path: Path, panels, names: List[str], rows=None) -> None:
    """Write a PNG: one 3-D panel per snapshot and a time plot of force and level reached.

    See :func:`demo_figure` for what the picture holds.
    """
    figure = demo_figure(panels, names, rows)
    import matplotlib.pyplot as plt

    figure.savefig(path, dpi=FIGURE_DPI)
    plt.close(figure)


#: Resolution of demo.png (dots per inch).
FIGURE_DPI = 110


def demo_figure(panels, names: List[str], rows=None):
    """Return the demo's matplotlib figure (the caller saves and closes it).

    Dense meshes are grey-blue, contact spheres red at their true radii (the deepest level
    the traversal reached, named in the title, on a line of its own so that a long label
    stays inside its panel); axes have equal aspect and limits from the objects
    (:func:`panel_limits`), and spheres centred outside them are not drawn. rows: the
    recorder's per-query rows (net force per object, level reached) for the time plot.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    colours = ['#8fa8c8', '#c8b48f', '#9fc89a', '#c89ab8', '#a0a0a0']
    columns = len(panels) + (1 if rows else 0)
    figure = plt.figure(figsize=(5.5 * columns, 5.0))
    u, v = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, 17), np.linspace(0.0, np.pi, 9))
    unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
    for column, (title, shot) in enumerate(panels):
        axes = figure.add_subplot(1, columns, column + 1, projection='3d')
        for index, (vertices, faces) in enumerate(shot['meshes']):
            axes.plot_trisurf(vertices[:, 0], vertices[:, 1], vertices[:, 2], triangles=faces,
                              color=colours[index % len(colours)], alpha=0.35, linewidth=0.0,
                              shade=True)
        limits = panel_limits(shot)
        shown = 0
        for centres, radii in shot['spheres']:
            for centre, radius in zip(centres, radii):
                if np.any(centre < limits[0]) or np.any(centre > limits[1]):
                    continue
                x, y, z = (unit * radius) + centre[:, None, None]
                axes.plot_surface(x, y, z, color='red', alpha=0.3, linewidth=0.0)
                shown += 1
        for setter, low, high in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim),
                                     limits[0], limits[1]):
            setter(low, high)
        axes.set_box_aspect((1.0, 1.0, 1.0))
        axes.set_xlabel('x (m)')
        axes.set_ylabel('y (m)')
        axes.set_zlabel('z (m)')
        axes.set_title(f'{title}: t = {shot["time"]:.3f} s\n{sphere_label(shot, shown)}',
                       fontsize=9)
    if rows:
        axes = figure.add_subplot(1, columns, columns)
        t = np.array([row['sim_time_s'] for row in rows])
        for index, name in enumerate(names):
            key = f'force_{name}_n'
            if key in rows[0]:
                axes.plot(t, [row[key] for row in rows], color=colours[index % len(colours)],
                          label=f'|net force| {name}')
        axes.set_xlabel('simulated time (s)')
        axes.set_ylabel('contact force (N)')
        axes.legend(loc='upper left', fontsize=8)
        level = axes.twinx()
        level.step(t, [row['level_reached'] for row in rows], where='post', color='red',
                   alpha=0.6, label='level reached')
        level.set_ylabel('deepest level reached (-1: no overlap)')
        level.legend(loc='upper right', fontsize=8)
        axes.set_title('contact force and traversal depth per query', fontsize=9)
    figure.suptitle(', '.join(names), fontsize=9)
    figure.tight_layout()
    return figure


def _write_csv(path: Path, rows: List[Dict[str, float]]) -> None:
    if not rows:
        path.write_text('')
        return
    keys = list(rows[0])
    lines = [','.join(keys)] + [','.join(repr(row[k]) for k in keys) for row in rows]
    path.write_text('\n'.join(lines) + '\n')


def _check_options(args, scene) -> float:
    duration = scene.duration if args.duration is None else float(args.duration)
    if not (math.isfinite(duration) and 0.0 < duration <= 1e4):
        raise DftcError(f'--duration {args.duration!r}: expected a number of simulated '
                        'seconds in (0, 10000]')
    if args.deadline is not None:
        from dftc_ros.nodes.parameters import DEADLINE

        reason = DEADLINE.check(float(args.deadline))
        if reason:
            raise DftcError(f'--deadline: {reason}')
    return duration


def _prepare_with_progress(scene, cache_dir) -> None:
    """Prepare (or load from the cache) every object, with a progress bar on stderr.

    The nodes then load each object from the cache instead of building it silently (a new
    scene's sphere trees take minutes).
    """
    from dftc_ros.core.world import plan_scene, prepare_scene
    from dftc_ros.nodes.node_support import make_cache

    progress = Progress('dftc demo: prepare')
    prepared = prepare_scene(scene, make_cache(str(cache_dir or '')), plan_scene(scene),
                             progress=progress)
    progress.done(f'{len(prepared)} objects')


def run(args) -> int:
    """Run the demo; return 0 on success (errors raise DftcError)."""
    path = find_scene(args.scene)
    scene = load_scene(path)
    duration = _check_options(args, scene)
    try:
        import rclpy
        from rclpy.context import Context
        from rclpy.parameter import Parameter
    except ImportError as error:
        raise DftcError(f'the demo runs the ROS nodes and needs rclpy ({error}); run '
                        'scripts/setup.sh or source ROS 2 Jazzy') from None
    from dftc_ros.nodes.simulation import Simulation

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    common = [Parameter('scene', value=str(path))]
    if args.cache_dir:
        common.append(Parameter('cache_dir', value=str(args.cache_dir)))
    physics_parameters = common + [Parameter('mode', value='lockstep'),
                                   Parameter('real_time_factor', value=0.0),
                                   Parameter('diagnostics_period', value=1.0)]
    collision_parameters = common + [Parameter('diagnostics_period', value=1.0)]
    if args.deadline is not None:
        collision_parameters.append(Parameter('deadline', value=float(args.deadline)))
    if args.budget_mode is not None:
        collision_parameters.append(Parameter('budget_mode', value=args.budget_mode))
    _prepare_with_progress(scene, args.cache_dir)
    context = Context()
    rclpy.init(context=context, args=[])
    simulation = None
    try:
        print(f'dftc demo: scene {scene.name} ({path}), {duration:g} s simulated; starting the '
              'nodes (preparing and warming up)...', file=sys.stderr)
        simulation = Simulation(context, physics_parameters, collision_parameters)
        physics, collision = simulation.physics, simulation.collision
        recorder = _Recorder(physics, collision)
        steps_wanted = int(round(duration / scene.time_step))
        progress = _Progress()
        started = last_change = time.monotonic()
        last_step = physics.world.step_index
        while physics.world.step_index < steps_wanted:
            simulation.spin_once(timeout_sec=0.1)
            recorder.poll()
            now = time.monotonic()
            if physics.world.step_index != last_step:
                last_step, last_change = physics.world.step_index, now
            elif now - last_change > STALL_TIMEOUT_S:
                raise DftcError(f'no simulation progress for {STALL_TIMEOUT_S:g} s at step '
                                f'{last_step}')
            progress.show(last_step / steps_wanted,
                          f'{physics.world.time:.3f} / {duration:g} s simulated, '
                          f'{collision.counters["queries"]} queries')
        wall = time.monotonic() - started
        progress.show(1.0, f'{physics.world.time:.3f} / {duration:g} s simulated in '
                      f'{wall:.1f} s', final=True)
        final = snapshot(physics, collision, collision.last_answer, physics.world.time)
        summary = summarize(scene, physics, collision, recorder, wall)
        print(summary)
        panels = [('final state', final)]
        if recorder.peak is not None:
            panels.insert(0, (f'peak contact ({recorder.peak_force:.3g} N)', recorder.peak))
        draw(out / 'demo.png', panels, [spec.name for spec in scene.objects], recorder.rows)
        _write_csv(out / 'cycles.csv', recorder.rows)
        (out / 'summary.txt').write_text(summary + '\n')
        print(f'wrote {out / "demo.png"}, {out / "cycles.csv"} and {out / "summary.txt"}')
    finally:
        if simulation is not None:
            simulation.close()
        rclpy.try_shutdown(context=context)
    return 0


def summarize(scene, physics, collision, recorder, wall_s: float) -> str:
    """Return the demo's summary lines (steps, speed, deadline, contacts, peak force)."""
    steps = physics.world.step_index
    queries = collision.counters['queries']
    params = collision.params
    lines = [f'scene {scene.name}: {steps} steps ({physics.world.time:.3f} s simulated) in '
             f'{wall_s:.2f} s wall: real-time factor {physics.world.time / wall_s:.3f}']
    times = np.array([row['total_s'] for row in recorder.rows]) if recorder.rows else None
    if params['budget_mode'] == 'wall':
        met = 100.0 * collision.counters['deadline_met'] / queries if queries else 100.0
        budget = f'deadline {params["deadline"] * 1e3:g} ms, met in {met:.1f} % of queries'
        margin = collision.world.deadline_margin
        if margin.peak > 0.0:   # late queries made it hold part of the deadline back
            budget += (f', {100.0 * margin.share:.0f} % of it held back at the end against '
                       f'late queries (at most {100.0 * margin.peak:.0f} %)')
    else:
        budget = f'{params["test_budget"]} sphere tests per query (deadline not used)'
    line = f'collision: {queries} queries, {budget}'
    if times is not None and times.size:
        line += (f' (query time p50 {np.percentile(times, 50) * 1e3:.3f} ms, '
                 f'p99 {np.percentile(times, 99) * 1e3:.3f} ms)')
    lines.append(line)
    counters = collision.world.counters
    lines.append(f'traversal: interrupted in {counters.interrupted} queries, '
                 f'{counters.root_level} answers from root spheres only, response skipped '
                 f'{counters.response_skipped_rows} rows for time, every row of '
                 f'{counters.stalled} stalled answers, cost reserves relearned '
                 f'{counters.reserve_resets} times; broad '
                 f'phase ruled out {counters.pairs_ruled_out} of {counters.pairs_considered} '
                 'pair checks')
    touching = [row for row in recorder.rows if row['contacts'] > 0]
    if touching:
        most = max(row['contacts'] for row in touching)
        lines.append(f'contacts: in {len(touching)} queries (from t = '
                     f'{touching[0]["sim_time_s"]:.3f} s to {touching[-1]["sim_time_s"]:.3f} s),'
                     f' up to {most} sphere pairs; peak net force {recorder.peak_force:.3g} N '
                     f'on {recorder.peak_object} at t = {recorder.peak["time"]:.3f} s')
    else:
        lines.append('contacts: none')
    for warning in getattr(collision.world, 'warnings', ()):
        lines.append(f'contact warning: {warning}')
    if queries and counters.stalled > 0.01 * queries:
        held = physics.counters['stalled_forces_held']
        lines.append(
            f'collision warning: {counters.stalled} of {queries} answers stalled (no time '
            f'left for their response): {held} steps held the forces before them, the others '
            'applied 0 N (a contact lets go); a longer deadline (or a quieter machine) avoids it')
    counters = physics.world.counters
    lines.append('physics: FEM steps ' + ', '.join(
        f'{o.name} {counters.fem_steps[o.index]}' for o in physics.objects)
        + '; ' + physics_problems(counters, [o.name for o in physics.objects])
        + f'; lockstep timeouts {physics.counters["lockstep_timeouts"]}'
        + f'; steps holding forces over a stalled answer '
        f'{physics.counters["stalled_forces_held"]}')
    return '\n'.join(lines)


def physics_problems(counters, names: List[str]) -> str:
    """Return 'blow-ups B, refused steps R, adapted steps A' with the objects they hit.

    counters: core.world.PhysicsCounters (per-object lists in scene order).
    """
    parts = []
    for label, values in (('blow-ups', counters.blowups),
                          ('refused steps', counters.refused_steps),
                          ('adapted steps', counters.adapted_steps)):
        text = f'{label} {sum(values)}'
        hit = [f'{names[i]} {v}' for i, v in enumerate(values) if v]
        if hit:
            text += ' (' + ', '.join(hit) + ')'
        parts.append(text)
    return ', '.join(parts)
