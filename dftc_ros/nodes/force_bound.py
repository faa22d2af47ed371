"""The collision node's own bound on what it emits: no per-vertex force above the consumer's.

The physics node drops a whole ``scene_forces`` answer that holds one per-vertex force above
its ``max_force_per_vertex`` (an implausible foreign message must not throw a body across the
scene). Our own collision node must therefore never send one: a deep kinematic press (a tool
driven into a block while no collision node answered yet) makes penalty forces grow with the
depth, and if every answer were dropped the tool would stay inside the block with no force at
all. The collision node scales each vertex force above its own ``max_force_per_vertex`` (same
default) down to that norm, keeping its direction, counts the clamped vertices and sends the
wrench of the forces it sends.
"""

from dataclasses import replace
from typing import Tuple

import numpy as np

#: Clamped forces end this much (relative) below the bound, so that rounding never puts
#: their norm above it where the physics node checks it.
SAFETY = 1e-9


def clamp_vertex_forces(forces: np.ndarray, bound: float) -> Tuple[np.ndarray, int, float]:
    """Scale every row of ``forces`` (M, 3) whose norm exceeds ``bound`` down to ``bound``.

    (To ``bound * (1 - SAFETY)`` exactly: the norm is then at most ``bound`` after rounding.)

    Returns ``(forces, clamped, largest)``: the input array itself when no row exceeds the
    bound (no copy), else a clamped copy; how many rows were scaled; the largest norm before
    clamping (0.0 for no rows). Rows that are not finite are left as they are (the writer
    refuses them).
    """
    if forces.shape[0] == 0:
        return forces, 0, 0.0
    squared = np.einsum('ij,ij->i', forces, forces)
    largest_squared = float(squared.max())
    if not largest_squared > bound * bound:
        return forces, 0, float(np.sqrt(largest_squared)) if largest_squared >= 0.0 else 0.0
    norms = np.sqrt(squared)
    over = norms > bound
    clamped = forces.copy()
    clamped[over] *= (bound * (1.0 - SAFETY) / norms[over])[:, None]
    return clamped, int(np.count_nonzero(over)), float(norms[over].max())


def bounded_contact(contact, positions: np.ndarray, bound: float):
    """Return ``(contact, clamped, largest)`` with the contact's forces clamped to ``bound``.

    contact: an :class:`~dftc_ros.core.collision.collision_world.ObjectContact` (only its
    ``contact_vertices`` rows carry a force: only they are looked at); positions: the (M, 3)
    coarse vertex positions it answers. When a force was clamped, the returned
    contact carries the clamped forces and their net force and torque (about its centre of
    mass), so the wrench says what the physics node applies.
    """
    rows = contact.contact_vertices  # the only vertices with a force
    if rows.shape[0] == 0:
        return contact, 0, 0.0
    touched, clamped, largest = clamp_vertex_forces(contact.forces[rows], bound)
    if not clamped:
        return contact, 0, largest
    forces = contact.forces.copy()
    forces[rows] = touched
    arms = positions - contact.center_of_mass
    return (replace(contact, forces=forces, net_force=forces.sum(axis=0),
                    net_torque=np.cross(arms, forces).sum(axis=0)), clamped, largest)
