"""Shared helpers of the collision reports (``error-vs-time`` and ``table1``).

* :func:`resolve_scenes`: shipped scene names (or YAML paths) to validated scenes, leaving out
  (and saying why) the scenes whose model files are absent, e.g. the shared bunny and dragon.
* :class:`DenseFollower`: every object's dense vertices from its coarse state, steered the
  way the physics steers them (rigid links or barycentric for deformable bodies, the fitted
  pose for the others), and the coarse vertices each dense vertex follows.
* :class:`GroundTruth`: exact contact of the dense meshes of every collision pair in a
  state (:mod:`dftc_ros.core.collision.exact_contact`), mapped onto coarse vertices.
* :func:`record_run`: run a scene closed loop with the *exhaustive* collision answer (so the
  trajectory does not depend on the machine), keep every contact state (the exhaustive sphere
  answer has an active contact or the dense meshes touch) and select a given number of them
  from shallow to deep (evenly spaced ranks of the dense penetration depth).
* :func:`reference_answer`, :func:`compare`, :func:`aggregate`: the exhaustive answer of a
  recorded state, one query's errors against it and against the dense truth, and the columns
  that summarise many queries.
"""

from dataclasses import dataclass
import os
from pathlib import Path
import time
from typing import Callable, Dict, List, NamedTuple, Optional, Sequence, Tuple

from dftc_ros.core.coarse.steering import (bind_barycentric, bind_rigid_links, steer_embedded,
                                           steer_rigid_links)
from dftc_ros.core.collision.exact_contact import ClosedSurface, coarse_contact_mask, dense_contact
from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.errors import DftcError
from dftc_ros.core.prepare import PreparedCache, PreparedObject
from dftc_ros.core.scene import find_scene, load_scene, Scene
from dftc_ros.core.world import CollisionAnswer, CollisionWorld, fit_rigid_pose, Simulation
import numpy as np
import scipy.spatial

ALL_SCENES = ('default', 'bunny_bunny', 'dragon_dragon', 'bunny_dragon')
# Clocks of the deadlines: 'wall' is what a caller gets (preemption by other processes
# included); 'cpu' is this thread's CPU time (what a quiet machine would give).
CLOCKS = {'wall': time.perf_counter, 'cpu': time.thread_time}


# ------------------------------------------------------------------------------- scenes

def resolve_scenes(names: Sequence[str], meshes: Optional[str] = None
                   ) -> Tuple[List[Scene], List[str]]:
    """Load the scenes ``names`` (shipped names or YAML paths); skip those missing models.

    meshes: folder of the shared models; sets ``DFTC_MESH_DIR`` (which the shipped
    bunny/dragon scenes read) for this process. Returns (scenes, skipped) where skipped holds
    one line per left-out scene naming the missing file.
    """
    if meshes:
        os.environ['DFTC_MESH_DIR'] = str(Path(meshes).expanduser().resolve())
    scenes, skipped = [], []
    for name in names:
        scene = load_scene(find_scene(name))
        missing = [spec.mesh for spec in scene.objects
                   if spec.mesh is not None and not Path(spec.mesh).is_file()]
        if missing:
            skipped.append(f'{scene.name}: model file {missing[0]} not found (pass --meshes '
                           'DIR or set DFTC_MESH_DIR to the folder of the shared models)')
            continue
        scenes.append(scene)
    return scenes, skipped


def split_list(text: str, convert: Callable = str, what: str = 'value') -> list:
    """Parse a comma-separated option; errors name the bad item."""
    items = [item.strip() for item in str(text).split(',') if item.strip()]
    out = []
    for item in items:
        try:
            out.append(convert(item))
        except ValueError:
            raise DftcError(f'{what} {item!r} is not valid') from None
    if not out:
        raise DftcError(f'no {what} given')
    return out


def machine_load() -> str:
    """One line on the machine load (the timings are only comparable on a quiet machine)."""
    load = os.getloadavg() if hasattr(os, 'getloadavg') else (float('nan'),) * 3
    return (f'load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min) '
            f'on {os.cpu_count()} cores')


