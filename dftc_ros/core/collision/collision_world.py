"""The collision half of the simulation loop: sphere trees and the time-critical query.

:class:`CollisionWorld` owns the sphere trees of the objects in collision pairs. Per query it
takes every object's coarse positions and velocities, updates the spheres (the paper's
heuristic or the conservative update for deformable bodies, an exact rigid transform for the
others), rules pairs out with a broad phase, runs the time-critical traversal under the
caller's budget and turns the answer into penalty forces and wrenches.

The deadline of a collision query covers the whole query: sphere update, broad phase,
traversal and response. With a kernel clock (the default wall clock, or the thread's CPU
clock) one timer runs from the start of the query: the traversal kernel stops when what is
left falls below the response reserve for the rows it holds, and the response kernel itself
stops when the time is out (it takes the most refined rows first and counts what it skipped).
The response reserve is the p90 of the last 32 responses' cost per row unit, capped, so one
preempted query cannot inflate it (:class:`~dftc_ros.core.collision.reserve.RobustReserve`).

``pair_subset`` restricts a world to some of the scene's collision pairs (a shard of a
crowd): the other pairs are never traversed.
"""

from collections.abc import Sequence as SequenceABC
from dataclasses import dataclass
import time
from typing import Callable, Dict, List, Optional, Sequence

from dftc_ros.core.coarse.steering import bind_barycentric, bind_rigid_links
from dftc_ros.core.collision.broadphase import BroadPhase
from dftc_ros.core.collision.clock import (CLOCK_THREAD_CPUTIME_ID, kernel_clock, new_timer,
                                           start_timer)
from dftc_ros.core.collision.contact_model import (contact_limits, contact_warnings,
                                                   lumped_vertex_masses, pair_contacts,
                                                   scaled_density)
from dftc_ros.core.collision.packed_update import PackedHeuristic, update_packed
from dftc_ros.core.collision.reserve import RobustReserve
from dftc_ros.core.collision.response import ContactResponse, mass_weights, penalty_response
from dftc_ros.core.collision.traversal import Budget, TraversalResult, Traverser, TreeSet
from dftc_ros.core.errors import DftcError
from dftc_ros.core.plan import fit_rigid_pose, plan_scene, ScenePlan
from dftc_ros.core.prepare import PreparedObject
from dftc_ros.core.scene import Scene
from dftc_ros.core.spheretree.update import (bind_conservative, bind_heuristic,
                                             update_conservative_kernel, update_heuristic_kernel)
from numba import njit
import numpy as np


@dataclass
class CollisionCounters:
    """Work done by the collision half, per object (scene order) and in total."""

    tree_updates: List[int]
    queries: int = 0
    pairs_considered: int = 0
    pairs_ruled_out: int = 0
    pairs_traversed: int = 0
    interrupted: int = 0
    deadline_missed: int = 0
    root_level: int = 0          # answers whose contacts all came from root spheres
    response_skipped_rows: int = 0   # rows the response left out because time was out


@dataclass
class ObjectContact:
    """The contact answer for one object (scene order).

    forces: (M, 3) float64, N on each coarse vertex (zeros without contact or tree).
    net_force: (3,) N. net_torque: (3,) N m about the object's centre of mass.
    center_of_mass: (3,) metres. spheres_used: local sphere indices in an active contact.
    sphere_centers / sphere_radii: (U, 3) / (U,) metres, those spheres now (for display).
    contact_vertices: local coarse vertex indices that received a force.
    """

    forces: np.ndarray
    net_force: np.ndarray
    net_torque: np.ndarray
    center_of_mass: np.ndarray
    spheres_used: np.ndarray
    sphere_centers: np.ndarray
    sphere_radii: np.ndarray
    contact_vertices: np.ndarray


