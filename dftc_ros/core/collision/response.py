"""Penalty contact response from a traversal answer (paper Sec. 4.3, Eq. 11).

Every contact is a sphere pair (s_a of object a, s_b of object b): the COLLISIONLIST leaf pairs
and, after an interrupt, the untested PAIRLIST pairs (assumed colliding, but a pending pair
contributes only if its spheres really overlap, and never deeper than the leaves beneath it
could: :mod:`dftc_ros.core.collision.pending_bound`). For an overlapping pair

    depth = r_a + r_b - |O_b - O_a|   (metres),   n = (O_b - O_a) / |O_b - O_a|   (Eq. 11)

and the penalty force on b is ``f n`` with ``f = k depth - c (v_b - v_a).n`` clamped at zero
(k stiffness N/m, c optional damping N s/m along the normal, v the mean velocity of the
sphere's V_i); a gets ``-f n``. Coincident centres use the direction between the objects'
centres of mass (or +z), never NaN.

Distribution: the paper applies each sphere's force to its associated coarse vertices V_i and
lets every coarse vertex average what it receives. Averaging per vertex on each side alone would
break Newton's third law (the two sides share contacts differently), so here each contact's
force is split evenly over its V_i and divided by its *sharing* -- the mean, over both spheres'
V_i, of how many active contacts *of the same object pair* use each vertex. When several
contacts of a pair land on the same vertices this is exactly the average the paper asks for;
the forces on the two objects stay equal and opposite contact by contact. Contacts of
different pairs (two bodies pressing on one vertex) are separate loads and add up, so a
pair's forces never depend on the other pairs: collision shards answering disjoint pairs
sum to what one node answers (to round-off). ``averaging=False`` sums instead.
With ``association_weights`` the split over V_i follows given shares instead
(:func:`mass_weights`: by vertex mass, so a light vertex of V_i is not flung by the share meant
for a heavy one; the simulation loop uses it).

Cost: PAIRLIST can hold 10^5 rows, so the response can run under the query's deadline: it
takes the leaf pairs first, then PAIRLIST from its end (the deepest generation: most refined,
cheapest to bound) to its start, reads the clock every 32 rows and skips the rest once the
time is out (``ContactResponse.skipped_rows`` counts them).
"""

import math
import time
from typing import NamedTuple, Optional

from dftc_ros.core.collision.clock import new_timer
from dftc_ros.core.collision.packed_update import NO_LAZY
from dftc_ros.core.collision.response_kernels import response_kernel
from dftc_ros.core.collision.traversal import TraversalResult, TreeSet
from dftc_ros.core.errors import DftcError
import numpy as np


class ContactResponse(NamedTuple):
    """Penalty forces for every object of a :class:`TreeSet` (N objects, M coarse vertices).

    vertex_forces: (M, 3) float64, N -- external load on every coarse vertex (global
        numbering; :meth:`forces_of` gives one object's (M_o, 3) view).
    net_force: (N, 3) float64, N -- sum of each object's vertex forces.
    net_torque: (N, 3) float64, N m -- about each object's centre of mass.
    centers_of_mass: (N, 3) float64, metres -- the points the torques are taken about.
    contacts: (A, 3) int32 -- active contacts: (sphere a, sphere b, pair), global spheres.
    depth: (A,) float64, metres -- r_a + r_b - |O_b - O_a| > 0.
    normal: (A, 3) float64 -- unit direction from sphere a's centre to sphere b's.
    magnitude: (A,) float64, N -- force on b along ``normal`` (a gets the opposite).
    from_pending: (A,) bool -- the contact came from PAIRLIST (interrupted, untested).
    pair_force: (P, 3) float64, N -- net force on pairs[p, 1] from pairs[p, 0].
    pair_max_depth: (P,) float64, metres -- deepest sphere overlap per pair (0 if none).
    vertex_in_contact: (M,) bool -- coarse vertices that received a contact.
    traversal: the :class:`TraversalResult` the contacts came from.
    response_s: seconds spent here (perf_counter).
    vertex_offsets, sphere_offsets, sphere_owner: the TreeSet's numbering (for the views).
    skipped_rows: COLLISIONLIST + PAIRLIST rows left out because the deadline came (the
        rows are taken leaf pairs first, then PAIRLIST deepest first).
    """

    vertex_forces: np.ndarray
    net_force: np.ndarray
    net_torque: np.ndarray
    centers_of_mass: np.ndarray
    contacts: np.ndarray
    depth: np.ndarray
    normal: np.ndarray
    magnitude: np.ndarray
    from_pending: np.ndarray
    pair_force: np.ndarray
    pair_max_depth: np.ndarray
    vertex_in_contact: np.ndarray
    traversal: TraversalResult
    response_s: float
    vertex_offsets: np.ndarray
    sphere_offsets: np.ndarray
    sphere_owner: np.ndarray
    skipped_rows: int = 0

    def forces_of(self, obj: int) -> np.ndarray:
        """(M_o, 3) float64 view, N: coarse vertex forces of object ``obj``."""
        return self.vertex_forces[self.vertex_offsets[obj]:self.vertex_offsets[obj + 1]]

    def contact_vertices(self, obj: int) -> np.ndarray:
        """Local indices of object ``obj``'s coarse vertices that received a contact force."""
        mask = self.vertex_in_contact[self.vertex_offsets[obj]:self.vertex_offsets[obj + 1]]
        return np.nonzero(mask)[0].astype(np.int32)

    def spheres_used(self, obj: int) -> np.ndarray:
        """Sorted local indices of object ``obj``'s spheres in an active contact (display)."""
        spheres = self.contacts[:, :2].ravel()
        mine = spheres[self.sphere_owner[spheres] == obj]
        return np.unique(mine - self.sphere_offsets[obj]).astype(np.int32)