# ------------------------------------------------------------------------ dense steering

class DenseFollower:
    """Dense vertex positions of scene objects from their coarse states.

    scene, prepared: the scene and its PreparedObject list (scene order). objects: scene
    indices to follow. ``owners[o]``: (N_o, k) int -- the coarse vertices that dense vertex
    follows (the rigid-link triple, the embedding tet, or the nearest coarse vertex of a
    body that moves rigidly).
    """

    def __init__(self, scene: Scene, prepared: Sequence[PreparedObject],
                 objects: Sequence[int]):
        self.prepared = list(prepared)
        self.objects = list(objects)
        self._binding: Dict[int, Tuple[str, object]] = {}
        self.owners: Dict[int, np.ndarray] = {}
        for obj in self.objects:
            spec = scene.objects[obj]
            prep = self.prepared[obj]
            dense, coarse = prep.dense.vertices, prep.coarse.vertices
            if spec.kind == 'deformable' and spec.steering == 'barycentric':
                embedding = bind_barycentric(dense, coarse, prep.coarse.tets, source=prep.name)
                self._binding[obj] = ('barycentric', embedding)
                self.owners[obj] = embedding.tets[embedding.tet_ids]
            elif spec.kind == 'deformable':
                links = bind_rigid_links(dense, coarse, prep.coarse.surface_vertices,
                                         source=prep.name)
                self._binding[obj] = ('rigid_links', links)
                self.owners[obj] = links.triples[links.vertex_triple]
            else:
                _, nearest = scipy.spatial.cKDTree(coarse).query(dense)
                self._binding[obj] = ('pose', None)
                self.owners[obj] = np.asarray(nearest, dtype=np.int64).reshape(-1, 1)

    def dense(self, obj: int, coarse_positions: np.ndarray) -> np.ndarray:
        """(N_o, 3) float64 world dense vertices, metres, of object ``obj``.

        coarse_positions: (M_o, 3) float64 world coarse vertices, metres.
        """
        kind, binding = self._binding[obj]
        if kind == 'barycentric':
            return steer_embedded(binding, coarse_positions)
        if kind == 'rigid_links':
            return steer_rigid_links(binding, coarse_positions)[0]
        prep = self.prepared[obj]
        rotation, origin = fit_rigid_pose(prep.coarse.vertices, coarse_positions)
        return prep.dense.vertices @ rotation.T + origin


class StateTruth(NamedTuple):
    """Exact dense contact of one state, over every collision pair.

    touching: per scene object (M_o,) bool -- coarse vertices bound to a dense vertex in
        contact (penetrating, or on an intersecting triangle); all False for objects
        without a sphere tree.
    dense_touching: per followed object (scene index -> (N_o,) bool) -- the dense vertices
        in contact.
    dense_depth: deepest dense vertex penetration of any pair, metres.
    triangle_pairs: intersecting dense triangle pairs, all pairs together.
    in_contact: any pair touches.
    """

    touching: List[np.ndarray]
    dense_touching: Dict[int, np.ndarray]
    dense_depth: float
    triangle_pairs: int
    in_contact: bool