@dataclass
class CollisionAnswer:
    """Everything one collision query produced.

    objects: per object (scene order) an ObjectContact. traversal / response: the core
    results (None when the broad phase left no pair). candidate_pairs: (Q, 2) scene indices
    traversed. level_reached: per traversed pair, the deepest level of an overlapping pair.
    update_s, broadphase_s, traversal_s, response_s, total_s: seconds (perf_counter; total_s
    on the deadline's clock).
    deadline_s: the query's deadline (None for test-count or exhaustive budgets).
    contact_level: deepest tree level of a sphere in an active contact (-1: no contact);
    leaf_level: the deepest level of the trees (what a complete answer reaches).
    """

    objects: List[ObjectContact]
    traversal: Optional[TraversalResult]
    response: Optional[ContactResponse]
    candidate_pairs: np.ndarray
    level_reached: np.ndarray
    update_s: float
    broadphase_s: float
    traversal_s: float
    response_s: float
    total_s: float
    deadline_s: Optional[float]
    contact_level: int = -1
    leaf_level: int = -1

    @property
    def interrupted(self) -> bool:
        return bool(self.traversal is not None and self.traversal.interrupted)

    @property
    def overshoot_s(self) -> float:
        """How far the whole query went past its deadline (0 when on time or no deadline)."""
        if self.deadline_s is None:
            return 0.0
        return max(0.0, self.total_s - self.deadline_s)

    @property
    def contact_count(self) -> int:
        return 0 if self.response is None else int(self.response.contacts.shape[0])

    @property
    def root_level(self) -> bool:
        """Tell whether the answer has contacts and all of them are root-sphere pairs."""
        return self.contact_count > 0 and self.contact_level == 0

    @property
    def skipped_rows(self) -> int:
        """Rows the response left out because the deadline came."""
        return 0 if self.response is None else int(self.response.skipped_rows)

    def statistics(self) -> Dict[str, object]:
        """Flat statistics for logs and diagnostics."""
        t = self.traversal
        return {
            'total_s': self.total_s, 'deadline_s': self.deadline_s,
            'overshoot_s': self.overshoot_s, 'update_s': self.update_s,
            'broadphase_s': self.broadphase_s, 'traversal_s': self.traversal_s,
            'response_s': self.response_s, 'interrupted': self.interrupted,
            'reason': 'no candidate pair' if t is None else t.reason,
            'sphere_tests': 0 if t is None else t.tests,
            'pairlist': 0 if t is None else int(t.pending.shape[0]),
            'collisionlist': 0 if t is None else int(t.collisions.shape[0]),
            'peak_pairlist': 0 if t is None else t.peak_queue,
            'level_reached': int(self.level_reached.max()) if self.level_reached.size else -1,
            'candidate_pairs': int(self.candidate_pairs.shape[0]),
            'contacts': self.contact_count,
            'contact_level': self.contact_level, 'leaf_level': self.leaf_level,
            'root_level': self.root_level, 'response_skipped_rows': self.skipped_rows,
        }


@njit(cache=True, nogil=True)
def contact_spheres(contacts, centers, radii, level, mark, used, used_centers, used_radii):
    """Copy the spheres of the active contacts, sorted, once each; return (count, deepest level).

    contacts: (A, 3) int32 (sphere a, sphere b, pair); centers (S, 3), radii (S,), level (S,)
    the spheres; mark: (S,) bool scratch, all False (left all False); used (2A,) int64,
    used_centers (2A, 3), used_radii (2A,) out. The level is -1 without contacts.
    """
    count = 0
    for k in range(contacts.shape[0]):
        for side in range(2):
            s = contacts[k, side]
            if not mark[s]:
                mark[s] = True
                used[count] = s
                count += 1
    used[:count] = np.sort(used[:count])
    deepest = -1
    for k in range(count):
        s = used[k]
        mark[s] = False
        used_centers[k, 0] = centers[s, 0]
        used_centers[k, 1] = centers[s, 1]
        used_centers[k, 2] = centers[s, 2]
        used_radii[k] = radii[s]
        if level[s] > deepest:
            deepest = level[s]
    return count, deepest