_SCALAR_ARRAYS = {}
_NO_ROWS = np.zeros((0, 3), dtype=np.int32)
_NO_TIMER = new_timer()   # no clock: every row is processed
_EVEN_WEIGHTS = {}
_NO_MASSES = np.zeros(0)
_NO_LIMITS = np.zeros(5)


def even_weights(assoc_start: np.ndarray) -> np.ndarray:
    """Return (A,) float64 weights 1 / |V_i| for every association (cached per layout)."""
    key = (id(assoc_start), assoc_start.shape[0])
    cached = _EVEN_WEIGHTS.get(key)
    if cached is None or cached[0] is not assoc_start:
        if len(_EVEN_WEIGHTS) > 64:
            _EVEN_WEIGHTS.clear()
        sizes = np.diff(assoc_start)
        cached = (assoc_start, np.repeat(1.0 / sizes, sizes))
        _EVEN_WEIGHTS[key] = cached
    return cached[1]


def mass_weights(assoc_start: np.ndarray, assoc_vertices: np.ndarray,
                 vertex_masses: np.ndarray) -> np.ndarray:
    """Return (A,) float64 weights m_v / sum(m over V_i): each V_i accelerated uniformly."""
    start = np.asarray(assoc_start, dtype=np.int64)
    masses = np.asarray(vertex_masses, dtype=np.float64)[assoc_vertices]
    totals = np.add.reduceat(masses, start[:-1])
    return masses / np.repeat(totals, np.diff(start))


def _per_pair(values, pairs: np.ndarray, pair_count: int, name: str) -> np.ndarray:
    if isinstance(values, (int, float)):
        if not (math.isfinite(values) and values >= 0.0):
            raise DftcError(f'{name} must be finite and >= 0, got {values!r}')
        key = (float(values), pair_count)
        array = _SCALAR_ARRAYS.get(key)
        if array is None:  # read-only, shared between calls with the same value and count
            if len(_SCALAR_ARRAYS) > 64:
                _SCALAR_ARRAYS.clear()
            array = np.full(pair_count, float(values))
            array.flags.writeable = False
            _SCALAR_ARRAYS[key] = array
        return array
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0:
        return _per_pair(float(array), pairs, pair_count, name)
    if array.shape != (pair_count,):
        raise DftcError(f'{name} must be a number or one value per object pair '
                        f'({pair_count}), got shape {array.shape}')
    if not np.all(np.isfinite(array)) or np.any(array < 0.0):
        bad = int(np.nonzero(~np.isfinite(array) | (array < 0.0))[0][0])
        raise DftcError(f'{name} of pair {tuple(int(x) for x in pairs[bad])} must be finite '
                        f'and >= 0, got {array[bad]!r}')
    return array