class GroundTruth:
    """Exact contact of the dense meshes of the collision pairs (scene indices, i < j)."""

    def __init__(self, scene: Scene, prepared: Sequence[PreparedObject],
                 pairs: Sequence[Tuple[int, int]]):
        self.pairs = [tuple(p) for p in pairs]
        self.objects = sorted({o for pair in self.pairs for o in pair})
        self.counts = [p.coarse.vertices.shape[0] for p in prepared]
        self.follower = DenseFollower(scene, prepared, self.objects)
        self.surfaces = {o: ClosedSurface(prepared[o].dense.vertices, prepared[o].dense.faces,
                                          prepared[o].name) for o in self.objects}

    def dense_vertices(self, positions: Sequence[np.ndarray]) -> Dict[int, np.ndarray]:
        """Dense vertices (N_o, 3) metres of the followed objects for coarse ``positions``."""
        return {o: self.follower.dense(o, positions[o]) for o in self.objects}

    def evaluate(self, positions: Sequence[np.ndarray]) -> StateTruth:
        """Exact contact for per-object coarse positions (scene order, (M_o, 3) metres)."""
        for obj, dense in self.dense_vertices(positions).items():
            self.surfaces[obj].update(dense)
        touching_dense = {o: np.zeros(self.surfaces[o].vertices.shape[0], dtype=bool)
                          for o in self.objects}
        depth = 0.0
        triangles = 0
        for a, b in self.pairs:
            contact = dense_contact(self.surfaces[a], self.surfaces[b])
            touching_dense[a] |= contact.touching_a
            touching_dense[b] |= contact.touching_b
            depth = max(depth, contact.max_depth)
            triangles += int(contact.triangle_pairs.shape[0])
        touching = [np.zeros(count, dtype=bool) for count in self.counts]
        for obj in self.objects:
            touching[obj] = coarse_contact_mask(touching_dense[obj], self.follower.owners[obj],
                                                self.counts[obj])
        in_contact = triangles > 0 or depth > 0.0
        return StateTruth(touching, touching_dense, float(depth), triangles, bool(in_contact))


# ------------------------------------------------------------------------------ recording

@dataclass
class RecordedState:
    """One recorded contact state (the state a collision query answered, before the step).

    step: cycle index; time: simulated seconds. positions / velocities: per object (scene
    order) (M_o, 3) float64 world coarse vertices, metres and m/s. truth: the exact dense
    contact. sphere_depth: deepest leaf sphere overlap of the exhaustive answer, metres.
    exhaustive_tests: sphere tests of the complete traversal. dense_cover: per followed
    object the :class:`DenseCover` of its dense vertices in this state (selected states).
    """

    step: int
    time: float
    positions: List[np.ndarray]
    velocities: List[np.ndarray]
    truth: StateTruth
    sphere_depth: float
    exhaustive_tests: int
    dense_cover: Optional[Dict[int, 'DenseCover']] = None


@dataclass
class Recording:
    """A closed-loop run of one scene and the contact states selected from it.

    cycles: cycles run; contact_cycles: cycles kept as candidates (sphere or dense contact);
    states: the selected ones, shallow to deep; first_contact / last_contact: cycle indices
    (-1 without contact); seconds: wall time of the run (with the ground truth).
    """

    scene: Scene
    simulation: Simulation
    truth: GroundTruth
    states: List[RecordedState]
    cycles: int
    contact_cycles: int
    first_contact: int
    last_contact: int
    seconds: float


def shallow_to_deep(candidates: Sequence[RecordedState], count: int) -> List[RecordedState]:
    """Pick ``count`` states at evenly spaced ranks of (dense depth, sphere depth)."""
    ranked = sorted(candidates, key=lambda s: (s.truth.dense_depth, s.sphere_depth, s.step))
    if len(ranked) <= count:
        return ranked
    picks = np.unique(np.round(np.linspace(0, len(ranked) - 1, count)).astype(int))
    return [ranked[i] for i in picks]