class _AnswerObjects(SequenceABC):
    """Per-object views of one answer, built when first asked for (scene order).

    The forces live in the response's global arrays; the spheres in contact are copied at
    answer time (the next query moves the trees), the per-object slices are cut on demand, so
    a crowd's answer does not pay for objects nobody reads.
    """

    def __init__(self, world, response, positions, used, used_centers, used_radii):
        self._world = world
        self._response = response
        self._positions = positions
        self._used = used
        self._used_owner = world.trees.packed.owner[used] if used.size else used
        self._used_centers = used_centers
        self._used_radii = used_radii
        self._built: Dict[int, ObjectContact] = {}

    def __len__(self) -> int:
        return len(self._world.names)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(index)
        built = self._built.get(index)
        if built is None:
            built = self._build(index)
            self._built[index] = built
        return built

    def _build(self, obj: int) -> ObjectContact:
        world = self._world
        slot = world.slot_of.get(obj)
        if slot is None or self._response is None:
            return world._no_contact(obj, self._positions[obj])
        response = self._response
        mine = self._used_owner == slot
        offsets = world.trees.packed.sphere_offsets
        return ObjectContact(
            forces=response.forces_of(slot), net_force=response.net_force[slot],
            net_torque=response.net_torque[slot],
            center_of_mass=response.centers_of_mass[slot],
            spheres_used=(self._used[mine] - offsets[slot]).astype(np.int32),
            sphere_centers=self._used_centers[mine], sphere_radii=self._used_radii[mine],
            contact_vertices=response.contact_vertices(slot))