def _global_vertices(trees: TreeSet, values, name: str) -> np.ndarray:
    total = trees.vertex_count
    if isinstance(values, np.ndarray) and values.shape == (total, 3):
        return np.ascontiguousarray(values, dtype=np.float64)
    if len(values) != trees.object_count:
        raise DftcError(f'{name}: expected one (M_o, 3) array per object '
                        f'({trees.object_count}) or one ({total}, 3) array')
    try:
        array = np.concatenate(values).astype(np.float64, copy=False)
    except ValueError:
        array = None
    if array is None or array.shape != (total, 3):
        offsets = trees.packed.vertex_offsets
        for obj, part in enumerate(values):
            count = int(offsets[obj + 1] - offsets[obj])
            if np.shape(part) != (count, 3):
                raise DftcError(f'{trees.names[obj]}: {name} must be ({count}, 3), got '
                                f'{np.shape(part)}')
    return array


def _not_finite(trees: TreeSet, row: int, name: str) -> DftcError:
    obj = int(trees.packed.vertex_owner[row])
    local = row - int(trees.packed.vertex_offsets[obj])
    return DftcError(f'{trees.names[obj]}: {name} of coarse vertex {local} is not finite')


def penalty_response(trees: TreeSet, traversal: TraversalResult, coarse_positions,
                     stiffness, damping=0.0, coarse_velocities=None,
                     centers_of_mass: Optional[np.ndarray] = None,
                     include_pending: bool = True, averaging: bool = True,
                     sphere_centers: Optional[np.ndarray] = None,
                     sphere_radii: Optional[np.ndarray] = None,
                     timer: Optional[np.ndarray] = None,
                     reserve_s: float = 0.0,
                     association_weights: Optional[np.ndarray] = None,
                     contact_limits: Optional[tuple] = None,
                     leaf_cost_s: float = 0.0) -> ContactResponse:
    """Turn a traversal answer into per-coarse-vertex penalty forces (Eq. 11).

    trees: the TreeSet the traversal ran on (its current spheres are used unless
        ``sphere_centers`` / ``sphere_radii`` (S, 3) / (S,) float64 metres, in the TreeSet's
        global numbering, give other spheres for the penetration: the conservative update
        detects with bounding spheres but measures depth on the heuristic ones).
    traversal: COLLISIONLIST (and PAIRLIST when interrupted) of the same cycle.
    coarse_positions: current coarse vertices, metres: one (M_o, 3) array per object or one
        (M, 3) array in the global numbering.
    stiffness: penalty stiffness, N/m: a number or one per object pair of the traversal.
    damping: normal damping, N s/m, same shapes (needs coarse_velocities to act).
    coarse_velocities: like coarse_positions, m/s, or None.
    centers_of_mass: (N, 3) metres; default: mean of each object's coarse vertices.
    include_pending: use the PAIRLIST left by an interrupt (where it overlaps).
    averaging: see the module docstring; False sums the contacts.
    timer: a running deadline (:func:`dftc_ros.core.collision.clock.start_timer`): rows are
        processed leaf pairs first, then PAIRLIST deepest first, and the rest is skipped
        (counted in ``skipped_rows``) once less than ``reserve_s`` seconds plus the next
        row's estimate (``leaf_cost_s`` seconds per leaf beneath a PAIRLIST row) are left.
        None: every row.
    association_weights: (A,) float64 in the TreeSet's association order, each sphere's
        shares summing to 1 (:func:`mass_weights` spreads by vertex mass, so every vertex of
        V_i gets the same acceleration); default the paper's even split 1 / |V_i|.
    contact_limits: None, or (inverse_mass (S,) float64 1/kg per sphere's V_i, limits (5,)
        float64) for per-contact stiffness and damping ceilings (see :func:`penalty_kernel`;
        contact_model.contact_limits builds them).
    """
    started = time.perf_counter()
    centers = trees.centers if sphere_centers is None else sphere_centers
    radii = trees.radii if sphere_radii is None else sphere_radii
    if centers.shape != trees.centers.shape or radii.shape != trees.radii.shape \
            or centers.dtype != np.float64 or radii.dtype != np.float64:
        raise DftcError('sphere_centers / sphere_radii must be float64 arrays shaped like '
                        'the TreeSet spheres: (S, 3) and (S,)')
    pairs = traversal.pairs
    pair_count = pairs.shape[0]
    stiffness = _per_pair(stiffness, pairs, pair_count, 'stiffness')
    damping = _per_pair(damping, pairs, pair_count, 'damping')
    positions = _global_vertices(trees, coarse_positions, 'coarse positions')
    use_velocity = coarse_velocities is not None
    velocities = (_global_vertices(trees, coarse_velocities, 'coarse velocities')
                  if use_velocity else positions)
    packed = trees.packed
    if association_weights is None:
        weights = even_weights(packed.assoc_start)
    else:
        weights = np.asarray(association_weights, dtype=np.float64)
        if weights.shape != packed.assoc_vertices.shape or not np.all(np.isfinite(weights)):
            raise DftcError(f'association_weights must be {packed.assoc_vertices.shape} '
                            f'finite float64, got {weights.shape}')
    if contact_limits is None:
        inverse_mass, limits = _NO_MASSES, _NO_LIMITS
    else:
        inverse_mass = np.asarray(contact_limits[0], dtype=np.float64)
        limits = np.asarray(contact_limits[1], dtype=np.float64)
        if inverse_mass.shape != (trees.sphere_count,) or limits.shape != (5,):
            raise DftcError(f'contact_limits must be ({trees.sphere_count},) inverse masses '
                            f'and 5 limits, got {inverse_mass.shape} and {limits.shape}')
    objects = trees.object_count
    com_given = centers_of_mass is not None
    if com_given:
        centers_of_mass = np.array(centers_of_mass, dtype=np.float64)
        if centers_of_mass.shape != (objects, 3) or not np.all(np.isfinite(centers_of_mass)):
            raise DftcError(f'centers_of_mass must be finite ({objects}, 3), got '
                            f'{centers_of_mass.shape}')
    else:
        centers_of_mass = np.empty((objects, 3))
    collisions = traversal.collisions
    pending = traversal.pending if include_pending else _NO_ROWS
    count = collisions.shape[0] + pending.shape[0]
    rows = np.empty((count, 3), dtype=np.int32)
    vertices = positions.shape[0]
    depth = np.empty(count)
    normal = np.empty((count, 3))
    magnitude = np.empty(count)
    active = np.empty(count, dtype=np.bool_)
    contacts = np.empty((count, 3), dtype=np.int32)
    from_pending = np.empty(count, dtype=np.bool_)
    uses = np.empty(vertices)
    in_contact = np.empty(vertices, dtype=np.bool_)
    forces = np.empty((vertices, 3))
    net_force = np.empty((objects, 3))
    net_torque = np.empty((objects, 3))
    pair_force = np.empty((pair_count, 3))
    pair_max_depth = np.empty(pair_count)
    code, kept, processed, _, _, _, _ = response_kernel(
        collisions, pending, rows, centers, radii, packed.owner, packed.assoc_start,
        packed.assoc_vertices, weights, packed.vertex_offsets, packed.vertex_owner, positions,
        velocities, use_velocity, stiffness, damping, inverse_mass, limits, centers_of_mass,
        com_given, averaging,
        depth, normal, magnitude, active, uses, forces, net_force, net_torque, pair_force,
        pair_max_depth, contacts, from_pending, in_contact, packed.leaf_order,
        packed.leaf_start, packed.leaf_stop, _NO_TIMER if timer is None else timer,
        float(reserve_s), float(leaf_cost_s), NO_LAZY)
    if code == 1:
        raise _not_finite(trees, kept, 'coarse positions')
    if code == 2:
        raise _not_finite(trees, kept, 'coarse velocities')
    if code == 3:
        raise DftcError('penalty response produced a non-finite force: check stiffness, '
                        'damping and sphere state')
    return ContactResponse(
        vertex_forces=forces, net_force=net_force, net_torque=net_torque,
        centers_of_mass=centers_of_mass, contacts=contacts[:kept], depth=depth[:kept],
        normal=normal[:kept], magnitude=magnitude[:kept], from_pending=from_pending[:kept],
        pair_force=pair_force, pair_max_depth=pair_max_depth, vertex_in_contact=in_contact,
        traversal=traversal, response_s=time.perf_counter() - started,
        vertex_offsets=packed.vertex_offsets, sphere_offsets=packed.sphere_offsets,
        sphere_owner=packed.owner, skipped_rows=int(count - processed))
