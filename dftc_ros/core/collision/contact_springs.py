"""Per-vertex contact springs: what the FEM substeps need to re-evaluate contact in the cycle.

The collision answer's forces are held constant over the whole cycle ``dt`` (backward Euler
per contact, contact_model), which caps what a light contact can carry at ``m / dt^2``: a
0.2 kg mm-scale torus sank through a puck's rim. :func:`contact_springs` turns the same
active contacts into a linear spring and dashpot per coarse vertex, spread like the forces
(the V_i mass weights, divided by the vertex sharing of the averaging):

* ``springs[v, 0:3]`` -- the spring force ``sum w k d n`` at the queried state, N, on v;
* ``springs[v, 3]`` -- the stiffness ``sum w k``, N/m, along that force;
* ``springs[v, 4]`` -- the damping ``sum w c``, N s/m;
* ``springs[v, 5]`` -- ``sum w k s_o``, N/s: the stiffness-weighted speed ``s_o`` of the
  other side (its V_j's mass-weighted velocity) along the force on v, so
  ``springs[v, 5] / springs[v, 3]`` is how fast v's contact plane moves (m/s). The plane
  moves with the other side, not with v: a plane that followed v's own velocity (its
  deviation from its V_i's mean) pushed a vibrating vertex along and pumped energy in (a
  ring resting on a rim slid off, two blobs froze on the energy check).

The physics treats each vertex's springs as a plane moving with the other side
(physics.vertex_contact) and applies them per substep with backward Euler on the vertex's
own mass, so a vertex sinking further feels more force within the cycle and the static
stiffness is the material's ``k``, not ``m / dt^2``. k and c are the response's own
(the material estimate of contact_model and its auto damping on the real reduced mass).
"""

from dftc_ros.core.physics.vertex_contact import PLANE_FIELDS
from numba import njit
import numpy as np

#: Columns of a springs array (module docstring).
SPRING_FIELDS = 6


@njit(cache=True, nogil=True)
def contact_springs(contacts, depth, normal, pair_stiffness, pair_damping, assoc_start,
                    assoc_vertices, assoc_weights, inverse_mass, limits, velocities, uses,
                    springs):
    """Write the per-vertex springs of the active contacts into ``springs`` ((M, 6), zeroed).

    contacts (A, 3) int32, depth (A,) m, normal (A, 3): the response's active contacts
    (ContactResponse); pair_stiffness / pair_damping (P,): N/m and N s/m per traversal pair
    (contacts[:, 2]); assoc_*: the TreeSet's V_i and their mass weights; inverse_mass (S,)
    1/kg and limits (5,): contact_model.contact_limits (empty inverse_mass: the pair damping
    as given); velocities (M, 3) m/s; uses (M,) scratch. Returns the vertices with a spring.
    """
    count = contacts.shape[0]
    springs[:] = 0.0
    uses[:] = 0.0
    for k in range(count):
        for side in range(2):
            s = contacts[k, side]
            for j in range(assoc_start[s], assoc_start[s + 1]):
                uses[assoc_vertices[j]] += 1.0
    for k in range(count):
        a = contacts[k, 0]
        b = contacts[k, 1]
        pair = contacts[k, 2]
        k_c = pair_stiffness[pair]
        c_c = pair_damping[pair]
        if inverse_mass.shape[0] > 0:
            inv = inverse_mass[a] + inverse_mass[b]
            if inv > 0.0 and limits[4] > 0.0:
                c_c = max(limits[2] * k_c, limits[3] * np.sqrt(k_c / inv))
        nx = normal[k, 0]
        ny = normal[k, 1]
        nz = normal[k, 2]
        speed_a = 0.0   # each side's mean velocity along n
        speed_b = 0.0
        sharing = 0.0
        for side in range(2):
            s = a if side == 0 else b
            start = assoc_start[s]
            stop = assoc_start[s + 1]
            total = 0.0
            speed = 0.0
            for j in range(start, stop):
                v = assoc_vertices[j]
                speed += assoc_weights[j] * (
                    velocities[v, 0] * nx + velocities[v, 1] * ny + velocities[v, 2] * nz)
                total += uses[v]
            if side == 0:
                speed_a = speed
            else:
                speed_b = speed
            sharing += 0.5 * total / max(stop - start, 1)
        if sharing <= 0.0:
            continue
        spring = k_c * depth[k] / sharing
        stiff = k_c / sharing
        damp = c_c / sharing
        for side in range(2):
            s = a if side == 0 else b
            sign = -1.0 if side == 0 else 1.0
            # the other side's speed along the force on this side (-n on a, +n on b)
            other = sign * (speed_b if side == 0 else speed_a)
            for j in range(assoc_start[s], assoc_start[s + 1]):
                v = assoc_vertices[j]
                w = assoc_weights[j]
                springs[v, 0] += sign * w * spring * nx
                springs[v, 1] += sign * w * spring * ny
                springs[v, 2] += sign * w * spring * nz
                springs[v, 3] += w * stiff
                springs[v, 4] += w * damp
                springs[v, 5] += w * stiff * other
    touched = 0
    for v in range(springs.shape[0]):
        if springs[v, 3] > 0.0:
            touched += 1
    return touched