class CollisionWorld:
    """Sphere trees of the objects in collision pairs, and the time-critical query.

    scene, prepared: as for PhysicsWorld (trees prepared where the plan needs them).
    tree_update: override of the scene's 'heuristic' / 'conservative' choice.
    order: 'breadth_first' (the paper) or 'depth_first' (the counter-example).
    clock: seconds, for the wall-clock budget and the timings (injectable for tests).
    pair_subset: optional (name, name) or (index, index) scene pairs: only these of the
        scene's collision pairs are queried (one shard of the pairs); None: all of them.
    """

    #: rows per unit of the response cost model: cost = unit * (1 + rows / RESPONSE_ROWS)
    RESPONSE_ROWS = 256

    def __init__(self, scene: Scene, prepared: Sequence[PreparedObject],
                 plan: Optional[ScenePlan] = None, tree_update: Optional[str] = None,
                 order: str = 'breadth_first',
                 clock: Callable[[], float] = time.perf_counter, pair_subset=None):
        self.scene = scene
        self.plan = plan or plan_scene(scene)
        self.prepared = list(prepared)
        self.clock = clock
        self.names = [spec.name for spec in scene.objects]
        n = len(scene.objects)
        self.counters = CollisionCounters([0] * n)
        self.pairs = self._pair_subset(pair_subset)
        in_pair = {i for pair in self.pairs for i in pair}
        self.tree_objects = [p.index for p in self.plan.objects
                             if p.sphere_tree and p.index in in_pair]
        self.slot_of = {obj: slot for slot, obj in enumerate(self.tree_objects)}
        self._vertex_counts = [p.coarse.vertices.shape[0] for p in self.prepared]
        self._vertex_starts = np.concatenate([[0], np.cumsum(self._vertex_counts)]).astype(
            np.int64)
        self.trees: Optional[TreeSet] = None
        self.traverser: Optional[Traverser] = None
        self._allowed = np.array([[self.slot_of[a], self.slot_of[b]] for a, b in self.pairs],
                                 dtype=np.int32).reshape(-1, 2)
        self._updaters: Dict[int, object] = {}
        self._force_updaters: Dict[int, object] = {}
        self._force_centers: Optional[np.ndarray] = None
        self._force_radii: Optional[np.ndarray] = None
        self._packed: Optional[PackedHeuristic] = None
        self._static_done = set()
        mode = tree_update or scene.collision.tree_update
        if self.tree_objects:
            for obj in self.tree_objects:
                if self.prepared[obj].tree is None:
                    raise DftcError(f'{self.names[obj]}: in a collision pair but prepared '
                                    'without a sphere tree')
            self.trees = TreeSet([self.prepared[o].tree for o in self.tree_objects],
                                 [self._vertex_counts[o] for o in self.tree_objects],
                                 [self.names[o] for o in self.tree_objects])
            self.traverser = Traverser(self.trees, order=order)
            self.broad_phase = BroadPhase(self.trees, self._allowed)
            for obj in self.tree_objects:
                if self.plan.objects[obj].dynamics == 'fem':
                    self._updaters[obj] = self._bind_update(obj, mode)
                    if mode == 'conservative':
                        self._force_updaters[obj] = self._bind_update(obj, 'heuristic')
            heuristic = [o for o, (kind, _) in self._updaters.items() if kind == 'heuristic']
            if heuristic:
                # one kernel call for every heuristic object instead of one per object
                self._packed = PackedHeuristic(
                    [self._updaters[o][1] for o in heuristic],
                    [self.slot_of[o] for o in heuristic], self.trees.packed.sphere_offsets,
                    self.trees.packed.vertex_offsets)
                for o in heuristic:
                    del self._updaters[o]
                self._packed_objects = heuristic
            if self._force_updaters:
                # conservative bounds grow with the deformation (3x and more in contact):
                # fine for never missing a contact, but a penalty on them would push harder
                # the more the bodies deform and pump energy in. Depth is measured on the
                # heuristic spheres of the same tree instead.
                self._force_centers = self.trees.centers.copy()
                self._force_radii = self.trees.radii.copy()
        # rows of the global (tree objects) coarse arrays in the scene-order concatenation
        self._tree_rows = np.concatenate(
            [np.arange(self._vertex_starts[o], self._vertex_starts[o + 1])
             for o in self.tree_objects]).astype(np.int64) if self.tree_objects else None
        self._all_trees = self.tree_objects == list(range(n))
        packed_set = set(self._packed_objects) if self._packed is not None else set()
        self._unpacked_objects = [o for o in self.tree_objects if o not in packed_set]
        self._slot_array = np.array(self.tree_objects, dtype=np.int32)
        self._mark = np.zeros(self.trees.sphere_count if self.trees is not None else 0,
                              dtype=np.bool_)
        self.tree_update = mode
        #: Penalty parameters per collision pair (contact_model), in plan.pairs order, and
        #: what is wrong with the scene's explicit ones (the collision node logs them).
        self.contacts = pair_contacts(scene, self.prepared, self.plan)
        self.warnings = contact_warnings(self.contacts, self.names, scene.time_step)
        slots = max(len(self.tree_objects), 1)
        self._stiffness = np.zeros((slots, slots))
        self._damping = np.zeros((slots, slots))
        for contact in self.contacts:
            if not all(o in self.slot_of for o in contact.pair):
                continue  # a pair of another shard
            a, b = (self.slot_of[o] for o in contact.pair)
            # auto: the material estimate, capped per contact by its V_i masses (limits)
            k = contact.material_stiffness if contact.stiffness_source == 'auto' \
                else contact.stiffness
            self._stiffness[a, b] = self._stiffness[b, a] = k
            self._damping[a, b] = self._damping[b, a] = contact.damping
        self._weights = self._limits = None
        if self.trees is not None:
            # spread each sphere's force over V_i by vertex mass (contact_model docstring)
            masses = np.concatenate([lumped_vertex_masses(
                self.prepared[o].coarse.vertices, self.prepared[o].coarse.tets,
                scaled_density(scene, self.prepared, o)) for o in self.tree_objects])
            packed = self.trees.packed
            self._weights = mass_weights(packed.assoc_start, packed.assoc_vertices, masses)
            self._limits = contact_limits(scene, self.prepared, self.plan, self.tree_objects)
        # seconds the response needs per unit of (1 + rows / RESPONSE_ROWS): p90 of the last
        # 32 responses, at most 200 us (one preempted response cannot inflate it)
        self.response_reserve = RobustReserve(initial=1e-5, cap=2e-4)
        # seconds to build the answer after the response: p90 of the last 32, at most 50 us
        self.answer_reserve = RobustReserve(initial=5e-6, cap=5e-5)
        self._timer = new_timer()
        #: Median time (s) of a query whose traversal gets no time, measured by
        #: :meth:`warm_up` (0 before): wall-clock deadlines below it cannot be met.
        self.query_floor_s = 0.0
        self._leaf_level = int(max((self.prepared[o].tree.level.max()
                                    for o in self.tree_objects), default=-1))

    def _pair_subset(self, subset):
        """Scene pairs (i < j) this world queries: the plan's, or the given subset of them."""
        pairs = [tuple(p) for p in self.plan.pairs]
        if subset is None:
            return pairs
        index = {name: i for i, name in enumerate(self.names)}
        chosen = []
        for entry in subset:
            try:
                a, b = (index[x] if isinstance(x, str) else int(x) for x in entry)
            except (KeyError, TypeError, ValueError):
                raise DftcError(f'pair_subset entry {entry!r}: expected two object names or '
                                f'indices of {self.names}') from None
            pair = (min(a, b), max(a, b))
            if pair not in pairs:
                raise DftcError(f'pair_subset entry {entry!r} is not a collision pair of the '
                                'scene')
            if pair not in chosen:
                chosen.append(pair)
        return sorted(chosen)

    def _bind_update(self, obj: int, mode: str):
        """Bind the sphere update of deformable object ``obj`` ('heuristic'/'conservative')."""
        prep = self.prepared[obj]
        if mode == 'heuristic':
            return 'heuristic', bind_heuristic(prep.tree, prep.coarse.vertices)
        if self.scene.objects[obj].steering == 'barycentric':
            steering = bind_barycentric(prep.dense.vertices, prep.coarse.vertices,
                                        prep.coarse.tets)
        else:
            steering = bind_rigid_links(prep.dense.vertices, prep.coarse.vertices,
                                        prep.coarse.surface_vertices, source=prep.name)
        return 'conservative', bind_conservative(
            prep.tree, prep.dense.vertices, prep.dense.faces, prep.coarse.vertices,
            prep.coarse.surface_vertices, steering)

    def budget(self, deadline: Optional[float] = None, test_budget: Optional[int] = None,
               mode: Optional[str] = None) -> Budget:
        """Budget of the scene (or the overrides): wall-clock seconds or a test count."""
        mode = mode or self.scene.collision.budget_mode
        if mode == 'tests':
            return Budget.tests(int(test_budget if test_budget is not None
                                    else self.scene.collision.test_budget))
        if mode == 'exhaustive':
            return Budget.exhaustive()
        return Budget.seconds(float(deadline if deadline is not None
                                    else self.scene.collision.deadline), self.clock)

    def warm_up(self) -> None:
        """Compile every kernel of the query before anything is timed."""
        if self.traverser is not None:
            self.traverser.warm_up()
        positions = [p.coarse.vertices for p in self.prepared]
        velocities = [np.zeros_like(x) for x in positions]
        self.answer(positions, velocities, Budget.tests(64))
        self.answer(positions, velocities, Budget.cpu(1e-3))
        self.query_floor_s = self._measure_floor(positions, velocities)
        self.counters = CollisionCounters([0] * len(self.names))
        self._static_done.clear()
        # The first answers loaded or compiled the response kernels: their times are no
        # guide to what later responses need, so do not reserve them from later deadlines.
        self.response_reserve.reset()
        self.answer_reserve.reset()

    def _measure_floor(self, positions, velocities, repeats: int = 15) -> float:
        """Median time (s) of a query that gets no time for its traversal.

        Every object at its rest shape around the origin, so every allowed pair overlaps:
        the sphere update, the broad phase, the traversal call and the response on the
        root pairs left in PAIRLIST still run. No wall-clock deadline below this can be met;
        a query with many contacts takes longer still.
        """
        if self.trees is None:
            return 0.0
        times = []
        for _ in range(repeats):
            times.append(self.answer(positions, velocities,
                                     Budget.seconds(1e-9, self.clock)).total_s)
        return float(np.median(times))

    def _update_spheres(self, all_positions: np.ndarray, coarse: np.ndarray) -> None:
        """Move every tree's spheres from the checked positions of all objects (scene order).

        coarse: the same rows in the TreeSet's numbering (tree objects only).
        """
        if self._packed is not None:
            update_packed(self._packed, coarse, self.trees.centers, self.trees.radii)
            for obj in self._packed_objects:
                self.counters.tree_updates[obj] += 1
        starts = self._vertex_starts
        for obj in self._unpacked_objects:
            slot = self.slot_of[obj]
            mine = all_positions[starts[obj]:starts[obj + 1]]   # checked float64 rows
            updater = self._updaters.get(obj)
            if updater is not None:
                kind, binding = updater
                kernel = (update_heuristic_kernel if kind == 'heuristic'
                          else update_conservative_kernel)
                kernel(binding, mine, self.trees.centers_of(slot),
                       self.trees.radii_of(slot))
                force_update = self._force_updaters.get(obj)
                if force_update is not None:
                    rows = self.trees.sphere_range(slot)
                    update_heuristic_kernel(force_update[1], mine,
                                            self._force_centers[rows],
                                            self._force_radii[rows])
            elif self.plan.objects[obj].dynamics != 'fem':
                if self.plan.objects[obj].dynamics == 'static' and obj in self._static_done:
                    continue
                tree = self.prepared[obj].tree
                rotation, origin = fit_rigid_pose(self.prepared[obj].coarse.vertices,
                                                  mine)
                self.trees.centers_of(slot)[...] = tree.rest_centers @ rotation.T + origin
                self.trees.radii_of(slot)[...] = tree.rest_radii
                if self._force_centers is not None:
                    rows = self.trees.sphere_range(slot)
                    self._force_centers[rows] = self.trees.centers[rows]
                    self._force_radii[rows] = tree.rest_radii
                self._static_done.add(obj)
            else:
                continue
            self.counters.tree_updates[obj] += 1

    def answer(self, positions: Sequence[np.ndarray], velocities: Sequence[np.ndarray],
               budget: Optional[Budget] = None) -> CollisionAnswer:
        """Run one collision query on the objects' current coarse states.

        positions / velocities: per object (scene order) (M, 3) float64 world arrays, metres
        and m/s. budget: default :meth:`budget` of the scene. The deadline of a 'seconds'
        budget covers the whole query, on the budget's clock (default: the world's).
        """
        budget = budget or self.budget()
        seconds = budget.kind == 'seconds'
        deadline = budget.value if seconds else None
        deadline_clock = budget.clock if seconds and budget.clock is not None else self.clock
        clock = self.clock
        start = deadline_clock()
        began = start if deadline_clock is clock else clock()
        clock_id = kernel_clock(deadline_clock) if seconds else -1
        if clock_id >= 0:
            start_timer(self._timer, clock_id, start + deadline,
                        self.traverser.read_cost(clock_id) if self.traverser is not None
                        and clock_id == CLOCK_THREAD_CPUTIME_ID else 0.0)
        all_positions = self._checked_states(positions, 'positions')
        all_velocities = self._checked_states(velocities, 'velocities')
        self.counters.queries += 1
        if self.trees is None:
            return self._empty_answer(positions, began, began, began, deadline, start,
                                      deadline_clock)
        coarse = all_positions if self._all_trees else all_positions[self._tree_rows]
        coarse_velocities = all_velocities if self._all_trees else \
            all_velocities[self._tree_rows]
        self._update_spheres(all_positions, coarse)
        updated = clock()
        pairs = self.broad_phase.pairs() if self._allowed.size else \
            np.zeros((0, 2), dtype=np.int32)
        screened = clock()
        self.counters.pairs_considered += int(self._allowed.shape[0])
        self.counters.pairs_ruled_out += int(self._allowed.shape[0] - pairs.shape[0])
        if pairs.shape[0] == 0:
            return self._empty_answer(positions, began, updated, screened, deadline, start,
                                      deadline_clock)
        self.counters.pairs_traversed += int(pairs.shape[0])
        unit = self.response_reserve.value
        after = self.answer_reserve.value
        if clock_id == CLOCK_THREAD_CPUTIME_ID:
            after += self.traverser.read_cost(clock_id)   # the final reading of the clock
        if seconds:
            traversal_budget = budget.counted_from(start)
        else:
            traversal_budget = budget
        traversal = self.traverser.run(pairs, traversal_budget, reserve_fixed_s=unit + after,
                                       reserve_row_s=unit / self.RESPONSE_ROWS,
                                       trusted_pairs=True)
        traversed = clock()
        first, second = traversal.pairs[:, 0], traversal.pairs[:, 1]
        response = penalty_response(self.trees, traversal, coarse,
                                    self._stiffness[first, second],
                                    self._damping[first, second], coarse_velocities,
                                    sphere_centers=self._force_centers,
                                    sphere_radii=self._force_radii,
                                    timer=self._timer if clock_id >= 0 else None,
                                    reserve_s=after, association_weights=self._weights,
                                    contact_limits=self._limits)
        responded = clock()
        response_s = responded - traversed
        rows = traversal.collisions.shape[0] + traversal.pending.shape[0] \
            - response.skipped_rows
        self.response_reserve.add(response_s / (1.0 + rows / self.RESPONSE_ROWS))
        if traversal.interrupted:
            self.counters.interrupted += 1
        self.counters.response_skipped_rows += response.skipped_rows
        shown_centers = self.trees.centers if self._force_centers is None else \
            self._force_centers
        shown_radii = self.trees.radii if self._force_radii is None else self._force_radii
        count = response.contacts.shape[0]
        used = np.empty(2 * count, dtype=np.int64)
        used_centers = np.empty((2 * count, 3))
        used_radii = np.empty(2 * count)
        kept, level = contact_spheres(response.contacts, shown_centers, shown_radii,
                                      self.trees.packed.level, self._mark, used, used_centers,
                                      used_radii)
        if level == 0:
            self.counters.root_level += 1
        objects = _AnswerObjects(self, response, positions, used[:kept], used_centers[:kept],
                                 used_radii[:kept])
        scene_pairs = self._slot_array[traversal.pairs]
        done = clock()
        self.answer_reserve.add(done - responded)
        end = done if deadline_clock is clock else deadline_clock()
        if deadline is not None and end - start > deadline:
            self.counters.deadline_missed += 1
        return CollisionAnswer(objects, traversal, response, scene_pairs,
                               traversal.pair_level, updated - began, screened - updated,
                               traversed - screened, response_s, end - start, deadline,
                               level, self._leaf_level)

    def _checked_states(self, arrays, what: str) -> np.ndarray:
        """Return all objects' arrays as one (M, 3) float64 array; refuse wrong or non-finite."""
        if len(arrays) != len(self.names):
            raise DftcError(f'collision query: {len(arrays)} {what} arrays for '
                            f'{len(self.names)} objects')
        counts = self._vertex_counts
        for obj, array in enumerate(arrays):
            shape = array.shape if isinstance(array, np.ndarray) else np.shape(array)
            if shape != (counts[obj], 3):
                raise DftcError(f'{self.names[obj]}: coarse {what} must be '
                                f'({self._vertex_counts[obj]}, 3), got {np.shape(array)}')
        joined = np.concatenate(arrays).astype(np.float64, copy=False) if len(arrays) > 1 \
            else np.ascontiguousarray(arrays[0], dtype=np.float64)
        if not np.isfinite(joined).all():
            for obj, array in enumerate(arrays):
                if not np.isfinite(array).all():
                    raise DftcError(f'{self.names[obj]}: coarse {what} are not finite')
        return joined

    def _no_contact(self, obj: int, positions: np.ndarray) -> ObjectContact:
        m = self._vertex_counts[obj]
        return ObjectContact(np.zeros((m, 3)), np.zeros(3), np.zeros(3),
                             np.asarray(positions).mean(axis=0), np.zeros(0, dtype=np.int32),
                             np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int32))

    def _empty_answer(self, positions, began, updated, screened, deadline, start,
                      deadline_clock) -> CollisionAnswer:
        objects = _AnswerObjects(self, None, positions, np.zeros(0, dtype=np.int64),
                                 np.zeros((0, 3)), np.zeros(0))
        done = self.clock()
        end = done if deadline_clock is self.clock else deadline_clock()
        if deadline is not None and end - start > deadline:
            self.counters.deadline_missed += 1
        return CollisionAnswer(objects, None, None, np.zeros((0, 2), dtype=np.int32),
                               np.zeros(0, dtype=np.int32), updated - began, screened - updated,
                               0.0, done - screened, end - start, deadline, -1,
                               self._leaf_level)
