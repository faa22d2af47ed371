"""``dftc bench collision``: speed of the time-critical collision pipeline, side by side.

Uses the Stanford bunny and dragon with the original toolkit's sphere trees (8-ary, depth 3:
``NAME-5000.obj`` / ``NAME-5000.sph``; the dragon scaled to 0.2 m like the scenes), the
second object turned 180 degrees about z and pushed into the first along x until the dense
surfaces interpenetrate by a given depth. Measured in one run:

1. complete (leaf-level, uninterrupted) answer per scene and depth: median of the whole
   ``Traverser.run`` call and of the kernel alone, sphere tests, COLLISIONLIST, peak PAIRLIST,
   sphere tests per second of the kernel, and the penalty response;
2. deadline overshoot: a crowd of bunnies and dragons (many pairs, one global FIFO) run under
   wall-clock deadlines, p50 / p99 / max of the time past each deadline;
3. per cycle on deforming meshes (a smooth squash-and-bend field moving both objects in and
   out of contact): sphere update + traversal + response, against python-fcl rebuilding its
   BVHs of the same deforming dense meshes every frame and colliding them with all contacts,
   and against our own exact dense contact (BVH refit + triangle pairs + penetration depths);
4. whole-query overshoot on every shipped scene (``--scenes``, the crowd included): contact
   states recorded closed loop with exhaustive answers, then the whole query (update, broad
   phase, traversal, response) answered under each deadline on the wall clock and on the
   thread's CPU clock; written to ``DIR/overshoot.csv`` with ``--out DIR``; the late queries
   are split into those a stage taking longer than typical explains (a stall) and the
   structural rest (:mod:`dftc_ros.bench.late_queries`).

The trees are read with :mod:`dftc_ros.core.spheretree.sph_format`. The sphere update here is
the paper's heuristic (centre += mean displacement of V_i, radius *= largest distance ratio),
with V_i the 4 closest simplified-surface vertices of each sphere.
"""

import json
import os
from pathlib import Path
import time
from typing import List

from dftc_ros.bench._states import CLOCKS, contact_states, write_csv
from dftc_ros.bench.late_queries import describe, explain_late, staged_queries
from dftc_ros.bench.platform_stalls import hit_probability, platform_stalls
from dftc_ros.core.coarse.coarse import CoarseParams, simplify_surface
from dftc_ros.core.collision.exact_contact import (ClosedSurface, dense_contact,
                                                   intersecting_triangles)
from dftc_ros.core.collision.response import penalty_response
from dftc_ros.core.collision.traversal import Budget, Traverser, TreeSet
from dftc_ros.core.errors import DftcError
from dftc_ros.core.mesh.mesh_io import load_mesh, shared_mesh_folder
from dftc_ros.core.spheretree.layout import with_associations
from dftc_ros.core.spheretree.sph_format import read_sph, sph_to_tree
from dftc_ros.core.world import Simulation
from numba import njit
import numpy as np

DESCRIPTION = ('Sphere-tree collision: tests/s, complete-answer time, deadline overshoot '
               '(also of whole queries per scene: overshoot.csv), cycle cost against '
               'python-fcl.')

MODELS = {'bunny': 1.0, 'dragon': 0.2}      # scale of each model, as in the scene files
SCENES = (('bunny', 'bunny'), ('dragon', 'dragon'), ('bunny', 'dragon'))
DEPTHS = (0.02, 0.05, 0.10)                 # push past first contact, of the smaller extent
STIFFNESS = 400.0                           # N/m, the scenes' contact stiffness
VERTICES_PER_SPHERE = 4
OVERSHOOT_SCENES = ('default', 'tool_press', 'bunny_bunny', 'dragon_dragon', 'bunny_dragon',
                    'crowd')
OVERSHOOT_COLUMNS = ('scene', 'clock', 'deadline_s', 'overshoot_p50_s', 'overshoot_p99_s',
                     'overshoot_max_s', 'interrupted_fraction')