def contact_springs_reference(contacts, depth, normal, pair_stiffness, pair_damping,
                              assoc_start, assoc_vertices, assoc_weights, inverse_mass, limits,
                              velocities, vertex_count):
    """Return the (M, 6) springs of :func:`contact_springs` (plain numpy, for tests)."""
    springs = np.zeros((vertex_count, SPRING_FIELDS))
    uses = np.zeros(vertex_count)
    members = [assoc_vertices[assoc_start[s]:assoc_start[s + 1]]
               for s in range(len(assoc_start) - 1)]
    weights = [assoc_weights[assoc_start[s]:assoc_start[s + 1]]
               for s in range(len(assoc_start) - 1)]
    for a, b, _ in contacts:
        np.add.at(uses, members[a], 1.0)
        np.add.at(uses, members[b], 1.0)
    for (a, b, pair), d, n in zip(contacts, depth, normal):
        k_c, c_c = pair_stiffness[pair], pair_damping[pair]
        if len(inverse_mass):
            inv = inverse_mass[a] + inverse_mass[b]
            if inv > 0.0 and limits[4] > 0.0:
                c_c = max(limits[2] * k_c, limits[3] * np.sqrt(k_c / inv))
        speed = {a: weights[a] @ (velocities[members[a]] @ n),
                 b: weights[b] @ (velocities[members[b]] @ n)}
        sharing = 0.5 * (uses[members[a]].mean() + uses[members[b]].mean())
        for s, other, sign in ((a, b, -1.0), (b, a, 1.0)):
            for v, w in zip(members[s], weights[s]):
                springs[v, :3] += sign * w * k_c * d / sharing * n
                springs[v, 3] += w * k_c / sharing
                springs[v, 4] += w * c_c / sharing
                springs[v, 5] += w * k_c / sharing * sign * speed[other]
    return springs


def spring_planes(springs: np.ndarray, positions: np.ndarray):
    """Return one object's springs ((M, 6)) as contact planes at the query state.

    positions: (M, 3) m, the state the answer was made on. Returns ``(vertex_ids, planes)``:
    (S,) int32 local indices of the vertices with a spring and (S, PLANE_FIELDS) float64
    (physics.vertex_contact): normal times stiffness ``k s / |s|``, offset ``|s| / k + n .
    x``, damping and plane speed ``springs[5] / k``. The physics loads them at its step start
    whatever its state is then (a pipelined physics steps a later state than the one queried).
    """
    stiffness = springs[:, 3]
    size = np.sqrt(np.einsum('ij,ij->i', springs[:, :3], springs[:, :3]))
    ids = np.flatnonzero((stiffness > 0.0) & (size > 0.0)).astype(np.int32)
    k = stiffness[ids]
    normal = springs[ids, :3] / size[ids, None]
    planes = np.empty((ids.shape[0], PLANE_FIELDS))
    planes[:, :3] = normal * k[:, None]
    planes[:, 3] = size[ids] / k + np.einsum('ij,ij->i', normal, positions[ids])
    planes[:, 4] = springs[ids, 4]
    planes[:, 5] = springs[ids, 5] / k
    return ids, planes


