"""A minimal 6-DOF rigid body for scene objects of kind ``rigid``.

Mass properties come from the coarse tet mesh and the density (exact for a uniform polyhedron
of tetrahedra). The state is the centre of mass ``p`` (m, world), the orientation quaternion
``q`` (x, y, z, w: the ROS order), the linear velocity ``v`` (m/s) of the centre of mass and
the angular momentum ``L`` (kg m^2/s, world). A vertex is at ``x_i = R(q) (r_i - c) + p`` with
``r_i`` its rest position and ``c`` the rest centre of mass, so :attr:`RigidBody.positions`
gives the coarse vertices in the same form as a deformable body.

Integration (semi-implicit Euler, per substep h): forces and torques at the current pose,
``v += h F / m``, ``L += h tau``, ``omega = I_world^-1 L``, ``q = exp(h omega / 2) q``,
``p += h v``. Without torque, L is conserved exactly. External forces are per coarse vertex
and constant over a step (their net force and torque about the centre of mass are taken at
the step start); gravity acts at the centre of mass; the ground plane acts at the coarse
surface vertices every substep. The substep is chosen from the ground stiffness and damping
seen by the vertices near the plane (at most ``max_substeps``); a non-finite or
energy-gaining step is undone and retried with 4x the substeps, then refused.
"""

import math
from typing import NamedTuple, Optional, Tuple

from dftc_ros.core.errors import DftcError, MeshError
from dftc_ros.core.physics.fem import prepare_tets
from dftc_ros.core.physics.ground import accumulate_ground_forces, ground_energy, GroundPlane
import numpy as np


class MassProperties(NamedTuple):
    """Mass properties of a uniform solid.

    mass: kg. center: (3,) m, rest frame. inertia: (3, 3) kg m^2 about the centre, rest
    frame axes. volume: m^3.
    """

    mass: float
    center: np.ndarray
    inertia: np.ndarray
    volume: float


def mass_properties(rest_positions: np.ndarray, tets: np.ndarray, density: float,
                    source: str = 'rigid body') -> MassProperties:
    """Return the MassProperties of a uniform solid made of tets.

    rest_positions: (M, 3) float64 m; tets: (T, 4); density: kg/m^3 > 0. Uses the exact
    second moment of a tet, ``vol / 20 (sum_i x_i x_i^T + (sum_i x_i)(sum_i x_i)^T)``.
    """
    if not (math.isfinite(density) and density > 0.0):
        raise MeshError(source, f'density {density!r}', 'expected a finite density > 0 kg/m^3')
    geometry = prepare_tets(rest_positions, tets, source)
    corners = np.asarray(rest_positions, dtype=np.float64)[geometry.tets]
    volumes = geometry.rest_volumes
    volume = float(volumes.sum())
    mass = density * volume
    center = (volumes[:, None] * corners.mean(axis=1)).sum(axis=0) / volume
    local = corners - center
    sums = local.sum(axis=1)
    second = np.einsum('t,tki,tkj->ij', volumes, local, local) \
        + np.einsum('t,ti,tj->ij', volumes, sums, sums)
    second *= density / 20.0
    inertia = np.trace(second) * np.eye(3) - second
    inertia = 0.5 * (inertia + inertia.T)
    if np.linalg.eigvalsh(inertia)[0] <= 0.0:
        raise MeshError(source, 'inertia tensor is not positive definite',
                        'is the body flat?')
    return MassProperties(mass, center, inertia, volume)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Return the (3, 3) rotation of the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the Hamilton product a * b of quaternions in (x, y, z, w) order."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def rotation_quaternion(rotation_vector: np.ndarray) -> np.ndarray:
    """Return the unit quaternion (x, y, z, w) of a rotation vector (3,) (axis * angle, rad)."""
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-12:
        half = 0.5 * np.asarray(rotation_vector, dtype=np.float64)
        q = np.array([half[0], half[1], half[2], 1.0])
        return q / np.linalg.norm(q)
    axis = np.asarray(rotation_vector, dtype=np.float64) / angle
    return np.concatenate([axis * math.sin(0.5 * angle), [math.cos(0.5 * angle)]])


class RigidStepReport(NamedTuple):
    """What one RigidBody.step did.

    ok: advanced by dt. substeps: of the accepted attempt. energy: J at the end (kinetic +
    gravity + ground). events: what happened, in words.
    """

    ok: bool
    substeps: int
    energy: float
    events: Tuple[str, ...]


def _vector(value, size, what):
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    if array.size != size or not np.all(np.isfinite(array)):
        raise DftcError(f'{what}: {np.asarray(value).tolist()!r}; expected {size} finite '
                        'numbers')
    return array