def add_arguments(parser) -> None:
    parser.add_argument('--meshes', default=None,
                        help='folder with bunny-5000.obj/.sph and dragon-5000.obj/.sph '
                             '(default: $DFTC_MESH_DIR, else ../shared/meshes beside the '
                             'repository)')
    parser.add_argument('--size', default='5000', choices=('1500', '5000'),
                        help='which model files (triangle count) to use')
    parser.add_argument('--repeats', type=int, default=200,
                        help='timed runs per measurement (medians and percentiles)')
    parser.add_argument('--frames', type=int, default=40, help='deforming frames per scene')
    parser.add_argument('--deadlines', default='1e-5,3e-5,1e-4,3e-4,1e-3,3e-3',
                        help='comma-separated wall-clock deadlines, seconds')
    parser.add_argument('--no-fcl', action='store_true', help='skip python-fcl')
    parser.add_argument('--json', default=None, help='also write every figure to this file')
    parser.add_argument('--out', default=None,
                        help='folder for overshoot.csv (part 4, whole queries per scene)')
    parser.add_argument('--scenes', default=','.join(OVERSHOOT_SCENES),
                        help='scenes of part 4 (shipped names or YAML paths; scenes whose '
                             'model files are missing are skipped and said so)')
    parser.add_argument('--query-deadlines', default='1e-4,3e-4,1e-3,3e-3',
                        help='comma-separated deadlines of part 4, seconds')
    parser.add_argument('--only-overshoot', action='store_true',
                        help='run part 4 only (no model files needed for procedural scenes)')


# --------------------------------------------------------------------------------------------
# Models.

class Body:
    """One model in world coordinates: dense surface, coarse vertices, sphere tree (rest)."""

    def __init__(self, folder: Path, model: str, size: str, turn: bool, shift: np.ndarray):
        scale = MODELS[model]
        dense = load_mesh(folder / f'{model}-{size}.obj', scale)
        coarse, _, _ = simplify_surface(dense, CoarseParams())
        toolkit = sph_to_tree(read_sph(folder / f'{model}-{size}.sph'))
        rotation = np.diag([-1.0, -1.0, 1.0]) if turn else np.eye(3)
        self.name = model
        self.faces = np.ascontiguousarray(dense.faces, dtype=np.int32)
        self.dense = dense.vertices @ rotation.T + shift
        self.coarse = coarse @ rotation.T + shift
        centers = (toolkit.rest_centers * scale) @ rotation.T + shift
        assoc = [np.argsort(np.linalg.norm(self.coarse - c, axis=1))[:VERTICES_PER_SPHERE]
                 for c in centers]
        self.tree = with_associations(
            toolkit._replace(rest_centers=np.ascontiguousarray(centers),
                             rest_radii=toolkit.rest_radii * scale), assoc, self.coarse)
        self.extent = float(np.ptp(self.dense, axis=0).max())

    def moved(self, offset: np.ndarray) -> 'Body':
        other = object.__new__(Body)
        other.__dict__.update(self.__dict__)
        other.dense = self.dense + offset
        other.coarse = self.coarse + offset
        other.tree = self.tree._replace(rest_centers=self.tree.rest_centers + offset)
        return other


def place(first: Body, second: Body, push: float) -> float:
    """Return the x shift of ``second`` that pushes it ``push`` metres past first contact.

    First contact (coming from +x) is found by bisection on the exact dense contact.
    """
    surface_a = ClosedSurface(first.dense, first.faces, first.name)
    surface_b = ClosedSurface(second.dense, second.faces, second.name)
    low, high = 0.0, first.extent + second.extent
    surface_b.update(second.dense + [low, 0.0, 0.0])
    if not dense_contact(surface_a, surface_b).in_contact:
        raise DftcError(f'{first.name} and {second.name} do not touch when centred')
    for _ in range(40):
        middle = 0.5 * (low + high)
        surface_b.update(second.dense + [middle, 0.0, 0.0])
        if dense_contact(surface_a, surface_b).in_contact:
            low = middle
        else:
            high = middle
    return high - push


