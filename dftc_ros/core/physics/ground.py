"""Penalty ground plane acting on coarse vertices.

The plane is ``{x : normal . x = height}`` with the free side where ``normal . x > height``.
A vertex that penetrates by ``d = height - normal . x > 0`` receives the normal force
``f = max(0, k d - c (normal . v)) * normal``: a spring of stiffness ``k`` (N/m) and a dashpot
of damping ``c`` (N s/m) per vertex, clamped so that the ground pushes and never pulls. The
spring stores the energy ``k d^2 / 2`` (J); the dashpot only dissipates. There is no friction:
the plane is frictionless.
"""

from dataclasses import dataclass
import math
from typing import Tuple

from dftc_ros.core.errors import SceneError
from numba import njit
import numpy as np


@dataclass(frozen=True)
class GroundPlane:
    """Penalty ground plane.

    height: m, offset of the plane along ``normal``.
    stiffness: N/m per penetrating vertex, finite and >= 0.
    damping: N s/m per penetrating vertex, finite and >= 0.
    normal: (3,) unit vector pointing to the free side (default +z).
    """

    height: float = 0.0
    stiffness: float = 2.0e4
    damping: float = 20.0
    normal: Tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self):
        for field in ('height', 'stiffness', 'damping'):
            value = getattr(self, field)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise SceneError('ground', field, 'not a number', value, 'a finite number') \
                    from None
            if not math.isfinite(value) or (field != 'height' and value < 0.0):
                expected = 'finite' if field == 'height' else 'finite and >= 0'
                raise SceneError('ground', field, 'out of range', value, expected)
            object.__setattr__(self, field, value)
        normal = np.asarray(self.normal, dtype=np.float64).reshape(-1)
        length = float(np.linalg.norm(normal)) if normal.size == 3 else 0.0
        if normal.size != 3 or not np.all(np.isfinite(normal)) or length < 1e-12:
            raise SceneError('ground', 'normal', 'not a non-zero 3-vector', self.normal,
                             'three finite numbers, not all zero')
        object.__setattr__(self, 'normal', tuple(float(c) for c in normal / length))

    @classmethod
    def coerce(cls, plane) -> 'GroundPlane':
        """Return ``plane`` as a GroundPlane (accepts any object with height/stiffness/damping).

        ``None`` is returned unchanged (no ground).
        """
        if plane is None or isinstance(plane, cls):
            return plane
        return cls(height=plane.height, stiffness=plane.stiffness, damping=plane.damping,
                   normal=getattr(plane, 'normal', (0.0, 0.0, 1.0)))

    def normal_array(self) -> np.ndarray:
        """Return the unit normal as a (3,) float64 array."""
        return np.asarray(self.normal, dtype=np.float64)


@njit(cache=True, nogil=True)
def accumulate_ground_forces(positions, velocities, normal, height, stiffness, damping,
                             forces):
    """Add the ground force of every penetrating vertex to ``forces``; return how many.

    positions, velocities: (M, 3) float64, metres and m/s. normal: (3,) float64 unit.
    height: m. stiffness: N/m. damping: N s/m. forces: (M, 3) float64, N, updated in place.
    """
    n0 = normal[0]
    n1 = normal[1]
    n2 = normal[2]
    active = 0
    for i in range(positions.shape[0]):
        depth = height - (n0 * positions[i, 0] + n1 * positions[i, 1] + n2 * positions[i, 2])
        if depth > 0.0:
            normal_speed = n0 * velocities[i, 0] + n1 * velocities[i, 1] \
                + n2 * velocities[i, 2]
            magnitude = stiffness * depth - damping * normal_speed
            if magnitude > 0.0:
                forces[i, 0] += magnitude * n0
                forces[i, 1] += magnitude * n1
                forces[i, 2] += magnitude * n2
            active += 1
    return active


@njit(cache=True, nogil=True)
def ground_energy(positions, normal, height, stiffness):
    """Return the elastic energy (J) stored in the ground springs: sum of k d^2 / 2."""
    energy = 0.0
    for i in range(positions.shape[0]):
        depth = height - (normal[0] * positions[i, 0] + normal[1] * positions[i, 1]
                          + normal[2] * positions[i, 2])
        if depth > 0.0:
            energy += 0.5 * stiffness * depth * depth
    return energy


@njit(cache=True, nogil=True)
def implicit_ground_correction(positions, velocities, inv_masses, dt, normal, height,
                               stiffness, damping):
    """Apply the ground over one step of ``dt`` seconds implicitly, vertex by vertex.

    Called after an explicit step that left the ground out. For each free vertex (inverse mass
    > 0) it finds the normal velocity change ``dv`` of backward Euler for the vertex's own
    spring and dashpot with the end position moved by ``dt dv``:
    ``dv (1 + dt c / m + dt^2 k / m) = dt / m (k d - c v_n)``, ``d = height - n . x > 0``.
    A negative ``dv`` (the vertex leaves on its own) is dropped; a ``dv`` that would carry
    the vertex past the plane (where the spring lets go) is cut to ``d / dt``, ending the step
    on the plane. Then ``v += dv n`` and ``x += dt dv n``. Combined with symplectic Euler this
    is backward Euler for the one-sided ground springs, so they never limit the step.
    positions, velocities: (M, 3) float64 m, m/s, updated. inv_masses: (M,) float64 1/kg.
    Returns the number of vertices in contact.
    """
    n0 = normal[0]
    n1 = normal[1]
    n2 = normal[2]
    active = 0
    for i in range(positions.shape[0]):
        inv_m = inv_masses[i]
        if inv_m <= 0.0:
            continue
        depth = height - (n0 * positions[i, 0] + n1 * positions[i, 1] + n2 * positions[i, 2])
        if depth <= 0.0:
            continue
        normal_speed = n0 * velocities[i, 0] + n1 * velocities[i, 1] + n2 * velocities[i, 2]
        change = dt * inv_m * (stiffness * depth - damping * normal_speed) / (
            1.0 + dt * damping * inv_m + dt * dt * stiffness * inv_m)
        if change <= 0.0:
            continue  # the vertex leaves fast enough on its own: no push
        if depth - dt * change < 0.0:
            # Backward Euler would overshoot the plane, where the spring lets go: the
            # solution is the impulse that ends the step exactly on the plane.
            change = depth / dt
        velocities[i, 0] += change * n0
        velocities[i, 1] += change * n1
        velocities[i, 2] += change * n2
        positions[i, 0] += dt * change * n0
        positions[i, 1] += dt * change * n1
        positions[i, 2] += dt * change * n2
        active += 1
    return active


def ground_forces(positions: np.ndarray, velocities: np.ndarray, plane: GroundPlane):
    """Return ``(forces (M, 3) float64 N, penetrating vertex count)`` of ``plane``.

    positions: (M, 3) float64, metres; velocities: (M, 3) float64, m/s.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    velocities = np.ascontiguousarray(velocities, dtype=np.float64)
    forces = np.zeros_like(positions)
    active = accumulate_ground_forces(positions, velocities, plane.normal_array(),
                                      plane.height, plane.stiffness, plane.damping, forces)
    return forces, int(active)
