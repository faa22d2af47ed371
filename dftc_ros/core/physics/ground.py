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
from dftc_ros.core.physics.vertex_contact import push_along_normal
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


@njit(cache=True, nogil=True)
def vertex_ground_correction(positions, velocities, inv_masses, dt, normal, height, stiffness,
                             damping, theta, impulses, push):
    """Apply the ground over one step of ``dt`` seconds, per vertex, with per-vertex springs.

    The deformable body's ground (see implicit_ground_correction for the idea). stiffness,
    damping: (M,) float64, N/m and N s/m of each vertex's spring and dashpot. theta: how far
    the integrator moves a vertex by a constant force f over the step, ``theta dt^2 f / m``:
    1 after symplectic Euler (its position update uses the end velocity), 1/2 after RK4.

    push: (M,) float64 N, in and out: the normal ground force the explicit step already
    applied as a constant force (the integrators add ``push n`` to the forces; the last
    substep's ground force, so a resting body's step is balanced). The correction is backward
    Euler in the end state on the vertex's own mass, from the free state (the step without
    its push: depth ``d_f = d + theta dt^2 push / m``, normal speed ``v_f = v_n - dt push /
    m``): ``f (1 + dt c / m + theta dt^2 k / m) = k d_f - c v_f``, ``f >= 0`` (never a pull;
    0 when the free state is off the plane), moving the vertex by ``theta dt^2 (f - push) /
    m`` and changing its normal speed by ``dt (f - push) / m``, as the integrator does with a
    constant force. Position and velocity so take the same force (theta 1/2 after RK4 is
    Newmark gamma 1, beta 1/2, whose step only dissipates), and the static solution ``k d =
    load`` is the fixed point with no velocity left. (Setting the normal speed of a pushed
    vertex to its mean over the step after RK4, as this did before, halved the normal
    acceleration and created energy: a resting body's kinetic energy did not decay.) When
    that force would carry the vertex past the plane (a damped impact), the force is the
    one that ends the step on the plane, ``f = m d_f / (theta dt^2)``: an inelastic landing
    that keeps position and velocity consistent and the normal speed smaller than the
    free one. The force becomes the next push (0 after a landing or off the plane).
    ``impulses`` (M,) float64 N s receives each vertex's normal ground impulse ``f dt``
    (added). Returns the number of vertices in contact.
    """
    n0 = normal[0]
    n1 = normal[1]
    n2 = normal[2]
    active = 0
    for i in range(positions.shape[0]):
        inv_m = inv_masses[i]
        if inv_m <= 0.0:
            push[i] = 0.0
            continue
        depth = height - (n0 * positions[i, 0] + n1 * positions[i, 1] + n2 * positions[i, 2])
        pushed = push[i]
        # the depth without this step's push: a light vertex's push alone can carry it off
        # the plane, which is no reason to let go
        reach = theta * dt * dt * inv_m
        free_depth = depth + reach * pushed
        if free_depth <= 0.0 and pushed <= 0.0:
            push[i] = 0.0
            continue
        total = 0.0
        if free_depth > 0.0:
            free_speed = n0 * velocities[i, 0] + n1 * velocities[i, 1] \
                + n2 * velocities[i, 2] - dt * inv_m * pushed
            k = stiffness[i]
            c = damping[i]
            total = max(0.0, (k * free_depth - c * free_speed) / (
                1.0 + dt * c * inv_m + reach * k))
            if free_depth - reach * total < 0.0:
                total = free_depth / reach  # ends the step on the plane
            active += 1
        push_along_normal(positions, velocities, i, n0, n1, n2, dt * inv_m * (total - pushed),
                          theta * dt)
        impulses[i] += total * dt
        push[i] = total if free_depth - reach * total > 0.0 else 0.0
    return active


@njit(cache=True, nogil=True)
def vertex_ground_energy(positions, normal, height, stiffness):
    """Return the energy (J) of per-vertex ground springs ((M,) N/m): sum of k_i d_i^2 / 2."""
    energy = 0.0
    for i in range(positions.shape[0]):
        depth = height - (normal[0] * positions[i, 0] + normal[1] * positions[i, 1]
                          + normal[2] * positions[i, 2])
        if depth > 0.0:
            energy += 0.5 * stiffness[i] * depth * depth
    return energy


def vertex_ground_parameters(plane: GroundPlane, rest_positions: np.ndarray, tets: np.ndarray,
                             masses: np.ndarray, omega_max: float):
    """Return per-vertex ground (stiffness N/m, damping N s/m), (M,) float64 each.

    The plane's stiffness and damping are per vertex of average surface area: each surface
    vertex gets them scaled by its lumped boundary area over the mean (a contact patch then
    pushes with a stiffness per area, whatever the vertex count). Floors make the ground
    mass-aware: every vertex gets at least ``m_i omega_max^2`` (the ground is as stiff as the
    body's highest rest mode, omega_max rad/s, so a heavy stiff body does not sink through a
    spring chosen for a soft one; the ground is implicit, so this costs no stability) and a
    dashpot of at least ``sqrt(k_i m_i)`` (damping ratio 1/2).
    """
    rest = np.asarray(rest_positions, dtype=np.float64)
    count = rest.shape[0]
    faces = np.sort(np.asarray(tets)[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]]
                    .reshape(-1, 3), axis=1)
    unique, counts = np.unique(faces, axis=0, return_counts=True)
    boundary = unique[counts == 1]
    a, b, c = (rest[boundary[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    lumped = np.zeros(count)
    np.add.at(lumped, boundary.ravel(), np.repeat(area / 3.0, 3))
    surface = lumped > 0.0
    mean = float(lumped[surface].mean()) if surface.any() else 1.0
    weight = lumped / mean
    stiffness = np.maximum(plane.stiffness * weight, masses * float(omega_max) ** 2)
    damping = np.maximum(plane.damping * weight, np.sqrt(stiffness * masses))
    return stiffness, damping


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