def record_run(scene: Scene, prepared: Optional[Sequence[PreparedObject]] = None,
               cache: Optional[PreparedCache] = None, max_cycles: Optional[int] = None,
               states: int = 40, settle: int = 100,
               progress: Callable[[str], None] = print) -> Recording:
    """Run ``scene`` closed loop (exhaustive answers) and record its contact states.

    max_cycles: cycles at most (default: the scene's duration). The run stops ``settle``
    cycles after the last contact. states: how many contact states to keep (shallow to deep).
    Raises DftcError when no state has an exhaustive sphere contact (nothing to compare).
    """
    started = time.perf_counter()
    simulation = Simulation(scene, prepared, cache)
    simulation.warm_up()
    truth = GroundTruth(scene, simulation.prepared, simulation.plan.pairs)
    if max_cycles is None:
        max_cycles = int(round(scene.duration / scene.time_step))
    cycles = max_cycles
    budget = Budget.exhaustive()
    candidates: List[RecordedState] = []
    first = last = -1
    ran = 0
    for step in range(max(int(cycles), 1)):
        positions, velocities = simulation.physics.coarse_states()
        time_s = simulation.physics.time
        report = simulation.cycle(budget)
        ran += 1
        answer = report.answer
        state_truth = truth.evaluate(positions)
        sphere_depth = float(answer.response.depth.max()) if answer.contact_count else 0.0
        if answer.contact_count or state_truth.in_contact:
            tests = 0 if answer.traversal is None else int(answer.traversal.tests)
            candidates.append(RecordedState(step, time_s, positions, velocities, state_truth,
                                            sphere_depth, tests))
            first = step if first < 0 else first
            last = step
        elif last >= 0 and step - last >= settle:
            break
    selected = shallow_to_deep(candidates, states)
    for state in selected:
        state.dense_cover = {o: DenseCover(v)
                             for o, v in truth.dense_vertices(state.positions).items()}
    if not any(s.sphere_depth > 0.0 for s in selected):
        raise DftcError(f'{scene.name}: no recorded state has an exhaustive sphere contact in '
                        f'{ran} cycles (dense contact in {len(candidates)}): nothing to compare '
                        'the interrupted answers with; run more cycles or check the scene')
    seconds = time.perf_counter() - started
    progress(f'{scene.name}: {ran} cycles recorded in {seconds:.1f} s, contact in cycles '
             f'{first}..{last} ({len(candidates)} contact states), {len(selected)} kept, '
             f'dense depth {selected[0].truth.dense_depth * 1e3:.2f}..'
             f'{selected[-1].truth.dense_depth * 1e3:.2f} mm')
    return Recording(scene, simulation, truth, selected, ran, len(candidates), first, last,
                     seconds)


# -------------------------------------------------------------------------------- metrics

class Reference(NamedTuple):
    """The exhaustive answer of a state.

    forces: (M, 3) float64 N, stacked over every scene object; net_force: (N, 3) float64 N
    per object; tests: sphere tests of the complete traversal.
    """

    forces: np.ndarray
    net_force: np.ndarray
    tests: int


def stacked_forces(answer: CollisionAnswer) -> Tuple[np.ndarray, np.ndarray]:
    """Return (per-coarse-vertex forces (M, 3), net forces (N, 3)) of every object, N."""
    return (np.concatenate([o.forces for o in answer.objects]),
            np.stack([o.net_force for o in answer.objects]))


def reference_answer(world: CollisionWorld, state: RecordedState) -> Reference:
    """Exhaustive answer of ``state`` on ``world``."""
    answer = world.answer(state.positions, state.velocities, Budget.exhaustive())
    forces, net = stacked_forces(answer)
    tests = 0 if answer.traversal is None else int(answer.traversal.tests)
    return Reference(forces, net, tests)


class Outcome(NamedTuple):
    """One query against its references (all floats are finite).

    force_error / force_norm: L2 norm of (forces - exhaustive) and of the exhaustive forces
    over every coarse vertex, N; net_error / net_norm: the same for the per-object net
    forces. hits, truth, claimed: coarse vertices in contact in both / in the dense truth /
    in the answer (those that received a force). dense_hits, dense_truth, dense_claimed: the
    same for dense vertices (claimed: inside a sphere of its object used by an active
    contact). update_s, broadphase_s, traversal_s, response_s: the query's phases, seconds.
    sphere_depth, dense_depth: deepest sphere overlap used by the response and
    deepest dense penetration, metres. elapsed_s, overshoot_s: the whole query's time and how
    far past its deadline (0 without one). tests, pairlist, collisionlist, level (deepest
    overlapping level, -1 for none), interrupted: the traversal's statistics.
    """

    force_error: float
    force_norm: float
    net_error: float
    net_norm: float
    hits: int
    truth: int
    claimed: int
    dense_hits: int
    dense_truth: int
    dense_claimed: int
    sphere_depth: float
    dense_depth: float
    elapsed_s: float
    overshoot_s: float
    tests: int
    pairlist: int
    collisionlist: int
    level: int
    interrupted: bool
    update_s: float
    broadphase_s: float
    traversal_s: float
    response_s: float