class RigidBody:
    """A free rigid body moving its coarse vertices.

    rest_positions: (M, 3) float64 m; tets: (T, 4); density: kg/m^3.
    gravity: (3,) m/s^2. ground: None or ground.GroundPlane (or anything with height,
    stiffness, damping). surface_vertices: (K,) indices where the ground acts (default all).
    position: (3,) m, world position of the rest frame's origin; orientation: (x, y, z, w)
    unit quaternion of the rest frame. linear_velocity: (3,) m/s of the centre of mass;
    angular_velocity: (3,) rad/s, world. safety: fraction of the stable substep used.
    """

    def __init__(self, rest_positions, tets, density: float, gravity=(0.0, 0.0, -9.81),
                 ground=None, surface_vertices=None, position=(0.0, 0.0, 0.0),
                 orientation=(0.0, 0.0, 0.0, 1.0), linear_velocity=(0.0, 0.0, 0.0),
                 angular_velocity=(0.0, 0.0, 0.0), safety: float = 0.5,
                 max_substeps: int = 1000, name: str = 'rigid body'):
        self.name = name
        self.rest_positions = np.array(rest_positions, dtype=np.float64)
        self.properties = mass_properties(self.rest_positions, tets, float(density), name)
        self.mass = self.properties.mass
        self.body_inertia = self.properties.inertia
        self.body_inertia_inverse = np.linalg.inv(self.body_inertia)
        self._offsets = self.rest_positions - self.properties.center
        count = self.rest_positions.shape[0]
        self.surface_vertices = (np.arange(count) if surface_vertices is None else
                                 np.unique(np.asarray(surface_vertices, dtype=np.int64)))
        if self.surface_vertices.size and (self.surface_vertices[0] < 0
                                           or self.surface_vertices[-1] >= count):
            raise DftcError(f'{name}: surface vertex index out of range [0, {count})')
        self.gravity = _vector(gravity, 3, f'{name}: gravity')
        self.ground = GroundPlane.coerce(ground)
        self.safety = float(safety)
        self.max_substeps = int(max_substeps)
        q = _vector(orientation, 4, f'{name}: orientation')
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-6:
            raise DftcError(f'{name}: orientation {q.tolist()} has norm {norm:.6g}; expected a '
                            'unit quaternion (x, y, z, w)')
        rotation = quaternion_to_matrix(q / norm)
        centre = rotation @ self.properties.center + _vector(position, 3, f'{name}: position')
        self._initial = (centre, q / norm, _vector(linear_velocity, 3,
                                                   f'{name}: linear_velocity'),
                         _vector(angular_velocity, 3, f'{name}: angular_velocity'))
        self._radius = float(np.max(np.linalg.norm(self._offsets, axis=1)))
        self.reset()

    def reset(self) -> None:
        """Return to the initial pose and velocities."""
        centre, q, v, omega = self._initial
        self.center = centre.copy()
        self.orientation = q.copy()
        self.linear_velocity = v.copy()
        self.angular_momentum = self.world_inertia() @ omega
        self.time = 0.0

    # --- state ---------------------------------------------------------------------------

    def rotation(self) -> np.ndarray:
        """(3, 3) current rotation matrix (rest frame -> world)."""
        return quaternion_to_matrix(self.orientation)

    def world_inertia(self, rotation: Optional[np.ndarray] = None) -> np.ndarray:
        """(3, 3) inertia tensor about the centre of mass in world axes, kg m^2."""
        r = self.rotation() if rotation is None else rotation
        return r @ self.body_inertia @ r.T

    @property
    def angular_velocity(self) -> np.ndarray:
        """(3,) rad/s, world frame."""
        r = self.rotation()
        return r @ (self.body_inertia_inverse @ (r.T @ self.angular_momentum))

    @property
    def positions(self) -> np.ndarray:
        """(M, 3) float64 world positions of the coarse vertices, metres."""
        return self._offsets @ self.rotation().T + self.center

    @property
    def velocities(self) -> np.ndarray:
        """(M, 3) float64 world velocities of the coarse vertices, m/s."""
        arm = self._offsets @ self.rotation().T
        return self.linear_velocity + np.cross(self.angular_velocity, arm)

    @property
    def pose(self):
        """(position (3,) m of the rest frame origin, orientation (x, y, z, w))."""
        return self.center - self.rotation() @ self.properties.center, self.orientation.copy()

    def energy(self) -> float:
        """Kinetic + gravity (relative to the origin) + ground spring energy, J."""
        omega = self.angular_velocity
        kinetic = 0.5 * self.mass * float(self.linear_velocity @ self.linear_velocity) \
            + 0.5 * float(omega @ self.angular_momentum)
        energy = kinetic - self.mass * float(self.gravity @ self.center)
        if self.ground is not None:
            x = self.positions[self.surface_vertices]
            energy += float(ground_energy(x, self.ground.normal_array(), self.ground.height,
                                          self.ground.stiffness))
        return energy

    # --- stepping ------------------------------------------------------------------------

    def _ground_wrench(self, rotation, omega):
        arm = self._offsets[self.surface_vertices] @ rotation.T
        x = arm + self.center
        v = self.linear_velocity + np.cross(omega, arm)
        forces = np.zeros_like(x)
        plane = self.ground
        accumulate_ground_forces(x, v, plane.normal_array(), plane.height, plane.stiffness,
                                 plane.damping, forces)
        return forces.sum(axis=0), np.cross(arm, forces).sum(axis=0)

    def _substeps(self, dt: float) -> int:
        if self.ground is None or self.ground.stiffness <= 0.0:
            return 1
        normal = self.ground.normal_array()
        x = self.positions[self.surface_vertices]
        omega = self.angular_velocity
        reach = (float(np.linalg.norm(self.linear_velocity))
                 + float(np.linalg.norm(omega)) * self._radius) * dt \
            + 0.5 * float(np.linalg.norm(self.gravity)) * dt * dt
        near = int(np.count_nonzero(x @ normal - self.ground.height < reach + 1e-9))
        if near == 0:
            return 1
        inertia_min = float(np.linalg.eigvalsh(self.body_inertia)[0])
        compliance = 1.0 / self.mass + self._radius ** 2 / inertia_min
        omega_sq = near * self.ground.stiffness * compliance
        rate = near * self.ground.damping * compliance
        limit = self.safety * 4.0 / (rate + math.sqrt(rate * rate + 4.0 * omega_sq))
        return max(1, math.ceil(dt / limit - 1e-9))

    def step(self, dt: float, external_forces: Optional[np.ndarray] = None) -> RigidStepReport:
        """Advance by ``dt`` seconds; external_forces: (M, 3) float64 N per coarse vertex."""
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise DftcError(f'{self.name}: step dt={dt!r}; expected a finite dt > 0 s')
        force = self.mass * self.gravity
        torque = np.zeros(3)
        if external_forces is not None:
            external = np.asarray(external_forces, dtype=np.float64)
            if external.shape != self.rest_positions.shape or not np.all(np.isfinite(external)):
                raise DftcError(f'{self.name}: external_forces must be finite with shape '
                                f'{self.rest_positions.shape}; got {external.shape}')
            arm = self._offsets @ self.rotation().T
            force = force + external.sum(axis=0)
            torque = np.cross(arm, external).sum(axis=0)
        events = []
        substeps = self._substeps(dt)
        if substeps > self.max_substeps:
            events.append(f'ground needs {substeps} substeps; capped at {self.max_substeps}')
            substeps = self.max_substeps
        start = (self.center.copy(), self.orientation.copy(), self.linear_velocity.copy(),
                 self.angular_momentum.copy())
        start_energy = self.energy()
        work_scale = float(np.linalg.norm(force) * (np.linalg.norm(self.linear_velocity) * dt
                                                    + 1e-3 * self._radius)
                           + np.linalg.norm(torque) * dt
                           * (np.linalg.norm(self.angular_velocity) + 1.0))
        scale = abs(start_energy) + 0.5 * self.mass * float(
            self.linear_velocity @ self.linear_velocity) + self.mass * float(
                np.linalg.norm(self.gravity)) * self._radius + work_scale + 1e-12
        for attempt in range(2):
            count = substeps * (4 ** attempt)
            ok = self._run(dt / count, count, force, torque)
            if ok:
                end_energy = self.energy()
                work = float((force - self.mass * self.gravity)
                             @ (self.center - start[0])) + float(np.linalg.norm(torque)) * dt \
                    * float(np.linalg.norm(self.angular_velocity))
                if end_energy - start_energy - abs(work) <= 0.25 * scale:
                    self.time += dt
                    return RigidStepReport(True, count, end_energy, tuple(events))
                events.append(f'{count} substeps: energy grew by '
                              f'{end_energy - start_energy:.3g} J; retrying')
            else:
                events.append(f'{count} substeps: state became non-finite; retrying')
            self.center, self.orientation, self.linear_velocity, self.angular_momentum = (
                a.copy() for a in start)
        events.append('refused: state left at the step start')
        return RigidStepReport(False, 0, start_energy, tuple(events))

    def _run(self, h: float, count: int, force: np.ndarray, torque: np.ndarray) -> bool:
        for _ in range(count):
            rotation = self.rotation()
            inertia_inv = rotation @ self.body_inertia_inverse @ rotation.T
            omega = inertia_inv @ self.angular_momentum
            total_force = force
            total_torque = torque
            if self.ground is not None:
                ground_force, ground_torque = self._ground_wrench(rotation, omega)
                total_force = total_force + ground_force
                total_torque = total_torque + ground_torque
            self.linear_velocity = self.linear_velocity + h * total_force / self.mass
            self.angular_momentum = self.angular_momentum + h * total_torque
            omega = inertia_inv @ self.angular_momentum
            q = quaternion_multiply(rotation_quaternion(h * omega), self.orientation)
            self.orientation = q / np.linalg.norm(q)
            self.center = self.center + h * self.linear_velocity
            if not (np.all(np.isfinite(self.center)) and np.all(np.isfinite(self.orientation))
                    and np.all(np.isfinite(self.linear_velocity))
                    and np.all(np.isfinite(self.angular_momentum))):
                return False
        return True
