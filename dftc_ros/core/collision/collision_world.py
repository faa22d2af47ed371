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
preempted query cannot inflate it (:class:`~dftc_ros.core.collision.reserve.RobustReserve`);
so are the costs the response kernel charges each row it takes (the spreading of its force
after the stop, the leaves its bound reads, the lazy move of trees not moved yet) and the
fixed work from the spreading to the answer handed back. All are learned on the deadline's
clock: with a CPU-clock deadline a kernel section counts the share of its wall time the
thread ran, and the Python after the kernel is read on the CPU clock itself (learned on the
wall clock, a loaded machine's preemption had grown the answer reserve to 350-420 us of a
1 ms CPU-clock budget for a 64-object crowd). What no cost estimate covers, a thread stalled
near the end of a query, a deadline margin covers: a share of the deadline held back from the
traversal that grows after each late query and shrinks after each on time, so that about 0.5 %
of the timed queries end late (:class:`~dftc_ros.core.collision.reserve.MissRateMargin`; 0 on
a platform that misses less, at most a quarter of the deadline).

``pair_subset`` restricts a world to some of the scene's collision pairs (a shard of a
crowd): the other pairs are never traversed.
"""

import gc
from operator import attrgetter
import time
from typing import Callable, Dict, Optional, Sequence

from dftc_ros.core.coarse.steering import bind_barycentric, bind_rigid_links
from dftc_ros.core.collision.answer import (  # noqa: F401 (re-exported)
    AnswerObjects, CollisionAnswer, CollisionCounters, ObjectContact)
from dftc_ros.core.collision.broadphase import BroadPhase
from dftc_ros.core.collision.clock import (CLOCK_THREAD_CPUTIME_ID, kernel_clock,
                                           NO_KERNEL_CLOCK)
from dftc_ros.core.collision.contact_model import (contact_limits, contact_warnings,
                                                   lumped_vertex_masses, pair_contacts,
                                                   scaled_density)
from dftc_ros.core.collision.contact_springs import AnswerSprings, spring_planes
from dftc_ros.core.collision.fused_query import FusedQuery
from dftc_ros.core.collision.packed_update import PackedHeuristic
from dftc_ros.core.collision.query_kernel import (TIME_CLOCK_DONE, TIME_CLOCK_START,
                                                  TIME_DONE, TIME_SCREENED, TIME_SPREAD,
                                                  TIME_START, TIME_TRAVERSED, TIME_UPDATED)
from dftc_ros.core.collision.reserve import MissRateMargin, RobustReserve
from dftc_ros.core.collision.response import mass_weights
from dftc_ros.core.collision.traversal import Budget, Traverser, TreeSet
from dftc_ros.core.collision.unpacked_moves import UnpackedMoves
from dftc_ros.core.errors import DftcError
from dftc_ros.core.plan import plan_scene, ScenePlan
from dftc_ros.core.prepare import PreparedObject
from dftc_ros.core.scene import Scene
from dftc_ros.core.spheretree.update import bind_conservative, bind_heuristic
import numpy as np

_shape_of = attrgetter('shape')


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
    #: (PAIRLIST rows also cost their leaves: leaf_reserve)
    RESPONSE_ROWS = 256
    #: fewest leaves beneath PAIRLIST rows for a sample of the response's cost per leaf
    LEAF_SAMPLE = 256
    #: fewest spheres moved lazily for a sample of the cost per sphere
    SPHERE_SAMPLE = 64
    #: fewest response rows for a sample of their spreading cost per row
    ROW_SAMPLE = 32
    #: a timed query cut for time (traversal stopped, response rows skipped) that still
    #: ended within this share of its deadline was cut by reserves that overestimate the
    #: work: they are forgotten (:meth:`_forget_overestimates`)
    OVERESTIMATED_SHARE = 0.5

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
        self.pairs = self._pair_subset(pair_subset)
        in_pair = {i for pair in self.pairs for i in pair}
        self.tree_objects = [p.index for p in self.plan.objects
                             if p.sphere_tree and p.index in in_pair]
        self.slot_of = {obj: slot for slot, obj in enumerate(self.tree_objects)}
        self._vertex_counts = [p.coarse.vertices.shape[0] for p in self.prepared]
        self._vertex_starts = np.concatenate([[0], np.cumsum(self._vertex_counts)]).astype(
            np.int64)
        self._shapes = [(count, 3) for count in self._vertex_counts]
        # rest coarse vertices: a rigid object's tree moves by their best fit to its state
        self._rest_vertices = [np.ascontiguousarray(p.coarse.vertices, dtype=np.float64)
                               for p in self.prepared]
        self._joined: Dict[str, np.ndarray] = {}
        self._views: Dict[str, tuple] = {}   # state_buffers: views of _joined
        self._joined_shape = (int(self._vertex_starts[-1]), 3)
        self._tree_joined: Dict[str, np.ndarray] = {}   # a shard's objects' rows of them
        self.trees: Optional[TreeSet] = None
        self.traverser: Optional[Traverser] = None
        self._allowed = np.array([[self.slot_of[a], self.slot_of[b]] for a, b in self.pairs],
                                 dtype=np.int32).reshape(-1, 2)
        self._updaters: Dict[int, object] = {}
        self._force_updaters: Dict[int, object] = {}
        self._force_centers: Optional[np.ndarray] = None
        self._force_radii: Optional[np.ndarray] = None
        self._packed: Optional[PackedHeuristic] = None
        self._packed_objects = np.zeros(0, dtype=np.int64)
        self._fused: Optional[FusedQuery] = None
        self._unpacked: Optional[UnpackedMoves] = None   # built at the first query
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
                self._packed_objects = np.array(heuristic, dtype=np.int64)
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
        packed_set = set(self._packed_objects.tolist())
        self._unpacked_objects = [o for o in self.tree_objects if o not in packed_set]
        # the one-call query refuses non-finite tree rows; other rows are checked in Python
        self._finite_in_kernel = self._all_trees and not self._unpacked_objects
        self._slot_array = np.array(self.tree_objects, dtype=np.int32)
        # the packed objects' tree updates: one per query (CollisionCounters.tree_updates)
        self._packed_increment = np.zeros(n, dtype=np.int64)
        self._packed_increment[self._packed_objects] = 1
        self.counters = self._new_counters(n)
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
        self._springs = None   # AnswerSprings, built on first use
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
        # seconds from the spreading of the response's forces to the answer handed back
        # (summary, shown spheres, packaging): 1.5 x the p90 of the last 32, at most 500 us
        # (a 64-object crowd takes 250-330 us on the loaded 2-core machine: a 300 us cap
        # left a quarter of its 1 ms CPU-clock queries late)
        self.answer_reserve = RobustReserve(initial=2e-5, cap=5e-4, factor=1.5)
        # seconds per response row of the spreading after the response's stop (grows with
        # the rows taken, so it is counted per row, not in the answer reserve): the p90 (no
        # margin factor: summed over hundreds of rows the p90 per row is margin enough; 1.5x
        # it left a default-scene query at 300 us 80 us early with 177 of 1034 rows skipped),
        # at most 2 us
        self.row_reserve = RobustReserve(initial=1e-7, cap=2e-6)
        # seconds per sphere a lazy move computes (the first descent into an object, or a
        # PAIRLIST row of an object not moved yet): 1.5 x p90, at most 1 us
        self.sphere_reserve = RobustReserve(initial=1e-7, cap=1e-6, factor=1.5)
        # seconds per leaf beneath a PAIRLIST row the response takes (lazy update of the
        # leaves + their support along the normal): 1.5 x the p90 of the last 32, at most 1 us
        self.leaf_reserve = RobustReserve(initial=1e-7, cap=1e-6, factor=1.5)
        # a share of a timed query's deadline held back from the traversal so that about
        # 0.5 % of the queries end late (half of the 1 % a caller may see missed): what the
        # reserves cannot learn, the stalls of the platform near a query's end (0 where
        # misses are rarer, at most a quarter)
        self.deadline_margin = MissRateMargin(target=0.005, step=0.05, cap=0.25)
        if self.trees is not None:
            self._fused = FusedQuery(self.traverser, self.broad_phase, self._packed,
                                     self._stiffness, self._damping, self._weights,
                                     self._limits, self._force_centers, self._force_radii)
        #: Median time (s) of a query whose traversal gets no time, measured by
        #: :meth:`warm_up` (0 before): wall-clock deadlines below it cannot be met.
        self.query_floor_s = 0.0
        self._leaf_level = int(max((self.prepared[o].tree.level.max()
                                    for o in self.tree_objects), default=-1))

    def _new_counters(self, n: int) -> CollisionCounters:
        packed = self._packed_increment
        return CollisionCounters(np.zeros(n, dtype=np.int64),
                                 packed=packed if packed.any() else None)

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
        if self.trees is not None:   # the contact springs' kernel (substep contact)
            self._springs = AnswerSprings(self.trees, self._weights, self._limits,
                                          self._stiffness, self._damping)
            self._springs.warm_up()
        self.query_floor_s = self._measure_floor(positions, velocities)
        self.counters = self._new_counters(len(self.names))
        if self._unpacked is not None:
            self._unpacked.forget_static()
        # The first answers loaded or compiled the response kernels: their times are no
        # guide to what later responses need, so do not reserve them from later deadlines.
        self.response_reserve.reset()
        self.answer_reserve.reset()
        self.leaf_reserve.reset()
        self.row_reserve.reset()
        self.sphere_reserve.reset()
        self.deadline_margin.reset()

    def _forget_overestimates(self) -> None:
        """Start the cost reserves over after a query they cut with half its deadline unused.

        A reserve learns only from the work it lets run: inflated (by samples the platform
        stalled), it can stop every later traversal before its first test and skip the
        root row in the response, so no sample ever corrects it. A torus resting on a slab
        lost its contact for good that way (532 stalled answers in 600 queries, each ending
        after 80 us of its 1 ms). Counted in ``CollisionCounters.reserve_resets``.
        """
        self.counters.reserve_resets += 1
        for reserve in (self.response_reserve, self.answer_reserve, self.leaf_reserve,
                        self.row_reserve, self.sphere_reserve, self.traverser.finish_reserve):
            reserve.reset()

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

    def answer(self, positions: Sequence[np.ndarray], velocities: Sequence[np.ndarray],
               budget: Optional[Budget] = None) -> CollisionAnswer:
        """Run one collision query on the objects' current coarse states.

        positions / velocities: per object (scene order) (M, 3) float64 world arrays, metres
        and m/s; or the tuples of :meth:`state_buffers` written in place (no join); or one
        (M_total, 3) float64 C-contiguous array of every object's rows, scene order (a
        scene_state message's rows, used as they are). budget: default :meth:`budget` of
        the scene. The deadline of a 'seconds' budget covers the whole query, on the
        budget's clock (default: the world's). The sphere update, broad phase, traversal and
        response run in one kernel call
        (:class:`~dftc_ros.core.collision.fused_query.FusedQuery`); the section times of
        the answer are that kernel's (perf_counter seconds; the Python before it counts to
        the update when the world's clock is perf_counter).

        Python's cyclic garbage collector is held off during the query: a collection its
        allocations trigger (hundreds of microseconds to milliseconds in a big process) runs
        at the caller's next allocation, after the query, instead of inside its deadline.
        """
        if not gc.isenabled():
            return self._answer(positions, velocities, budget)
        gc.disable()
        try:
            return self._answer(positions, velocities, budget)
        finally:
            gc.enable()

    def _answer(self, positions, velocities, budget) -> CollisionAnswer:
        budget = budget or self.budget()
        seconds = budget.kind == 'seconds'
        deadline = budget.value if seconds else None
        deadline_clock = budget.clock if seconds and budget.clock is not None else self.clock
        clock = self.clock
        start = deadline_clock()
        began = start if deadline_clock is clock else clock()
        clock_id = kernel_clock(deadline_clock) if seconds else NO_KERNEL_CLOCK
        all_positions = self._checked_states(positions, 'positions')
        all_velocities = self._checked_states(velocities, 'velocities')
        self.counters.queries += 1
        if self.trees is None:
            return self._empty_answer(positions, clock() - began, 0.0, deadline, start,
                                      deadline_clock)
        if self._all_trees:
            coarse, coarse_velocities = all_positions, all_velocities
        else:
            coarse = self._tree_states(all_positions, 'positions')
            coarse_velocities = self._tree_states(all_velocities, 'velocities')
        if self._unpacked is None:
            self._unpacked = UnpackedMoves(self)
        self._unpacked.run(all_positions, self.counters.moves)
        self.counters.packed_queries += 1
        unit = self.response_reserve.value
        after = self.answer_reserve.value
        row_cost = self.row_reserve.value
        if clock_id == CLOCK_THREAD_CPUTIME_ID:
            after += self.traverser.read_cost(clock_id)   # the final reading of the clock
        if deadline is not None:
            after += self.deadline_margin.seconds(deadline)
        fused = self._fused.run(coarse, coarse_velocities, budget, clock_id, start,
                                unit + after, unit / self.RESPONSE_ROWS + row_cost, after,
                                self.leaf_reserve.value, self.sphere_reserve.value, row_cost)
        self.counters.spheres_updated += fused.spheres_updated
        t = fused.timings
        before = max(0.0, t[TIME_START] - began) if clock is time.perf_counter else 0.0
        update_s = before + t[TIME_UPDATED] - t[TIME_START]
        screen_s = t[TIME_SCREENED] - t[TIME_UPDATED]
        allowed = int(self._allowed.shape[0])
        self.counters.pairs_considered += allowed
        traversal, response = fused.traversal, fused.response
        if traversal is None:
            self.counters.pairs_ruled_out += allowed
            return self._empty_answer(positions, update_s, screen_s, deadline, start,
                                      deadline_clock)
        pairs = traversal.pairs.shape[0]
        self.counters.pairs_ruled_out += allowed - pairs
        self.counters.pairs_traversed += pairs
        rows = traversal.collisions.shape[0] + traversal.pending.shape[0] \
            - response.skipped_rows
        # the response's own cost per row unit: without the leaf bounds, the sphere moves
        # and the spreading, which have their own estimates
        response_s = max(0.0, response.response_s - fused.pending_s - fused.response_move_s
                         - fused.spread_s)
        # the kernel's sections are timed on CLOCK_MONOTONIC; on the CPU clock a section
        # counts the share of its wall time the thread ran (a preempted query would teach
        # wall-clock costs to a deadline that does not count the preemption)
        share = 1.0
        if clock_id == CLOCK_THREAD_CPUTIME_ID:
            wall = t[TIME_DONE] - t[TIME_START]
            share = min(1.0, max(0.0, (t[TIME_CLOCK_DONE] - t[TIME_CLOCK_START]) / wall)) \
                if wall > 0.0 else 1.0
        if fused.pending_leaves >= self.LEAF_SAMPLE:
            self.leaf_reserve.add(share * fused.pending_s / fused.pending_leaves)
        self.response_reserve.add(share * response_s / (1.0 + rows / self.RESPONSE_ROWS))
        if fused.moved >= self.SPHERE_SAMPLE:
            self.sphere_reserve.add(share * fused.move_s / fused.moved)
        if fused.processed >= self.ROW_SAMPLE:
            self.row_reserve.add(share * fused.spread_s / fused.processed)
        if traversal.interrupted:
            self.counters.interrupted += 1
        self.counters.response_skipped_rows += response.skipped_rows
        if response.skipped_rows and rows == 0:
            self.counters.stalled += 1   # no row answered (CollisionAnswer.stalled)
        if fused.level == 0:
            self.counters.root_level += 1
        objects = AnswerObjects(self, response, positions, fused.used, fused.used_centers,
                                fused.used_radii)
        scene_pairs = traversal.pairs if self._all_trees else self._slot_array[traversal.pairs]
        done = time.perf_counter()
        end = done if deadline_clock is time.perf_counter else deadline_clock()
        # from the response's forces spread: the summary, the spheres shown and this
        # packaging come after the response's stop (the spreading is counted per row);
        # on the deadline's clock: the Python part read on it, the kernel's part by share
        if clock_id == CLOCK_THREAD_CPUTIME_ID:
            self.answer_reserve.add(end - t[TIME_CLOCK_DONE]
                                    + share * (t[TIME_DONE] - t[TIME_SPREAD]))
        else:
            self.answer_reserve.add(done - t[TIME_SPREAD])
        if deadline is not None:
            late = end - start > deadline
            self.counters.deadline_missed += late
            self.deadline_margin.record(late)
            if (response.skipped_rows or traversal.reason == 'deadline') and (
                    end - start < self.OVERESTIMATED_SHARE * deadline):
                self._forget_overestimates()
        return CollisionAnswer(objects, traversal, response, scene_pairs,
                               traversal.pair_level, update_s, screen_s,
                               t[TIME_TRAVERSED] - t[TIME_SCREENED], response.response_s,
                               end - start, deadline, fused.level, self._leaf_level)

    def contact_springs(self, answer: CollisionAnswer, positions, velocities):
        """Return per object (scene order) the contact planes of ``answer``, or None.

        positions, velocities: the query's (scene order, a list or joined as :meth:`answer`
        takes them). Each entry is ``(vertex_ids, planes)`` (contact_springs.spring_planes:
        the answer's active contacts as per-vertex springs at the query state), or None for
        an object without a tree or without a spring; None when nothing is in contact.
        """
        if self.trees is None or answer.response is None \
                or answer.response.contacts.shape[0] == 0:
            return None
        if self._springs is None:
            self._springs = AnswerSprings(self.trees, self._weights, self._limits,
                                          self._stiffness, self._damping)
        joined = np.concatenate([self.object_states(velocities, o) for o in self.tree_objects])
        self._springs.compute(answer.response, answer.traversal.pairs, joined)
        planes = [None] * len(self.names)
        for o, slot in self.slot_of.items():
            ids, rows = spring_planes(self._springs.of(slot), self.object_states(positions, o))
            if ids.shape[0]:
                planes[o] = (ids, rows)
        return planes

    def state_buffers(self):
        """Return (positions, velocities): per object (scene order) views of kept buffers.

        Each is a tuple of (M_o, 3) float64 views into one (M, 3) array the world keeps. A
        caller that writes its states into them in place (``views[o][...] = x``) and passes
        the same tuples to :meth:`answer` spares the query the shape checks and the join of
        the per-object arrays (for a 64-object crowd the two joins cost more than the whole
        broad phase). The next query reads what they hold when it starts.
        """
        return self._state_views('positions'), self._state_views('velocities')

    def _state_views(self, what: str):
        views = self._views.get(what)
        if views is None:
            buffer = self._joined_buffer(what)
            starts = self._vertex_starts.tolist()
            views = tuple(buffer[a:b] for a, b in zip(starts[:-1], starts[1:]))
            self._views[what] = views
        return views

    def _joined_buffer(self, what: str) -> np.ndarray:
        """Return the kept (M, 3) buffer one kind of state is joined into (no answer keeps it)."""
        joined = self._joined.get(what)
        if joined is None:
            joined = self._joined[what] = np.empty((int(self._vertex_starts[-1]), 3))
        return joined

    def object_states(self, states, obj: int) -> np.ndarray:
        """Return object ``obj``'s (M_o, 3) rows of what :meth:`answer` took (list or joined)."""
        if isinstance(states, np.ndarray):
            starts = self._vertex_starts
            return states[starts[obj]:starts[obj + 1]]
        return states[obj]

    def _checked_states(self, arrays, what: str) -> np.ndarray:
        """Return all objects' arrays as one (M, 3) float64 array; refuse wrong or non-finite.

        arrays: per object (scene order) (M_o, 3) arrays, the tuple of :meth:`state_buffers`
        (used as it is), or one (M, 3) float64 C-contiguous array of all objects' rows in
        scene order (used as it is). The one-call query checks finiteness itself when every
        object has a packed tree.
        """
        if arrays is self._views.get(what):
            joined = self._joined[what]
        elif isinstance(arrays, np.ndarray):
            if arrays.shape != self._joined_shape or arrays.dtype != np.float64 \
                    or not arrays.flags.c_contiguous:
                raise DftcError(f'collision query: joined coarse {what} must be a '
                                f'C-contiguous float64 array of shape {self._joined_shape}, '
                                f'got {arrays.dtype} {arrays.shape}')
            joined = arrays
        else:
            if len(arrays) != len(self.names):
                raise DftcError(f'collision query: {len(arrays)} {what} arrays for '
                                f'{len(self.names)} objects')
            try:
                same = list(map(_shape_of, arrays)) == self._shapes
            except AttributeError:   # not all numpy arrays
                same = False
            if not same:
                for obj, array in enumerate(arrays):
                    if np.shape(array) != self._shapes[obj]:
                        raise DftcError(f'{self.names[obj]}: coarse {what} must be '
                                        f'{self._shapes[obj]}, got {np.shape(array)}')
            if len(arrays) > 1:
                joined = np.concatenate(arrays, out=self._joined_buffer(what))
            else:
                joined = np.ascontiguousarray(arrays[0], dtype=np.float64)
        if not self._finite_in_kernel and not np.isfinite(joined).all():
            starts = self._vertex_starts
            for obj in range(len(self.names)):
                if not np.isfinite(joined[starts[obj]:starts[obj + 1]]).all():
                    raise DftcError(f'{self.names[obj]}: coarse {what} are not finite')
        return joined

    def _tree_states(self, joined: np.ndarray, what: str) -> np.ndarray:
        """Return the tree objects' rows of ``joined`` (a shard's objects), in a kept buffer.

        np.take into a buffer: a fancy index of the (M, 3) rows allocates and costs about
        ten times more (60 us against 6 us for 37 of 64 blobs), twice per query.
        """
        buffer = self._tree_joined.get(what)
        if buffer is None:
            buffer = self._tree_joined[what] = np.empty((self._tree_rows.shape[0], 3))
        return np.take(joined, self._tree_rows, axis=0, out=buffer)

    def _no_contact(self, obj: int, positions: np.ndarray) -> ObjectContact:
        m = self._vertex_counts[obj]
        return ObjectContact(np.zeros((m, 3)), np.zeros(3), np.zeros(3),
                             np.asarray(positions).mean(axis=0), np.zeros(0, dtype=np.int32),
                             np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int32))

    def _empty_answer(self, positions, update_s, screen_s, deadline, start,
                      deadline_clock) -> CollisionAnswer:
        objects = AnswerObjects(self, None, positions, np.zeros(0, dtype=np.int64),
                                np.zeros((0, 3)), np.zeros(0))
        end = deadline_clock()
        if deadline is not None and end - start > deadline:
            self.counters.deadline_missed += 1
        return CollisionAnswer(objects, None, None, np.zeros((0, 2), dtype=np.int32),
                               np.zeros(0, dtype=np.int32), update_s, screen_s, 0.0, 0.0,
                               end - start, deadline, -1, self._leaf_level)