def dense_depth(first: Body, second: Body) -> float:
    """Deepest dense vertex penetration of the two bodies, metres."""
    return dense_contact(ClosedSurface(first.dense, first.faces),
                         ClosedSurface(second.dense, second.faces)).max_depth


@njit(cache=True, nogil=True)
def heuristic_update(rest_centers, rest_radii, assoc_start, assoc_vertices, rest_distance,
                     rest_coarse, coarse, centers, radii):
    """Paper Sec. 4.4: centre += mean displacement of V_i; radius *= max distance ratio.

    rest_centers (S, 3), rest_radii (S,), metres; assoc_*: the tree's V_i (CSR);
    rest_coarse, coarse: (M, 3) metres; centers (S, 3), radii (S,): outputs, metres.
    """
    for s in range(rest_radii.shape[0]):
        start = assoc_start[s]
        stop = assoc_start[s + 1]
        mx = 0.0
        my = 0.0
        mz = 0.0
        for j in range(start, stop):
            v = assoc_vertices[j]
            mx += coarse[v, 0] - rest_coarse[v, 0]
            my += coarse[v, 1] - rest_coarse[v, 1]
            mz += coarse[v, 2] - rest_coarse[v, 2]
        share = 1.0 / (stop - start)
        cx = rest_centers[s, 0] + mx * share
        cy = rest_centers[s, 1] + my * share
        cz = rest_centers[s, 2] + mz * share
        ratio = 0.0
        for j in range(start, stop):
            v = assoc_vertices[j]
            if rest_distance[j] > 0.0:
                d = np.sqrt((coarse[v, 0] - cx) ** 2 + (coarse[v, 1] - cy) ** 2
                            + (coarse[v, 2] - cz) ** 2)
                ratio = max(ratio, d / rest_distance[j])
        centers[s, 0] = cx
        centers[s, 1] = cy
        centers[s, 2] = cz
        radii[s] = rest_radii[s] * (ratio if ratio > 0.0 else 1.0)


def deform(rest: np.ndarray, center: np.ndarray, extent: float, phase: float) -> np.ndarray:
    """Smooth squash-and-bend field at ``phase`` (radians): (N, 3) metres -> (N, 3)."""
    squash = 0.08 * np.sin(phase)
    local = rest - center
    out = center + local * [1.0 + squash, 1.0 - 0.5 * squash, 1.0 - 0.5 * squash]
    out[:, 1] += 0.04 * extent * np.sin(np.pi * local[:, 0] / extent + phase)
    return out


# --------------------------------------------------------------------------------------------
# Timing helpers.

@njit(cache=True, nogil=True)
def flat_leaf_pairs(centers_a, radii_a, centers_b, radii_b):
    """Count overlapping pairs among all (a, b) sphere pairs by brute force (the test limit)."""
    found = 0
    for i in range(radii_a.shape[0]):
        for j in range(radii_b.shape[0]):
            dx = centers_a[i, 0] - centers_b[j, 0]
            dy = centers_a[i, 1] - centers_b[j, 1]
            dz = centers_a[i, 2] - centers_b[j, 2]
            reach = radii_a[i] + radii_b[j]
            if dx * dx + dy * dy + dz * dz <= reach * reach:
                found += 1
    return found


def median_seconds(action, repeats: int) -> float:
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        action()
        samples[i] = time.perf_counter() - start
    return float(np.median(samples))


def kernel_seconds(traverser: Traverser, pairs: np.ndarray, repeats: int):
    """Median seconds of the kernel alone on an exhaustive traversal, and its test count."""
    samples = np.empty(repeats)
    tests = 0
    for i in range(repeats):
        samples[i], tests = traverser.kernel_seconds(pairs)
    return float(np.median(samples)), tests