class DenseCover:
    """Which dense vertices of one object, in one state, lie inside given spheres.

    vertices: (N, 3) float64, metres. The vertices inside each sphere are found once (KD-tree)
    and kept, keyed by the sphere's index, centre and radius: replays of a state ask about the
    same spheres again and again.
    """

    def __init__(self, vertices: np.ndarray):
        self.count = int(vertices.shape[0])
        self.tree = scipy.spatial.cKDTree(vertices)
        self._inside: Dict[tuple, np.ndarray] = {}

    def claimed(self, spheres: np.ndarray, centers: np.ndarray,
                radii: np.ndarray) -> np.ndarray:
        """(N,) bool: vertices inside any sphere (indices (U,), centres (U, 3), radii (U,) m)."""
        mask = np.zeros(self.count, dtype=bool)
        for sphere, center, radius in zip(spheres.tolist(), centers.tolist(), radii.tolist()):
            key = (sphere, radius, *center)
            inside = self._inside.get(key)
            if inside is None:
                inside = np.asarray(self.tree.query_ball_point(center, radius), dtype=np.int64)
                self._inside[key] = inside
            mask[inside] = True
        return mask


def compare(answer: CollisionAnswer, reference: Reference, state: RecordedState) -> Outcome:
    """Score one query on ``state``: against its exhaustive answer and its dense truth."""
    truth = state.truth
    forces, net = stacked_forces(answer)
    hits = found = claimed = 0
    for obj, contact in enumerate(answer.objects):
        predicted = np.zeros(truth.touching[obj].shape[0], dtype=bool)
        predicted[contact.contact_vertices] = True
        hits += int(np.count_nonzero(predicted & truth.touching[obj]))
        found += int(np.count_nonzero(truth.touching[obj]))
        claimed += int(np.count_nonzero(predicted))
    dense_hits = dense_found = dense_claimed = 0
    for obj, cover in (state.dense_cover or {}).items():
        contact = answer.objects[obj]
        predicted = cover.claimed(contact.spheres_used, contact.sphere_centers,
                                  contact.sphere_radii)
        touching = truth.dense_touching[obj]
        dense_hits += int(np.count_nonzero(predicted & touching))
        dense_found += int(np.count_nonzero(touching))
        dense_claimed += int(np.count_nonzero(predicted))
    stats = answer.statistics()
    sphere_depth = float(answer.response.depth.max()) if answer.contact_count else 0.0
    return Outcome(
        force_error=float(np.linalg.norm(forces - reference.forces)),
        force_norm=float(np.linalg.norm(reference.forces)),
        net_error=float(np.linalg.norm(net - reference.net_force)),
        net_norm=float(np.linalg.norm(reference.net_force)),
        hits=hits, truth=found, claimed=claimed, dense_hits=dense_hits,
        dense_truth=dense_found, dense_claimed=dense_claimed, sphere_depth=sphere_depth,
        dense_depth=truth.dense_depth, elapsed_s=float(answer.total_s),
        overshoot_s=float(answer.overshoot_s), tests=int(stats['sphere_tests']),
        pairlist=int(stats['pairlist']), collisionlist=int(stats['collisionlist']),
        level=int(stats['level_reached']), interrupted=bool(answer.interrupted),
        update_s=float(answer.update_s), broadphase_s=float(answer.broadphase_s),
        traversal_s=float(answer.traversal_s), response_s=float(answer.response_s))


def _ratio(numerator: float, denominator: float, what: str) -> float:
    if denominator > 0.0:
        return numerator / denominator
    if numerator == 0.0:
        return 0.0
    raise DftcError(f'{what}: the reference is zero in every query but the answer is not; '
                    'the relative error is undefined')


