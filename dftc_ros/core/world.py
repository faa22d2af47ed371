"""The ROS-free simulation loop: a plan of what runs, a physics half and a collision half.

The two halves talk only through arrays, exactly what the ROS nodes exchange over topics:

* :class:`PhysicsWorld` owns the bodies. Per cycle it takes the latest per-coarse-vertex contact
  forces, steps every deformable (FEM) and rigid body, moves kinematic bodies (commanded or
  scripted pose) and leaves static bodies alone. It yields coarse vertex positions and
  velocities, and dense vertex positions on demand only.
* :class:`CollisionWorld` owns the sphere trees. Per query it takes every object's coarse
  positions and velocities, updates the spheres (the paper's heuristic or the conservative
  update for deformable bodies, an exact rigid transform for the others), rules pairs out with
  a broad phase, runs the time-critical traversal under the caller's budget and turns the answer
  into penalty forces and wrenches.
* :class:`Simulation` closes the loop in one process (the demo, reports and benchmarks).

:func:`plan_scene` decides once, from the scene, what each object needs (FEM, rigid dynamics or
just a pose; a sphere tree or not) and says why; the worlds keep counters that show it held.

The plan lives in :mod:`dftc_ros.core.plan` and the collision half in
:mod:`dftc_ros.core.collision.collision_world`; both are re-exported here.
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from dftc_ros.core.coarse.steering import (bind_barycentric, bind_rigid_links, steer_embedded,
                                           steer_rigid_links)
from dftc_ros.core.collision.collision_world import (  # noqa: F401 (re-exported)
    CollisionAnswer, CollisionCounters, CollisionWorld, ObjectContact)
from dftc_ros.core.collision.contact_model import contact_warnings, pair_contacts
from dftc_ros.core.collision.traversal import Budget
from dftc_ros.core.errors import DftcError
from dftc_ros.core.limits import command_twist, CommandLimits, CommandRefused
from dftc_ros.core.physics.batch_step import concurrent_bodies, step_bodies
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.rigid import quaternion_multiply, RigidBody, rotation_quaternion
from dftc_ros.core.plan import (DYNAMICS, fit_rigid_pose, ObjectPlan,  # noqa: F401
                                plan_scene, pose_matrix, prepare_scene, ScenePlan)
from dftc_ros.core.prepare import PreparedCache, PreparedObject
from dftc_ros.core.scene import Motion, Scene
import numpy as np


# --------------------------------------------------------------------------- pose helpers

#: The twist of a kinematic body outside its scripted motion (read-only, shared).
_STILL = np.zeros(3)
_STILL.flags.writeable = False


class PosedBody:
    """A kinematic or static body: its coarse vertices follow a pose, nothing is simulated.

    rest_positions: (M, 3) float64 metres in the object's frame. position (3,) metres and
    orientation (x, y, z, w) place that frame in the world; linear (m/s) and angular (rad/s)
    are the current twist (world frame, about the frame origin). ``motion`` is the scripted
    motion followed until the first pose command arrives.
    """

    def __init__(self, rest_positions, position, orientation, linear=(0.0, 0.0, 0.0),
                 angular=(0.0, 0.0, 0.0), motion: Optional[Motion] = None, static=False,
                 name: str = 'body'):
        self.name = name
        self.rest_positions = np.asarray(rest_positions, dtype=np.float64)
        self.static = static
        self.motion = motion
        self.position = np.asarray(position, dtype=np.float64).copy()
        self.orientation = np.asarray(orientation, dtype=np.float64).copy()
        self.linear = np.zeros(3) if static else np.asarray(linear, dtype=np.float64).copy()
        self.angular = np.zeros(3) if static else np.asarray(angular, dtype=np.float64).copy()
        self.commanded = False
        self._command_time: Optional[float] = None
        self._anchor: Optional[Tuple[float, np.ndarray, np.ndarray]] = None
        self._twist_until = math.inf
        #: Bounds on pose commands (speed, acceleration, stamps), see CommandLimits.
        self.limits = CommandLimits()
        self.time = 0.0
        self._arm_orientation: Optional[bytes] = None
        self._arm = None
        self._twist_arrays = None

    def rotation(self) -> np.ndarray:
        return pose_matrix(self.orientation)

    def _rotated_rest(self) -> np.ndarray:
        """(M, 3) rest positions turned by the current orientation (recomputed on a turn)."""
        key = self.orientation.tobytes()
        if key != self._arm_orientation:
            self._arm = self.rest_positions @ self.rotation().T
            self._arm_orientation = key
        return self._arm

    @property
    def positions(self) -> np.ndarray:
        """(M, 3) float64 world positions of the coarse vertices, metres (a new array)."""
        return self._rotated_rest() + self.position

    @property
    def velocities(self) -> np.ndarray:
        """(M, 3) float64 world velocities of the coarse vertices, m/s (a new array)."""
        arm = self._rotated_rest()
        out = np.empty_like(arm)
        out[...] = self.linear
        w = self.angular
        if w[0] != 0.0 or w[1] != 0.0 or w[2] != 0.0:  # + w x arm (np.cross: ~20 us)
            out[:, 0] += w[1] * arm[:, 2] - w[2] * arm[:, 1]
            out[:, 1] += w[2] * arm[:, 0] - w[0] * arm[:, 2]
            out[:, 2] += w[0] * arm[:, 1] - w[1] * arm[:, 0]
        return out

    def command(self, position, orientation, stamp: Optional[float] = None) -> None:
        """Set the pose (position (3,) m, unit quaternion xyzw); twist from the last commands.

        stamp: time of the command, seconds (its sim time); stamped commands in a row give
        the twist by finite difference over at least ``limits.min_interval`` (so contact
        damping sees the tool's speed), within the bounds of ``limits``
        (:class:`~dftc_ros.core.limits.CommandLimits`). An unstamped command sets the pose
        with zero twist.

        Raises:
            CommandRefused: the command breaks a bound (nothing changes, except that a stamp
                older than the held command also zeroes the twist: no stale velocity stays).

        """
        if self.static:
            raise DftcError(f'{self.name}: a static body takes no pose commands')
        position = np.asarray(position, dtype=np.float64)
        orientation = np.asarray(orientation, dtype=np.float64)
        orientation = orientation / np.linalg.norm(orientation)
        if stamp is None:
            self.linear = np.zeros(3)
            self.angular = np.zeros(3)
            self._anchor = None
        else:
            try:
                linear, angular, anchor = command_twist(
                    self.limits, self.time, stamp, self._anchor, self._command_time,
                    self.linear, position, orientation)
            except CommandRefused:
                if self._command_time is not None and stamp < self._command_time:
                    self.linear = np.zeros(3)
                    self.angular = np.zeros(3)
                raise
            if linear is not None:
                self.linear, self.angular = linear, angular
                self._twist_until = stamp + 2.0 * max(
                    stamp - (self._anchor[0] if self._anchor else stamp),
                    self.limits.min_interval)
            if anchor:
                self._anchor = (stamp, position, orientation)
        self.position = position
        self.orientation = orientation
        self._command_time = stamp
        self.commanded = True

    def advance(self, dt: float) -> None:
        """Follow the scripted motion over [time, time + dt] unless commands took over."""
        if self.static or self.commanded or self.motion is None:
            self.time += dt
            if self.commanded and self.time > self._twist_until:
                # no command for twice the last interval: the tool stopped, so does its twist
                self.linear = np.zeros(3)
                self.angular = np.zeros(3)
                self._twist_until = math.inf
            return
        start = max(self.time, self.motion.start)
        stop = min(self.time + dt, self.motion.stop)
        if stop > start:
            linear, angular, turning = self._motion_twist()
            self.linear = linear
            self.angular = angular
            span = stop - start
            self.position = self.position + linear * span
            if turning:  # a pure translation keeps the orientation (and the cached arm)
                turn = rotation_quaternion(angular * span)
                q = quaternion_multiply(turn, self.orientation)
                self.orientation = q / np.linalg.norm(q)
        else:
            self.linear = _STILL
            self.angular = _STILL
        self.time += dt

    def _motion_twist(self) -> Tuple[np.ndarray, np.ndarray, bool]:
        """Return the scripted (linear, angular) as read-only arrays and whether it turns."""
        twist = self.motion.twist
        cached = self._twist_arrays
        if cached is None or cached[0] is not twist:
            linear = np.array(twist.linear, dtype=np.float64)
            angular = np.array(twist.angular, dtype=np.float64)
            linear.flags.writeable = angular.flags.writeable = False
            cached = (twist, linear, angular, bool(angular.any()))
            self._twist_arrays = cached
        return cached[1], cached[2], cached[3]


# -------------------------------------------------------------------------------- physics

# What a world's body is (PhysicsWorld._kinds), and the concurrent step that did not run.
_FEM = 'fem'
_RIGID = 'rigid'
_POSED = 'posed'
_NOTHING_STEPPED: Dict[int, object] = {}


@dataclass
class PhysicsCounters:
    """How often each piece of work ran, per object (scene order).

    refused_steps: steps not taken (state left as it was). adapted_steps: steps taken another
    way than planned (fallback integrator, or a retry with more substeps after a blow-up).
    blowups: attempts stopped by the blow-up protection (non-finite state, speed bound, a
    vertex leaving the body's ball, energy growth), whether a retry then succeeded or not.
    contact_vertices: coarse vertices whose contact the last step re-evaluated in its
    substeps (physics.vertex_contact).
    """

    fem_steps: List[int]
    rigid_steps: List[int]
    pose_updates: List[int]
    dense_updates: List[int]
    refused_steps: List[int]
    substeps: List[int]
    adapted_steps: List[int] = field(default_factory=list)
    blowups: List[int] = field(default_factory=list)
    contact_vertices: List[int] = field(default_factory=list)


@dataclass
class PhysicsStep:
    """One physics cycle: time after it (s), step index, per-object reports and events.

    acting: per object the (M, 3) contact forces (N) that acted on its coarse vertices over
    the step when they differ from the ones given (contact planes re-evaluated in the
    substeps: each vertex's mean plane force; a refused step: zeros), else None (the
    given forces acted as given). :meth:`acting_forces` answers for every object.
    """

    time: float
    step: int
    reports: List[object]
    events: List[str] = field(default_factory=list)
    acting: List[Optional[np.ndarray]] = field(default_factory=list)
    given: Optional[Sequence[Optional[np.ndarray]]] = None

    def acting_forces(self, index: int) -> Optional[np.ndarray]:
        """Return object ``index``'s (M, 3) contact forces that acted (None: no force)."""
        if self.acting and self.acting[index] is not None:
            return self.acting[index]
        return None if self.given is None else self.given[index]


class PhysicsWorld:
    """Every object's dynamics; see the module docstring.

    scene: the validated Scene; prepared: its PreparedObject list (scene order).
    """

    def __init__(self, scene: Scene, prepared: Sequence[PreparedObject],
                 plan: Optional[ScenePlan] = None):
        self.scene = scene
        self.plan = plan or plan_scene(scene)
        self.prepared = list(prepared)
        self.names = [spec.name for spec in scene.objects]
        self.bodies = []
        n = len(scene.objects)
        self.counters = PhysicsCounters(*([0] * n for _ in range(9)))
        self._links: Dict[int, object] = {}
        for i, (spec, prep) in enumerate(zip(scene.objects, self.prepared)):
            self.bodies.append(self._make_body(i, spec, prep))
        self.warnings: List[str] = []
        for body in self.bodies:
            if isinstance(body, DeformableBody):
                self.warnings.extend(body.warnings)  # e.g. locking at nu >= 0.45
        #: Penalty parameters per collision pair (contact_model): auto or the scene's.
        self.contacts = pair_contacts(scene, self.prepared, self.plan)
        self.warnings.extend(contact_warnings(self.contacts, self.names, scene.time_step))
        self.time = 0.0
        self.step_index = 0
        #: Per body _FEM, _RIGID or _POSED, and the bodies stepped concurrently ([]: none).
        self._kinds = [_FEM if isinstance(b, DeformableBody) else
                       _RIGID if isinstance(b, RigidBody) else _POSED for b in self.bodies]
        self._concurrent = concurrent_bodies(self.bodies)

    def _make_body(self, index, spec, prep):
        rest = prep.coarse.vertices
        rotation = pose_matrix(spec.pose.orientation)
        origin = np.asarray(spec.pose.position, dtype=np.float64)
        world = rest @ rotation.T + origin
        linear = np.asarray(spec.velocity.linear, dtype=np.float64)
        angular = np.asarray(spec.velocity.angular, dtype=np.float64)
        dynamics = self.plan.objects[index].dynamics
        ground = self.scene.ground
        # a lattice coarse model holds more (or less) volume than the dense mesh: scale the
        # density so that the mass is density x dense volume (CoarseModel.density_scale)
        material = replace(
            spec.material, density=spec.material.density * prep.coarse.density_scale)
        if dynamics == 'fem':
            fixed = None
            if spec.fixed_below is not None:
                fixed = np.flatnonzero(world[:, 2] < spec.fixed_below)
                if fixed.size == 0:
                    raise DftcError(f'{self.scene.path}: objects[{index}].fixed_below '
                                    f'{spec.fixed_below} m is below every coarse vertex '
                                    f'(lowest at {world[:, 2].min():.4f} m)')
            velocities = linear + np.cross(angular, world - origin)
            return DeformableBody(rest, prep.coarse.tets, material, spec.integrator,
                                  gravity=self.scene.gravity, ground=ground, fixed=fixed,
                                  positions=world, velocities=velocities, name=spec.name)
        if dynamics == 'rigid':
            return RigidBody(rest, prep.coarse.tets, material.density,
                             gravity=self.scene.gravity, ground=ground,
                             surface_vertices=prep.coarse.surface_vertices, position=origin,
                             orientation=spec.pose.orientation, linear_velocity=linear,
                             angular_velocity=angular, name=spec.name)
        return PosedBody(rest, origin, spec.pose.orientation, linear, angular, spec.motion,
                         static=dynamics == 'static', name=spec.name)

    # --- state access -----------------------------------------------------------------

    def coarse_positions(self, index: int) -> np.ndarray:
        """(M, 3) float64 world coarse vertex positions of object ``index``, metres."""
        return self.bodies[index].positions

    def coarse_velocities(self, index: int) -> np.ndarray:
        """(M, 3) float64 world coarse vertex velocities of object ``index``, m/s."""
        return self.bodies[index].velocities

    def coarse_states(self) -> Tuple[List[np.ndarray], List[np.ndarray]]:
        """Positions and velocities of every object (scene order)."""
        # posed and rigid bodies build new arrays already; a deformable body's are copied
        positions = []
        velocities = []
        for body, kind in zip(self.bodies, self._kinds):
            if kind is _FEM:
                x, v = body.state_copies()
            else:
                x, v = body.positions, body.velocities
            positions.append(x)
            velocities.append(v)
        return positions, velocities

    def object_pose(self, index: int) -> Tuple[np.ndarray, np.ndarray]:
        """World (position (3,), quaternion xyzw) of object ``index``'s frame.

        For a deformable body: the best rigid fit of its coarse vertices to the rest shape.
        """
        body = self.bodies[index]
        if isinstance(body, PosedBody):
            return body.position.copy(), body.orientation.copy()
        if isinstance(body, RigidBody):
            return body.pose
        rotation, origin = fit_rigid_pose(self.prepared[index].coarse.vertices, body.positions)
        return origin, _matrix_to_quaternion(rotation)

    def dense_vertices(self, index: int, out: Optional[np.ndarray] = None) -> np.ndarray:
        """(N, 3) float64 world dense vertex positions of object ``index``, metres.

        Deformable bodies are steered through rigid links (Sec. 3.2) or their barycentric
        embedding (the object's ``steering``), bound on first use; the others are their rest
        mesh moved by their pose. Counts in dense_updates.
        """
        self.counters.dense_updates[index] += 1
        prep = self.prepared[index]
        body = self.bodies[index]
        if isinstance(body, DeformableBody):
            barycentric = self.scene.objects[index].steering == 'barycentric'
            links = self._links.get(index)
            if links is None:
                if barycentric:
                    links = bind_barycentric(prep.dense.vertices, prep.coarse.vertices,
                                             prep.coarse.tets)
                else:
                    links = bind_rigid_links(prep.dense.vertices, prep.coarse.vertices,
                                             prep.coarse.surface_vertices, source=prep.name)
                self._links[index] = links
            if barycentric:
                return steer_embedded(links, body.positions, out)
            result, _ = steer_rigid_links(links, body.positions, out)
            return result
        position, orientation = self.object_pose(index)
        result = prep.dense.vertices @ pose_matrix(orientation).T + position
        if out is not None:
            out[...] = result
            return out
        return result

    def command_pose(self, index: int, position, orientation,
                     stamp: Optional[float] = None) -> None:
        """Drive kinematic object ``index`` to a pose (see :meth:`PosedBody.command`)."""
        body = self.bodies[index]
        if not isinstance(body, PosedBody) or body.static:
            raise DftcError(f'{self.names[index]} is {self.scene.objects[index].kind}: only '
                            'kinematic objects take pose commands')
        body.command(position, orientation, stamp)

    # --- stepping ---------------------------------------------------------------------

    def step(self, contact_forces: Optional[Sequence[Optional[np.ndarray]]] = None,
             dt: Optional[float] = None,
             contact_springs: Optional[Sequence[Optional[tuple]]] = None,
             springs_age: float = 0.0) -> PhysicsStep:
        """Advance every object by ``dt`` (default: the scene's time step) seconds.

        contact_forces: per object (scene order) an (M, 3) float64 array of newtons on its
        coarse vertices, or None. Forces on kinematic and static bodies are not applied.
        contact_springs: per object ``(vertex_ids, planes)`` (CollisionWorld.contact_springs,
        physics.vertex_contact) or None: an explicit FEM body re-evaluates those contacts in
        every substep instead of holding their forces over the step (its planed vertices'
        entries of contact_forces are not applied). springs_age: s from the state the
        planes were made on to this step's start (a pipelined answer's age; 0 in lockstep).
        The forces that acted are the returned step's ``acting_forces``.
        """
        dt = self.scene.time_step if dt is None else float(dt)
        reports = []
        events = []
        c = self.counters
        planed = []
        for i, body in enumerate(self.bodies):
            if self._kinds[i] is _FEM:
                planes = None if contact_springs is None else contact_springs[i]
                c.contact_vertices[i] = body._buffers.load_contact_planes(planes, springs_age)
                if c.contact_vertices[i]:
                    planed.append(i)
        # large explicit bodies step together, in parallel over the bodies (or {}: serial)
        stepped = step_bodies(self.bodies, contact_forces, dt, chosen=self._concurrent) \
            if self._concurrent else _NOTHING_STEPPED
        for i, body in enumerate(self.bodies):
            forces = None if contact_forces is None else contact_forces[i]
            kind = self._kinds[i]
            if kind is _FEM:
                report = stepped[i] if i in stepped else body.step(dt, forces)
                c.fem_steps[i] += 1
                c.substeps[i] += report.substeps
                if not report.ok:
                    c.refused_steps[i] += 1
                elif report.outcome != 'ok':
                    c.adapted_steps[i] += 1
                c.blowups[i] += report.attempts - (1 if report.ok else 0)
                if report.events:
                    events.extend(f'{self.names[i]}: {e}' for e in report.events)
            elif kind is _RIGID:
                report = body.step(dt, forces)
                c.rigid_steps[i] += 1
                c.substeps[i] += report.substeps
                if not report.ok:
                    c.refused_steps[i] += 1
                if report.events:
                    events.extend(f'{self.names[i]}: {e}' for e in report.events)
            else:
                body.advance(dt)
                if not body.static:
                    c.pose_updates[i] += 1
                report = None
            reports.append(report)
        self.time += dt
        self.step_index += 1
        acting = []
        if planed:
            acting = [None] * len(self.bodies)
            for i in planed:
                held = None if contact_forces is None else contact_forces[i]
                report = reports[i]
                if not report.ok:
                    acting[i] = np.zeros((self.bodies[i].vertex_count, 3))
                elif report.integrator == self.bodies[i].integrator_name:
                    acting[i] = self.bodies[i]._buffers.acting_forces(dt, held)
                # else: the fallback took the step with the held forces
        return PhysicsStep(self.time, self.step_index, reports, events, acting,
                           contact_forces)


def _matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Return the unit quaternion (x, y, z, w) of a (3, 3) rotation matrix."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


# ----------------------------------------------------------------------------- closed loop

@dataclass
class CycleReport:
    """One closed-loop cycle: the collision answer on state k and the physics step to k+1."""

    answer: CollisionAnswer
    physics: PhysicsStep
    wall_s: float

    def net_force(self, index: int) -> np.ndarray:
        """Return the (3,) net contact force (N) that acted on object ``index`` over the step.

        With substep contact, the mean of the re-evaluated forces (PhysicsStep.acting),
        not the answer's force at the queried state; else the answer's net force.
        """
        acting = self.physics.acting[index] if self.physics.acting else None
        if acting is None:
            return self.answer.objects[index].net_force
        return acting.sum(axis=0)


class Simulation:
    """Physics and collision in one process, closed loop (no ROS).

    Each :meth:`cycle` answers the collision query on the current state, applies those forces
    and steps the physics once: the same order as the two ROS nodes in lockstep mode. A
    stalled answer (:attr:`CollisionAnswer.stalled`: no time was left for its response, its
    forces are unknown, not zero) does not release the contacts: the step applies the forces
    of the last answer that was not stalled again, if it is at most ``stalled_hold_steps``
    steps old (``stalled_held`` counts such steps; older, the stalled answer's 0 N apply).
    """

    def __init__(self, scene: Scene, prepared: Optional[Sequence[PreparedObject]] = None,
                 cache: Optional[PreparedCache] = None, tree_update: Optional[str] = None,
                 order: str = 'breadth_first', clock: Callable[[], float] = time.perf_counter,
                 stalled_hold_steps: int = 4):
        self.scene = scene
        self.plan = plan_scene(scene)
        self.prepared = list(prepared) if prepared is not None else prepare_scene(
            scene, cache, self.plan)
        self.physics = PhysicsWorld(scene, self.prepared, self.plan)
        self.collision = CollisionWorld(scene, self.prepared, self.plan, tree_update, order,
                                        clock)
        self.clock = clock
        self.last_answer: Optional[CollisionAnswer] = None
        #: steps that applied the previous forces again because their answer was stalled
        self.stalled_held = 0
        self.stalled_hold_steps = int(stalled_hold_steps)
        self._last_forces = None   # (step index, forces) of the last answer not stalled
        #: Re-evaluate contacts in the FEM substeps (physics.vertex_contact); False (the
        #: default, as the nodes' substep_contact / contact_springs) holds the answer's
        #: forces over the cycle. With it a light ring rests on a puck's rim the held force
        #: lets sink and test_world's two blobs bounce apart (restitution ~0.75, held
        #: ~0.83); CycleReport.net_force then reports the mean force that acted.
        self.substep_contact = False

    def warm_up(self) -> None:
        self.collision.warm_up()

    def cycle(self, budget: Optional[Budget] = None) -> CycleReport:
        start = self.clock()
        positions, velocities = self.physics.coarse_states()
        answer = self.collision.answer(positions, velocities, budget)
        objects = answer.objects
        forces_of = getattr(objects, 'forces', None)  # the forces alone (AnswerObjects)
        held = self._last_forces
        springs = None
        if answer.stalled and held is not None and (
                self.physics.step_index - held[0] <= self.stalled_hold_steps):
            forces = held[1]   # unknown, not zero: hold what the last answer said
            self.stalled_held += 1
        else:
            forces = ([forces_of(i) for i in range(len(objects))] if forces_of is not None
                      else [o.forces for o in objects])
            if not answer.stalled:
                self._last_forces = (self.physics.step_index, forces)
            if self.substep_contact:
                springs = self.collision.contact_springs(answer, positions, velocities)
        step = self.physics.step(forces, contact_springs=springs)
        self.last_answer = answer
        return CycleReport(answer, step, self.clock() - start)