class AnswerSprings:
    """The springs of a collision world's answers, in reused buffers (one per world).

    trees: the world's TreeSet; weights: its V_i mass weights; limits: contact_model
    .contact_limits' (inverse_mass, limits); stiffness, damping: (N, N) N/m and N s/m per
    tree-slot pair, as the fused query reads them.
    """

    def __init__(self, trees, weights, limits, stiffness, damping):
        packed = trees.packed
        self._packed = packed
        self._weights = weights
        self._inverse_mass, self._limits = limits
        self._stiffness = stiffness
        self._damping = damping
        vertices = int(packed.vertex_offsets[-1])
        self.springs = np.zeros((vertices, SPRING_FIELDS))
        self._uses = np.zeros(vertices)

    def compute(self, response, pairs, velocities) -> np.ndarray:
        """Return the (M, 6) springs (global vertex numbering) of one answer's response.

        response: ContactResponse (or None: no contact); pairs: the traversal's (P, 2) slot
        pairs; velocities: (M, 3) m/s of the tree objects, in slot order.
        """
        if response is None or response.contacts.shape[0] == 0:
            self.springs[:] = 0.0
            return self.springs
        pair_stiffness = self._stiffness[pairs[:, 0], pairs[:, 1]]
        pair_damping = self._damping[pairs[:, 0], pairs[:, 1]]
        packed = self._packed
        contact_springs(response.contacts, response.depth, response.normal, pair_stiffness,
                        pair_damping, packed.assoc_start, packed.assoc_vertices,
                        self._weights, self._inverse_mass, self._limits, velocities,
                        self._uses, self.springs)
        return self.springs

    def warm_up(self) -> None:
        """Compile (or load) the springs kernel for the answers' types: no stall at a contact."""
        packed = self._packed
        contact_springs(np.zeros((0, 3), dtype=np.int32), np.zeros(0), np.zeros((0, 3)),
                        np.zeros(1), np.zeros(1), packed.assoc_start, packed.assoc_vertices,
                        self._weights, self._inverse_mass, self._limits,
                        np.zeros((self.springs.shape[0], 3)), self._uses, self.springs)

    def of(self, slot: int) -> np.ndarray:
        """Return the (M_o, 6) view of one tree slot's springs (after :meth:`compute`)."""
        offsets = self._packed.vertex_offsets
        return self.springs[offsets[slot]:offsets[slot + 1]]


def sprung_contact(contact, vertex_ids: np.ndarray, planes: np.ndarray, positions: np.ndarray):
    """Return ``contact`` (answer.ObjectContact) with its sprung vertices' spring forces.

    vertex_ids, planes: the object's contact planes (:func:`spring_planes`); positions: (M, 3)
    m, the state answered. Each sprung vertex's force becomes its spring's ``k d n`` at that
    state (d = offset - n . x, >= 0), the force a physics that re-evaluates the contact in
    its substeps starts the step with (the held force is smaller: it is capped by the mass
    over the cycle); the net force and the torque about the centre of mass follow.
    """
    from dataclasses import replace

    stiffness = np.sqrt(np.einsum('ij,ij->i', planes[:, :3], planes[:, :3]))
    normal = planes[:, :3] / stiffness[:, None]
    depth = np.maximum(planes[:, 3] - np.einsum('ij,ij->i', normal, positions[vertex_ids]),
                       0.0)
    forces = np.array(contact.forces, dtype=np.float64)
    forces[vertex_ids] = (stiffness * depth)[:, None] * normal
    arms = positions - contact.center_of_mass
    return replace(contact, forces=forces, net_force=forces.sum(axis=0),
                   net_torque=np.cross(arms, forces).sum(axis=0))