def aggregate(outcomes: Sequence[Outcome]) -> Dict[str, float]:
    """Summarise queries into the report columns (see doc/reports.md).

    force_error_rel / net_force_error_rel: relative L2 error of all queries' stacked forces,
    sqrt(sum |dF|^2) / sqrt(sum |F_exhaustive|^2); force_error_rel_median: median of the
    per-state relative errors (states with an exhaustive force). contact_recall / precision
    (coarse vertices) and dense_recall / precision (dense vertices): micro-averaged over the
    queries (1.0 when nothing is to be found / nothing is claimed). *_p50_s: median phases.
    max_penetration_error: mean |sphere depth - dense depth|, metres; max_penetration_bias:
    its signed mean.
    """
    if not outcomes:
        raise DftcError('aggregate: no queries')
    column = {name: np.array([getattr(o, name) for o in outcomes], dtype=np.float64)
              for name in Outcome._fields}
    elapsed = column['elapsed_s']
    has_force = column['force_norm'] > 0.0
    per_state = column['force_error'][has_force] / column['force_norm'][has_force]
    hits, truth, claimed = (float(column[k].sum()) for k in ('hits', 'truth', 'claimed'))
    dense_hits, dense_truth, dense_claimed = (
        float(column[k].sum()) for k in ('dense_hits', 'dense_truth', 'dense_claimed'))
    gap = column['sphere_depth'] - column['dense_depth']
    return {
        'queries': len(outcomes),
        'elapsed_p50_s': float(np.percentile(elapsed, 50)),
        'elapsed_p99_s': float(np.percentile(elapsed, 99)),
        'overshoot_p50_s': float(np.percentile(column['overshoot_s'], 50)),
        'overshoot_p99_s': float(np.percentile(column['overshoot_s'], 99)),
        'missed_fraction': float(np.mean(column['overshoot_s'] > 0.0)),
        'update_p50_s': float(np.median(column['update_s'])),
        'broadphase_p50_s': float(np.median(column['broadphase_s'])),
        'traversal_p50_s': float(np.median(column['traversal_s'])),
        'response_p50_s': float(np.median(column['response_s'])),
        'sphere_tests': float(column['tests'].mean()),
        'pairlist': float(column['pairlist'].mean()),
        'collisionlist': float(column['collisionlist'].mean()),
        'level_reached': float(column['level'].mean()),
        'interrupted_fraction': float(column['interrupted'].mean()),
        'no_test_fraction': float(np.mean(column['tests'] == 0.0)),
        'force_error_rel': _ratio(float(np.sqrt(np.sum(column['force_error'] ** 2))),
                                  float(np.sqrt(np.sum(column['force_norm'] ** 2))),
                                  'force_error_rel'),
        'force_error_rel_median': float(np.median(per_state)) if per_state.size else 0.0,
        'net_force_error_rel': _ratio(float(np.sqrt(np.sum(column['net_error'] ** 2))),
                                      float(np.sqrt(np.sum(column['net_norm'] ** 2))),
                                      'net_force_error_rel'),
        'contact_recall': hits / truth if truth else 1.0,
        'contact_precision': hits / claimed if claimed else 1.0,
        'dense_recall': dense_hits / dense_truth if dense_truth else 1.0,
        'dense_precision': dense_hits / dense_claimed if dense_claimed else 1.0,
        'max_penetration_error': float(np.mean(np.abs(gap))),
        'max_penetration_bias': float(np.mean(gap)),
    }


# ---------------------------------------------------------------------------------- files

def format_value(value) -> str:
    """CSV/markdown text of a value: floats with 6 significant digits."""
    if isinstance(value, (bool, np.bool_)):
        return 'yes' if value else 'no'
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            raise DftcError(f'refusing to write a non-finite value {value!r}')
        return f'{float(value):.6g}'
    return str(value)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Dict]) -> None:
    """Write ``rows`` (dicts holding every column) as CSV with the given column order."""
    import csv

    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([format_value(row[c]) for c in columns])


def markdown_table(header: Sequence[str], rows: Sequence[Sequence]) -> List[str]:
    """Return the lines of a markdown table (cells formatted with :func:`format_value`)."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for row in rows:
        lines.append('| ' + ' | '.join(format_value(v) for v in row) + ' |')
    return lines


def microseconds(seconds: float) -> str:
    """Seconds as a short microsecond text ('12.3 us')."""
    return f'{seconds * 1e6:.1f} us'
