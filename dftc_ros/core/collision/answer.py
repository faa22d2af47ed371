"""What a collision query answers: per-object contacts, the whole answer, the counters.

:class:`CollisionAnswer` is what :meth:`~dftc_ros.core.collision.collision_world.
CollisionWorld.answer` returns; its ``objects`` are :class:`ObjectContact` views built when
first asked for (:class:`AnswerObjects`), so a crowd's answer does not pay for objects nobody
reads. :class:`CollisionCounters` is the work a collision world did since its warm-up.
"""

from collections.abc import Sequence as SequenceABC
from dataclasses import dataclass
from typing import Dict, List, Optional

from dftc_ros.core.collision.response import ContactResponse
from dftc_ros.core.collision.traversal import TraversalResult
import numpy as np


@dataclass
class CollisionCounters:
    """Work done by the collision half, per object (scene order) and in total.

    moves: (N,) int64, per object the tree moves made outside the packed update (rigid,
    static, conservative objects); packed: (N,) int64, 1 for an object the packed update
    moves, which every query with a tree counts (``packed_queries``): ``tree_updates`` is
    their sum, computed when read (a vector add per query cost ~1 us of its deadline).
    """

    moves: np.ndarray
    queries: int = 0
    pairs_considered: int = 0
    pairs_ruled_out: int = 0
    pairs_traversed: int = 0
    interrupted: int = 0
    deadline_missed: int = 0
    root_level: int = 0          # answers whose contacts all came from root spheres
    response_skipped_rows: int = 0   # rows the response left out because time was out
    stalled: int = 0             # answers whose response had time for none of its rows
    spheres_updated: int = 0     # spheres the (lazy) packed update computed
    reserve_resets: int = 0      # cost reserves forgotten after overestimating (cut queries)
    packed_queries: int = 0      # queries that ran the packed update
    packed: Optional[np.ndarray] = None

    @property
    def tree_updates(self) -> np.ndarray:
        """(N,) int64: sphere-tree updates per object (scene order) since the warm-up."""
        if self.packed is None or not self.packed_queries:
            return self.moves.copy()
        return self.moves + self.packed_queries * self.packed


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
    def stalled(self) -> bool:
        """Tell whether the query ran out of time before its response took any row.

        A query stalled (preempted) near its deadline, or given a deadline below its
        floor, answers no force for its candidate pairs although they may be in contact:
        its forces are unknown, not zero (a consumer holds the ones it had, see
        :class:`~dftc_ros.core.world.Simulation`).
        """
        response = self.response
        if response is None or response.skipped_rows <= 0:
            return False
        t = self.traversal
        return response.skipped_rows == t.collisions.shape[0] + t.pending.shape[0]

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
            'stalled': self.stalled,
        }


class AnswerObjects(SequenceABC):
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
        self._used_owner = None   # owner of each used sphere, when a view first needs it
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

    def forces(self, index: int) -> np.ndarray:
        """(M, 3) float64 N on object ``index``'s coarse vertices, without building its view.

        The same array as ``self[index].forces``; the closed loop needs only the forces
        (building every view cost ~15 us an object).
        """
        built = self._built.get(index)
        if built is not None:
            return built.forces
        slot = self._world.slot_of.get(index)
        if slot is None or self._response is None or not 0 <= index < len(self):
            return self[index].forces
        return self._response.forces_of(slot)

    def _build(self, obj: int) -> ObjectContact:
        world = self._world
        slot = world.slot_of.get(obj)
        if slot is None or self._response is None:
            return world._no_contact(obj, world.object_states(self._positions, obj))
        response = self._response
        if self._used_owner is None:
            used = self._used
            self._used_owner = world.trees.packed.owner[used] if used.size else used
        mine = self._used_owner == slot
        offsets = world.trees.packed.sphere_offsets
        return ObjectContact(
            forces=response.forces_of(slot), net_force=response.net_force[slot],
            net_torque=response.net_torque[slot],
            center_of_mass=response.centers_of_mass[slot],
            spheres_used=(self._used[mine] - offsets[slot]).astype(np.int32),
            sphere_centers=self._used_centers[mine], sphere_radii=self._used_radii[mine],
            contact_vertices=response.contact_vertices(slot))