def fcl_collide(fcl, va, fa, vb, fb) -> int:
    """Build python-fcl BVHs of both meshes and collide them with all contacts."""
    objects = []
    for vertices, faces in ((va, fa), (vb, fb)):
        model = fcl.BVHModel()
        model.beginModel(vertices.shape[0], faces.shape[0])
        model.addSubModel(vertices, faces)
        model.endModel()
        objects.append(fcl.CollisionObject(model, fcl.Transform()))
    request = fcl.CollisionRequest(num_max_contacts=10 ** 7, enable_contact=True)
    result = fcl.CollisionResult()
    fcl.collide(objects[0], objects[1], request, result)
    return len(result.contacts)


# --------------------------------------------------------------------------------------------
# The three parts.

def complete_answers(bodies, repeats: int, report: dict) -> None:
    print('\n1. complete answer (exhaustive, leaf level), medians over '
          f'{repeats} runs')
    print(f'{"scene":15s} {"push":>6s} {"depth mm":>8s} {"tests":>6s} {"coll":>5s} {"peak":>5s} '
          f'{"run us":>7s} {"kernel us":>9s} {"M tests/s":>9s} {"response us":>11s}')
    rows = []
    for first_name, second_name in SCENES:
        first = bodies[(first_name, False)]
        second = bodies[(second_name, True)]
        smaller = min(first.extent, second.extent)
        for fraction in DEPTHS:
            shift = place(first, second, fraction * smaller)
            moved = second.moved(np.array([shift, 0.0, 0.0]))
            trees = TreeSet([first.tree, moved.tree],
                            [first.coarse.shape[0], moved.coarse.shape[0]])
            traverser = Traverser(trees)
            traverser.warm_up()
            pairs = np.array([[0, 1]], dtype=np.int32)
            result = traverser.run(pairs)
            run_s = median_seconds(lambda: traverser.run(pairs), repeats)
            kernel_s, tests = kernel_seconds(traverser, pairs, repeats)
            coarse = [first.coarse, moved.coarse]
            response_s = median_seconds(
                lambda: penalty_response(trees, result, coarse, STIFFNESS), repeats)
            row = {'scene': f'{first_name}-{second_name}', 'push_fraction': fraction,
                   'push_m': fraction * smaller, 'dense_depth_m': dense_depth(first, moved),
                   'tests': tests,
                   'collisionlist': int(result.collisions.shape[0]),
                   'peak_pairlist': result.peak_queue, 'run_s': run_s, 'kernel_s': kernel_s,
                   'tests_per_s': tests / kernel_s, 'response_s': response_s}
            rows.append(row)
            print(f'{row["scene"]:15s} {fraction:6.2f} {row["dense_depth_m"] * 1e3:8.1f} '
                  f'{tests:6d} {row["collisionlist"]:5d} {result.peak_queue:5d} '
                  f'{run_s * 1e6:7.1f} {kernel_s * 1e6:9.1f} {tests / kernel_s / 1e6:9.1f} '
                  f'{response_s * 1e6:11.1f}')
    leaves = []
    for body in (first, moved):
        tree = body.tree
        mask = tree.child_count == 0
        leaves.append((np.ascontiguousarray(tree.rest_centers[mask]), tree.rest_radii[mask]))
    flat_leaf_pairs(*leaves[0], *leaves[1])
    flat_s = median_seconds(lambda: flat_leaf_pairs(*leaves[0], *leaves[1]), repeats)
    flat_tests = leaves[0][1].shape[0] * leaves[1][1].shape[0]
    print(f'flat brute force over all leaf pairs of the last scene: {flat_tests} tests in '
          f'{flat_s * 1e6:.1f} us = {flat_tests / flat_s / 1e9:.2f} G tests/s (the per-test '
          f'limit; the traversal above needs {rows[-1]["tests"]} tests)')
    report['flat_leaf_pairs'] = {'tests': flat_tests, 'seconds': flat_s}
    rates = [r['tests_per_s'] for r in rows]
    runs = [r['run_s'] for r in rows]
    print(f'kernel sphere tests/s: median {np.median(rates) / 1e6:.1f} M, best '
          f'{max(rates) / 1e6:.1f} M; complete answer: median over scenes '
          f'{np.median(runs) * 1e6:.1f} us, worst {max(runs) * 1e6:.1f} us '
          f'(target < 100 us)')
    report['complete'] = rows


def crowd(bodies) -> TreeSet:
    """Twelve bodies on a 3 x 2 x 2 grid, spaced 0.45 of their size: many deep pairs."""
    members = []
    spacing = 0.45 * max(b.extent for b in bodies.values())
    k = 0
    for i in range(3):
        for j in range(2):
            for m in range(2):
                model = ('bunny', 'dragon')[k % 2]
                body = bodies[(model, bool(k % 3 == 0))]
                members.append(body.moved(np.array([i, j, m], dtype=float) * spacing))
                k += 1
    return TreeSet([b.tree for b in members], [b.coarse.shape[0] for b in members])


def overshoot(bodies, deadlines, repeats: int, report: dict) -> None:
    trees = crowd(bodies)
    count = trees.object_count
    pairs = np.array([(i, j) for i in range(count) for j in range(i + 1, count)],
                     dtype=np.int32)
    traverser = Traverser(trees)
    traverser.warm_up()
    full = traverser.run(pairs)
    complete_s = median_seconds(lambda: traverser.run(pairs), max(repeats // 10, 5))
    touching = int(np.count_nonzero(full.pair_collisions))
    print(f'\n2. deadline overshoot: crowd of {count} objects, {pairs.shape[0]} pairs '
          f'({touching} in contact), complete answer {complete_s * 1e3:.2f} ms, '
          f'{full.tests} tests, peak PAIRLIST {full.peak_queue}')
    print('   wall = perf_counter (what a caller gets here, preemption by other processes '
          "included); cpu = this thread's CPU time injected as the clock (the driver alone)")
    print(f'{"clock":>5s} {"deadline us":>11s} {"elapsed p50":>11s} {"overshoot p50":>13s} '
          f'{"p99":>7s} {"max":>7s} {"interrupted":>11s} {"tests p50":>9s} {"chunks":>6s}')
    rows = []
    for clock_name, clock in (('wall', None), ('cpu', time.thread_time)):
        for deadline in deadlines:
            budget = Budget.seconds(deadline, clock)
            for _ in range(20):   # let the rate estimate settle
                traverser.run(pairs, budget)
            over = np.empty(repeats)
            elapsed = np.empty(repeats)
            interrupted = np.empty(repeats)
            tests = np.empty(repeats)
            chunks = np.empty(repeats)
            for i in range(repeats):
                result = traverser.run(pairs, budget)
                over[i] = result.overshoot_s
                elapsed[i] = result.elapsed_s
                interrupted[i] = result.interrupted
                tests[i] = result.tests
                chunks[i] = result.chunks
            row = {'clock': clock_name, 'deadline_s': deadline,
                   'elapsed_p50_s': float(np.median(elapsed)),
                   'overshoot_p50_s': float(np.percentile(over, 50)),
                   'overshoot_p99_s': float(np.percentile(over, 99)),
                   'overshoot_max_s': float(over.max()),
                   'interrupted_fraction': float(interrupted.mean()),
                   'tests_p50': float(np.median(tests)), 'chunks_p50': float(np.median(chunks))}
            rows.append(row)
            print(f'{clock_name:>5s} {deadline * 1e6:11.0f} {row["elapsed_p50_s"] * 1e6:11.1f} '
                  f'{row["overshoot_p50_s"] * 1e6:13.2f} {row["overshoot_p99_s"] * 1e6:7.2f} '
                  f'{row["overshoot_max_s"] * 1e6:7.1f} {row["interrupted_fraction"]:11.2f} '
                  f'{row["tests_p50"]:9.0f} {row["chunks_p50"]:6.0f}')
    report['overshoot'] = {'objects': count, 'pairs': int(pairs.shape[0]),
                           'complete_s': complete_s, 'complete_tests': full.tests,
                           'rows': rows}


def cycles(bodies, frames: int, use_fcl: bool, report: dict) -> None:
    fcl = None
    if use_fcl:
        try:
            import fcl
        except ImportError:
            print('python-fcl is not installed: its column is skipped')
    print(f'\n3. per cycle on deforming meshes, medians over {frames} frames (ms)')
    print(f'{"scene":15s} {"update":>7s} {"trav":>7s} {"resp":>7s} {"ours":>7s} '
          f'{"dl 1e-4":>7s} {"exact":>7s} {"fcl":>7s} {"fcl/ours":>8s} {"contacts":>8s}')
    rows = []
    for first_name, second_name in SCENES:
        first = bodies[(first_name, False)]
        second = bodies[(second_name, True)]
        smaller = min(first.extent, second.extent)
        touch = place(first, second, 0.0)
        deep = touch - 0.08 * smaller
        trees = TreeSet([first.tree, second.tree], [first.coarse.shape[0],
                                                    second.coarse.shape[0]])
        traverser = Traverser(trees)
        traverser.warm_up()
        timed = Traverser(trees)
        timed.warm_up()
        pairs = np.array([[0, 1]], dtype=np.int32)
        bodies_ab = (first, second)
        surfaces = [ClosedSurface(b.dense, b.faces, b.name) for b in bodies_ab]
        times = {k: [] for k in ('update', 'traversal', 'response', 'ours', 'deadline',
                                 'exact', 'fcl')}
        contacts = []
        for frame in range(frames + 3):
            phase = 2.0 * np.pi * frame / max(frames, 1)
            offset = np.array([touch + (deep - touch) * (0.5 - 0.5 * np.cos(phase)), 0, 0])
            coarse, dense = [], []
            for k, body in enumerate(bodies_ab):
                move = offset if k == 1 else 0.0
                center = body.dense.mean(axis=0)
                coarse.append(deform(body.coarse, center, body.extent, phase + k) + move)
                dense.append(deform(body.dense, center, body.extent, phase + k) + move)
            start = time.perf_counter()
            for k, body in enumerate(bodies_ab):
                tree = body.tree
                heuristic_update(tree.rest_centers, tree.rest_radii, tree.assoc_start,
                                 tree.assoc_vertices, tree.assoc_rest_distance, body.coarse,
                                 coarse[k], trees.centers_of(k), trees.radii_of(k))
            updated = time.perf_counter()
            result = traverser.run(pairs)
            traversed = time.perf_counter()
            response = penalty_response(trees, result, coarse, STIFFNESS)
            done = time.perf_counter()
            limited = timed.run(pairs, Budget.seconds(1e-4))
            penalty_response(trees, limited, coarse, STIFFNESS)
            limited_done = time.perf_counter()
            for k in range(2):
                surfaces[k].update(dense[k])
            dense_contact(surfaces[0], surfaces[1],
                          intersecting_triangles(surfaces[0], surfaces[1]))
            exact_done = time.perf_counter()
            fcl_s = float('nan')
            if fcl is not None:
                fcl_start = time.perf_counter()
                fcl_collide(fcl, dense[0], first.faces, dense[1], second.faces)
                fcl_s = time.perf_counter() - fcl_start
            if frame < 3:
                continue   # warm-up frames
            times['update'].append(updated - start)
            times['traversal'].append(traversed - updated)
            times['response'].append(done - traversed)
            times['ours'].append(done - start)
            times['deadline'].append((updated - start) + (limited_done - done))
            times['exact'].append(exact_done - limited_done)
            times['fcl'].append(fcl_s)
            contacts.append(response.contacts.shape[0])
        med = {k: float(np.median(v)) for k, v in times.items()}
        ratio = med['fcl'] / med['ours']
        row = {'scene': f'{first_name}-{second_name}', 'frames': frames,
               'dense_faces': [int(first.faces.shape[0]), int(second.faces.shape[0])],
               **{f'{k}_s': v for k, v in med.items()}, 'fcl_over_ours': ratio,
               'contacts_p50': float(np.median(contacts))}
        rows.append(row)
        print(f'{row["scene"]:15s} {med["update"] * 1e3:7.3f} {med["traversal"] * 1e3:7.3f} '
              f'{med["response"] * 1e3:7.3f} {med["ours"] * 1e3:7.3f} '
              f'{med["deadline"] * 1e3:7.3f} {med["exact"] * 1e3:7.2f} '
              f'{med["fcl"] * 1e3:7.2f} {ratio:8.1f} {row["contacts_p50"]:8.0f}')
    print('ours = sphere update + exhaustive traversal + response; dl 1e-4 = the same with a '
          '100 us traversal deadline; exact = our dense ground truth (refit + triangle pairs + '
          'penetration); fcl = python-fcl BVH rebuild of both dense meshes + collide with all '
          'contacts')
    report['cycles'] = rows


def query_overshoot(scene_names, deadlines, repeats: int, meshes, out) -> List[dict]:
    """Part 4: whole-query overshoot per scene and clock; writes overshoot.csv into ``out``."""
    from dftc_ros.reports._recording import resolve_scenes

    scenes, skipped = resolve_scenes(scene_names, meshes)
    for line in skipped:
        print(f'   skipped {line}')
    print(f'\n4. whole-query overshoot (update + broad phase + traversal + response), '
          f'{repeats} queries per deadline over recorded contact states')
    print(f'{"scene":14s} {"clock":>5s} {"deadline us":>11s} {"floor us":>8s} '
          f'{"over p50":>8s} {"p99":>7s} {"max":>7s} {"interrupted":>11s} {"root-level":>10s}'
          f' {"skipped rows":>12s}')
    rows = []
    for scene in scenes:
        simulation = Simulation(scene)
        simulation.warm_up()
        cycles = min(int(round(scene.duration / scene.time_step)), 400)
        states = contact_states(simulation, cycles, keep=40)
        if not states:
            print(f'   {scene.name}: no contact in {cycles} cycles: skipped')
            continue
        world = simulation.collision
        for clock_name, clock in CLOCKS.items():
            for deadline in deadlines:
                timed = staged_queries(world, states, Budget.seconds(deadline, clock),
                                       repeats)
                over = timed['overshoot_s']
                late = explain_late(timed)
                row = {'scene': scene.name, 'clock': clock_name, 'deadline_s': deadline,
                       'overshoot_p50_s': float(np.percentile(over, 50)),
                       'overshoot_p99_s': float(np.percentile(over, 99)),
                       'overshoot_max_s': float(over.max()),
                       'interrupted_fraction': float(timed['interrupted'].mean()),
                       'late_queries': late}
                rows.append(row)
                print(f'{scene.name:14s} {clock_name:>5s} {deadline * 1e6:11.0f} '
                      f'{world.query_floor_s * 1e6:8.1f} {row["overshoot_p50_s"] * 1e6:8.2f} '
                      f'{row["overshoot_p99_s"] * 1e6:7.2f} {row["overshoot_max_s"] * 1e6:7.1f}'
                      f' {row["interrupted_fraction"]:11.2f} {timed["root_level"].mean():10.2f}'
                      f' {np.median(timed["skipped_rows"]):12.0f}')
                print(f'{"":14s} {describe(late)}')
    for clock_name, clock in CLOCKS.items():   # what the machine alone makes late
        stalls = platform_stalls(clock, seconds=1.0)
        print(f'platform ({clock_name} clock): a fixed {stalls["run_s"] * 1e6:.1f} us kernel '
              f'stalled {stalls["stalls_per_s"]:.0f} times per s by > 50 us (largest '
              f'{stalls["largest_s"] * 1e6:.0f} us, {stalls["lost_fraction"] * 100:.2f} % of the '
              f'time): a stall falls in a given 100 / 300 us of a query with probability '
              f'{hit_probability(stalls["stalls_per_s"], 1e-4) * 100:.1f} / '
              f'{hit_probability(stalls["stalls_per_s"], 3e-4) * 100:.1f} %')
    structural = sum(r['late_queries']['unexplained'] for r in rows)
    print(f'late queries no stage excess explains (structural overshoot): {structural} of '
          f'{sum(r["late_queries"]["late"] for r in rows)} late, '
          f'{len(rows) * repeats} queries')
    cpu = [r for r in rows if r['clock'] == 'cpu' and r['deadline_s'] >= 1e-4]
    wall = [r for r in rows if r['clock'] == 'wall' and r['deadline_s'] >= 1e-4]
    if cpu:
        print(f'worst over scenes and deadlines >= 100 us: cpu p99 '
              f'{max(r["overshoot_p99_s"] for r in cpu) * 1e6:.1f} us (target <= 10), max '
              f'{max(r["overshoot_max_s"] for r in cpu) * 1e6:.1f} us (target <= 50); wall p99 '
              f'{max(r["overshoot_p99_s"] for r in wall) * 1e6:.1f} us (target <= 20)')
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / 'overshoot.csv', OVERSHOOT_COLUMNS, rows)
        print(f'wrote {out / "overshoot.csv"}')
    return rows


def run(args) -> int:
    if args.repeats < 5 or args.frames < 3:
        raise DftcError('need --repeats >= 5 and --frames >= 3')
    out = Path(args.out) if args.out else None
    scene_names = [s.strip() for s in args.scenes.split(',') if s.strip()]
    query_deadlines = [float(v) for v in args.query_deadlines.split(',') if v.strip()]
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    if args.only_overshoot:
        print(f'dftc bench collision (part 4 only); load average {load:.2f} on '
              f'{os.cpu_count()} cores (figures are only comparable on a quiet machine)')
        rows = query_overshoot(scene_names, query_deadlines, args.repeats, args.meshes, out)
        if args.json:
            Path(args.json).write_text(json.dumps({'query_overshoot': rows}, indent=1))
        return 0
    folder = shared_mesh_folder(args.meshes,
                                holding='bunny-5000.obj/.sph and dragon-5000.obj/.sph')
    deadlines = [float(v) for v in args.deadlines.split(',') if v.strip()]
    print(f'dftc bench collision: models {args.size} from {folder}; load average {load:.2f} '
          f'on {os.cpu_count()} cores (figures are only comparable on a quiet machine)')
    started = time.perf_counter()
    bodies = {}
    for model in MODELS:
        for turn in (False, True):
            shift = np.array([0.0, 0.01 if turn else 0.0, 0.0])
            bodies[(model, turn)] = Body(folder, model, args.size, turn, shift)
    for body in (bodies[('bunny', False)], bodies[('dragon', False)]):
        print(f'{body.name}: {body.faces.shape[0]} dense faces, {body.coarse.shape[0]} coarse '
              f'vertices, {body.tree.sphere_count} spheres '
              f'(levels {np.diff(body.tree.level_offsets).tolist()}), extent '
              f'{body.extent:.3f} m')
    report = {'models': args.size, 'load_average': load}
    complete_answers(bodies, args.repeats, report)
    overshoot(bodies, deadlines, args.repeats, report)
    cycles(bodies, args.frames, not args.no_fcl, report)
    report['query_overshoot'] = query_overshoot(scene_names, query_deadlines, args.repeats,
                                                args.meshes, out)
    print(f'\nbench took {time.perf_counter() - started:.1f} s')
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0
