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

The deadline of a collision query covers the whole query: sphere update, broad phase,
traversal and response. The traversal gets what is left after the update, minus a reserve for
the response that is learned from the previous queries.
"""

from dataclasses import dataclass, field
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from dftc_ros.core.coarse.steering import (bind_barycentric, bind_rigid_links, steer_embedded,
                                           steer_rigid_links)
from dftc_ros.core.collision.broadphase import BroadPhase
from dftc_ros.core.collision.contact_model import (contact_limits, contact_warnings,
                                                   lumped_vertex_masses, pair_contacts)
from dftc_ros.core.collision.response import ContactResponse, mass_weights, penalty_response
from dftc_ros.core.collision.traversal import Budget, TraversalResult, Traverser, TreeSet
from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.rigid import quaternion_multiply, quaternion_to_matrix, RigidBody
from dftc_ros.core.physics.rigid import rotation_quaternion
from dftc_ros.core.prepare import prepare_object, PreparedCache, PreparedObject
from dftc_ros.core.scene import Motion, Scene
from dftc_ros.core.spheretree.update import (bind_conservative, bind_heuristic,
                                             update_conservative_kernel, update_heuristic_kernel)
import numpy as np

DYNAMICS = ('fem', 'rigid', 'kinematic', 'static')


# ----------------------------------------------------------------------------------- plan

@dataclass(frozen=True)
class ObjectPlan:
    """What runs for one object and why.

    dynamics: 'fem' (deformable), 'rigid' (6-DOF), 'kinematic' (pose from a command or a
    scripted motion) or 'static' (never moves). sphere_tree: the object is in a collision pair.
    tree_update: how its spheres follow it ('heuristic' / 'conservative' from the coarse mesh,
    'rigid' transform, 'once' for static bodies, '' without a tree).
    """

    index: int
    name: str
    dynamics: str
    sphere_tree: bool
    tree_update: str
    reasons: Tuple[str, ...]


@dataclass(frozen=True)
class ScenePlan:
    """Per-object plans and the allowed collision pairs (scene indices, i < j)."""

    objects: Tuple[ObjectPlan, ...]
    pairs: Tuple[Tuple[int, int], ...]

    def describe(self) -> List[str]:
        """Return the plan as log lines, one per object plus one for the pairs."""
        lines = []
        for p in self.objects:
            tree = f'sphere tree ({p.tree_update} update)' if p.sphere_tree else 'no sphere tree'
            lines.append(f'{p.name}: {p.dynamics} dynamics, {tree}; ' + '; '.join(p.reasons))
        names = [p.name for p in self.objects]
        listed = ', '.join(f'{names[a]}-{names[b]}' for a, b in self.pairs) or 'none'
        lines.append(f'collision pairs: {listed} (each traversed only when the broad phase '
                     'cannot rule it out)')
        return lines


def plan_scene(scene: Scene) -> ScenePlan:
    """Decide what each object of ``scene`` needs, leaving out what cannot matter."""
    pairs = tuple(scene.collision_pairs())
    in_pair = {i for pair in pairs for i in pair}
    plans = []
    for i, spec in enumerate(scene.objects):
        reasons = []
        dynamics = {'deformable': 'fem', 'rigid': 'rigid', 'kinematic': 'kinematic',
                    'static': 'static'}[spec.kind]
        if dynamics == 'fem':
            reasons.append(f'FEM with {spec.integrator}')
            reasons.append('dense mesh steered only when someone asks for it')
        elif dynamics == 'rigid':
            reasons.append('rigid: no FEM, dense mesh moved by its pose')
        elif dynamics == 'kinematic':
            reasons.append('kinematic: no FEM, pose from commands'
                           + (' or its scripted motion' if spec.motion else ''))
        else:
            reasons.append('static: no FEM, never moves')
        has_tree = i in in_pair
        if not has_tree:
            reasons.append('in no collision pair: no sphere tree built')
            update = ''
        elif dynamics == 'fem':
            update = scene.collision.tree_update
        elif dynamics == 'static':
            update = 'once'
        else:
            update = 'rigid'
        plans.append(ObjectPlan(i, spec.name, dynamics, has_tree, update, tuple(reasons)))
    return ScenePlan(tuple(plans), pairs)


def prepare_scene(scene: Scene, cache: Optional[PreparedCache] = None,
                  plan: Optional[ScenePlan] = None) -> List[PreparedObject]:
    """Prepare every object of ``scene`` (trees only where the plan needs them)."""
    plan = plan or plan_scene(scene)
    cache = cache if cache is not None else PreparedCache()
    return [prepare_object(spec, needs_tree=plan.objects[i].sphere_tree, cache=cache)
            for i, spec in enumerate(scene.objects)]


# --------------------------------------------------------------------------- pose helpers

def pose_matrix(orientation) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (x, y, z, w)."""
    return quaternion_to_matrix(np.asarray(orientation, dtype=np.float64))


def fit_rigid_pose(rest: np.ndarray, current: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Best rigid (R, t) with current ~ rest @ R.T + t (Kabsch); rest/current (M, 3) metres."""
    rest_centre = rest.mean(axis=0)
    centre = current.mean(axis=0)
    h = (rest - rest_centre).T @ (current - centre)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, centre - rotation @ rest_centre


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
        self.time = 0.0

    def rotation(self) -> np.ndarray:
        return pose_matrix(self.orientation)

    @property
    def positions(self) -> np.ndarray:
        """(M, 3) float64 world positions of the coarse vertices, metres."""
        return self.rest_positions @ self.rotation().T + self.position

    @property
    def velocities(self) -> np.ndarray:
        """(M, 3) float64 world velocities of the coarse vertices, m/s."""
        arm = self.rest_positions @ self.rotation().T
        return self.linear + np.cross(self.angular, arm)

    def command(self, position, orientation, stamp: Optional[float] = None) -> None:
        """Set the pose (position (3,) m, unit quaternion xyzw); twist from the last command.

        stamp: time of the command, seconds (its sim time); with two stamped commands in a
        row the twist is their finite difference, so contact damping sees the tool's speed.
        """
        if self.static:
            raise DftcError(f'{self.name}: a static body takes no pose commands')
        position = np.asarray(position, dtype=np.float64)
        orientation = np.asarray(orientation, dtype=np.float64)
        orientation = orientation / np.linalg.norm(orientation)
        if stamp is not None and self._command_time is not None and stamp > self._command_time:
            dt = stamp - self._command_time
            self.linear = (position - self.position) / dt
            relative = quaternion_multiply(orientation, self.orientation * [-1, -1, -1, 1])
            if relative[3] < 0:
                relative = -relative
            angle = 2.0 * np.arctan2(np.linalg.norm(relative[:3]), relative[3])
            axis = relative[:3] / max(np.linalg.norm(relative[:3]), 1e-300)
            self.angular = axis * angle / dt
        elif stamp is None or self._command_time is None:
            self.linear = np.zeros(3)
            self.angular = np.zeros(3)
        self.position = position
        self.orientation = orientation
        self._command_time = stamp
        self.commanded = True

    def advance(self, dt: float) -> None:
        """Follow the scripted motion over [time, time + dt] unless commands took over."""
        if self.static or self.commanded or self.motion is None:
            self.time += dt
            return
        start = max(self.time, self.motion.start)
        stop = min(self.time + dt, self.motion.stop)
        twist = self.motion.twist
        active = stop > start
        self.linear = np.asarray(twist.linear, dtype=np.float64) if active else np.zeros(3)
        self.angular = np.asarray(twist.angular, dtype=np.float64) if active else np.zeros(3)
        if active:
            span = stop - start
            self.position = self.position + self.linear * span
            turn = rotation_quaternion(self.angular * span)
            q = quaternion_multiply(turn, self.orientation)
            self.orientation = q / np.linalg.norm(q)
        self.time += dt


# -------------------------------------------------------------------------------- physics

@dataclass
class PhysicsCounters:
    """How often each piece of work ran, per object (scene order).

    refused_steps: steps not taken (state left as it was). adapted_steps: steps taken another
    way than planned (fallback integrator, or a retry with more substeps after a blow-up).
    blowups: attempts stopped by the blow-up protection (non-finite state, speed bound, a
    vertex leaving the body's ball, energy growth), whether a retry then succeeded or not.
    """

    fem_steps: List[int]
    rigid_steps: List[int]
    pose_updates: List[int]
    dense_updates: List[int]
    refused_steps: List[int]
    substeps: List[int]
    adapted_steps: List[int] = field(default_factory=list)
    blowups: List[int] = field(default_factory=list)


@dataclass
class PhysicsStep:
    """One physics cycle: time after it (s), step index, per-object reports and events."""

    time: float
    step: int
    reports: List[object]
    events: List[str] = field(default_factory=list)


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
        self.counters = PhysicsCounters(*([0] * n for _ in range(8)))
        self._links: Dict[int, object] = {}
        for i, (spec, prep) in enumerate(zip(scene.objects, self.prepared)):
            self.bodies.append(self._make_body(i, spec, prep))
        self.warnings: List[str] = []
        #: Penalty parameters per collision pair (contact_model): auto or the scene's.
        self.contacts = pair_contacts(scene, self.prepared, self.plan)
        self.warnings.extend(contact_warnings(self.contacts, self.names, scene.time_step))
        self.time = 0.0
        self.step_index = 0

    def _make_body(self, index, spec, prep):
        rest = prep.coarse.vertices
        rotation = pose_matrix(spec.pose.orientation)
        origin = np.asarray(spec.pose.position, dtype=np.float64)
        world = rest @ rotation.T + origin
        linear = np.asarray(spec.velocity.linear, dtype=np.float64)
        angular = np.asarray(spec.velocity.angular, dtype=np.float64)
        dynamics = self.plan.objects[index].dynamics
        ground = self.scene.ground
        if dynamics == 'fem':
            fixed = None
            if spec.fixed_below is not None:
                fixed = np.flatnonzero(world[:, 2] < spec.fixed_below)
                if fixed.size == 0:
                    raise DftcError(f'{self.scene.path}: objects[{index}].fixed_below '
                                    f'{spec.fixed_below} m is below every coarse vertex '
                                    f'(lowest at {world[:, 2].min():.4f} m)')
            velocities = linear + np.cross(angular, world - origin)
            return DeformableBody(rest, prep.coarse.tets, spec.material, spec.integrator,
                                  gravity=self.scene.gravity, ground=ground, fixed=fixed,
                                  positions=world, velocities=velocities, name=spec.name)
        if dynamics == 'rigid':
            return RigidBody(rest, prep.coarse.tets, spec.material.density,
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
        return ([np.array(b.positions) for b in self.bodies],
                [np.array(b.velocities) for b in self.bodies])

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
             dt: Optional[float] = None) -> PhysicsStep:
        """Advance every object by ``dt`` (default: the scene's time step) seconds.

        contact_forces: per object (scene order) an (M, 3) float64 array of newtons on its
        coarse vertices, or None. Forces on kinematic and static bodies are not applied.
        """
        dt = self.scene.time_step if dt is None else float(dt)
        reports = []
        events = []
        c = self.counters
        for i, body in enumerate(self.bodies):
            forces = None if contact_forces is None else contact_forces[i]
            if isinstance(body, DeformableBody):
                report = body.step(dt, forces)
                c.fem_steps[i] += 1
                c.substeps[i] += report.substeps
                if not report.ok:
                    c.refused_steps[i] += 1
                elif report.outcome != 'ok':
                    c.adapted_steps[i] += 1
                c.blowups[i] += report.attempts - (1 if report.ok else 0)
                events.extend(f'{self.names[i]}: {e}' for e in report.events)
            elif isinstance(body, RigidBody):
                report = body.step(dt, forces)
                c.rigid_steps[i] += 1
                c.substeps[i] += report.substeps
                if not report.ok:
                    c.refused_steps[i] += 1
                events.extend(f'{self.names[i]}: {e}' for e in report.events)
            else:
                body.advance(dt)
                if not body.static:
                    c.pose_updates[i] += 1
                report = None
            reports.append(report)
        self.time += dt
        self.step_index += 1
        return PhysicsStep(self.time, self.step_index, reports, events)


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


# ------------------------------------------------------------------------------ collision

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
    update_s, broadphase_s, traversal_s, response_s, total_s: seconds (perf_counter).
    deadline_s: the query's deadline (None for test-count or exhaustive budgets).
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
        }


class CollisionWorld:
    """Sphere trees of the objects in collision pairs, and the time-critical query.

    scene, prepared: as for PhysicsWorld (trees prepared where the plan needs them).
    tree_update: override of the scene's 'heuristic' / 'conservative' choice.
    order: 'breadth_first' (the paper) or 'depth_first' (the counter-example).
    clock: seconds, for the wall-clock budget and the timings (injectable for tests).
    """

    def __init__(self, scene: Scene, prepared: Sequence[PreparedObject],
                 plan: Optional[ScenePlan] = None, tree_update: Optional[str] = None,
                 order: str = 'breadth_first',
                 clock: Callable[[], float] = time.perf_counter):
        self.scene = scene
        self.plan = plan or plan_scene(scene)
        self.prepared = list(prepared)
        self.clock = clock
        self.names = [spec.name for spec in scene.objects]
        n = len(scene.objects)
        self.counters = CollisionCounters([0] * n)
        self.tree_objects = [p.index for p in self.plan.objects if p.sphere_tree]
        self.slot_of = {obj: slot for slot, obj in enumerate(self.tree_objects)}
        self._vertex_counts = [p.coarse.vertices.shape[0] for p in self.prepared]
        self.trees: Optional[TreeSet] = None
        self.traverser: Optional[Traverser] = None
        self._allowed = np.array([[self.slot_of[a], self.slot_of[b]] for a, b in self.plan.pairs],
                                 dtype=np.int32).reshape(-1, 2)
        self._updaters: Dict[int, object] = {}
        self._force_updaters: Dict[int, object] = {}
        self._force_centers: Optional[np.ndarray] = None
        self._force_radii: Optional[np.ndarray] = None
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
            if self._force_updaters:
                # conservative bounds grow with the deformation (3x and more in contact):
                # fine for never missing a contact, but a penalty on them would push harder
                # the more the bodies deform and pump energy in. Depth is measured on the
                # heuristic spheres of the same tree instead.
                self._force_centers = self.trees.centers.copy()
                self._force_radii = self.trees.radii.copy()
        self.tree_update = mode
        #: Penalty parameters per collision pair (contact_model), in plan.pairs order, and
        #: what is wrong with the scene's explicit ones (the collision node logs them).
        self.contacts = pair_contacts(scene, self.prepared, self.plan)
        self.warnings = contact_warnings(self.contacts, self.names, scene.time_step)
        slots = max(len(self.tree_objects), 1)
        self._stiffness = np.zeros((slots, slots))
        self._damping = np.zeros((slots, slots))
        for contact in self.contacts:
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
                scene.objects[o].material.density) for o in self.tree_objects])
            packed = self.trees.packed
            self._weights = mass_weights(packed.assoc_start, packed.assoc_vertices, masses)
            self._limits = contact_limits(scene, self.prepared, self.plan, self.tree_objects)
        self._response_reserve_s = 2e-5  # learned: seconds the response needs
        #: Median time (s) of a query whose traversal gets no time, measured by
        #: :meth:`warm_up` (0 before): wall-clock deadlines below it cannot be met.
        self.query_floor_s = 0.0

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
        self.query_floor_s = self._measure_floor(positions, velocities)
        self.counters = CollisionCounters([0] * len(self.names))
        self._static_done.clear()
        # That first answer loaded or compiled the response kernels: its time is no guide
        # to what later responses need, so do not reserve it from later deadlines.
        self._response_reserve_s = 2e-5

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

    def _update_spheres(self, positions: Sequence[np.ndarray]) -> None:
        for obj in self.tree_objects:
            slot = self.slot_of[obj]
            updater = self._updaters.get(obj)
            if updater is not None:
                kind, binding = updater
                kernel = (update_heuristic_kernel if kind == 'heuristic'
                          else update_conservative_kernel)
                kernel(binding, positions[obj], self.trees.centers_of(slot),
                       self.trees.radii_of(slot))
                force_update = self._force_updaters.get(obj)
                if force_update is not None:
                    rows = self.trees.sphere_range(slot)
                    update_heuristic_kernel(force_update[1], positions[obj],
                                            self._force_centers[rows],
                                            self._force_radii[rows])
            else:
                if self.plan.objects[obj].dynamics == 'static' and obj in self._static_done:
                    continue
                tree = self.prepared[obj].tree
                rotation, origin = fit_rigid_pose(self.prepared[obj].coarse.vertices,
                                                  positions[obj])
                self.trees.centers_of(slot)[...] = tree.rest_centers @ rotation.T + origin
                self.trees.radii_of(slot)[...] = tree.rest_radii
                if self._force_centers is not None:
                    rows = self.trees.sphere_range(slot)
                    self._force_centers[rows] = self.trees.centers[rows]
                    self._force_radii[rows] = tree.rest_radii
                self._static_done.add(obj)
            self.counters.tree_updates[obj] += 1

    def answer(self, positions: Sequence[np.ndarray], velocities: Sequence[np.ndarray],
               budget: Optional[Budget] = None) -> CollisionAnswer:
        """Run one collision query on the objects' current coarse states.

        positions / velocities: per object (scene order) (M, 3) float64 world arrays, metres
        and m/s. budget: default :meth:`budget` of the scene. The deadline of a 'seconds'
        budget covers the whole query.
        """
        clock = self.clock
        start = clock()
        positions = self._checked_states(positions, 'positions')
        velocities = self._checked_states(velocities, 'velocities')
        budget = budget or self.budget()
        deadline = budget.value if budget.kind == 'seconds' else None
        n = len(self.names)
        self.counters.queries += 1
        if self.trees is None:
            return self._empty_answer(positions, start, start, start, deadline)
        self._update_spheres(positions)
        updated = clock()
        pairs = self.broad_phase.pairs() if self._allowed.size else \
            np.zeros((0, 2), dtype=np.int32)
        screened = clock()
        self.counters.pairs_considered += int(self._allowed.shape[0])
        self.counters.pairs_ruled_out += int(self._allowed.shape[0] - pairs.shape[0])
        if pairs.shape[0] == 0:
            return self._empty_answer(positions, start, updated, screened, deadline)
        self.counters.pairs_traversed += int(pairs.shape[0])
        if budget.kind == 'seconds':
            left = deadline - (screened - start) - self._response_reserve_s
            traversal_budget = Budget.seconds(max(left, 1e-9), clock)
        else:
            traversal_budget = budget
        traversal = self.traverser.run(pairs, traversal_budget)
        traversed = clock()
        slots = self.tree_objects
        tree_positions = [positions[o] for o in slots]
        tree_velocities = [velocities[o] for o in slots]
        first, second = traversal.pairs[:, 0], traversal.pairs[:, 1]
        response = penalty_response(self.trees, traversal, tree_positions,
                                    self._stiffness[first, second],
                                    self._damping[first, second], tree_velocities,
                                    sphere_centers=self._force_centers,
                                    sphere_radii=self._force_radii,
                                    association_weights=self._weights,
                                    contact_limits=self._limits)
        done = clock()
        response_s = done - traversed
        # reserve for the next query's response: a smoothed 1.5x of what it took, plus slack
        self._response_reserve_s = (0.8 * self._response_reserve_s
                                    + 0.2 * (1.5 * response_s + 2e-6))
        if traversal.interrupted:
            self.counters.interrupted += 1
        if deadline is not None and done - start > deadline:
            self.counters.deadline_missed += 1
        objects = []
        used_global = np.unique(response.contacts[:, :2])
        used_owner = self.trees.packed.owner[used_global]
        offsets = self.trees.packed.sphere_offsets
        shown_centers = self.trees.centers if self._force_centers is None else \
            self._force_centers
        shown_radii = self.trees.radii if self._force_radii is None else self._force_radii
        for obj in range(n):
            slot = self.slot_of.get(obj)
            if slot is None:
                objects.append(self._no_contact(obj, positions[obj]))
                continue
            mine = used_global[used_owner == slot]
            objects.append(ObjectContact(
                forces=np.array(response.forces_of(slot)),
                net_force=response.net_force[slot].copy(),
                net_torque=response.net_torque[slot].copy(),
                center_of_mass=response.centers_of_mass[slot].copy(),
                spheres_used=(mine - offsets[slot]).astype(np.int32),
                sphere_centers=shown_centers[mine], sphere_radii=shown_radii[mine],
                contact_vertices=response.contact_vertices(slot)))
        scene_pairs = np.array([[slots[a], slots[b]] for a, b in traversal.pairs],
                               dtype=np.int32).reshape(-1, 2)
        return CollisionAnswer(objects, traversal, response, scene_pairs,
                               traversal.pair_level.copy(), updated - start, screened - updated,
                               traversed - screened, response_s, done - start, deadline)

    def _checked_states(self, arrays, what: str) -> List[np.ndarray]:
        """Return per-object C-contiguous float64 (M, 3) arrays; refuse wrong or non-finite."""
        if len(arrays) != len(self.names):
            raise DftcError(f'collision query: {len(arrays)} {what} arrays for '
                            f'{len(self.names)} objects')
        out = []
        for obj, array in enumerate(arrays):
            array = np.ascontiguousarray(array, dtype=np.float64)
            if array.shape != (self._vertex_counts[obj], 3):
                raise DftcError(f'{self.names[obj]}: coarse {what} must be '
                                f'({self._vertex_counts[obj]}, 3), got {array.shape}')
            if not np.isfinite(array).all():
                raise DftcError(f'{self.names[obj]}: coarse {what} are not finite')
            out.append(array)
        return out

    def _no_contact(self, obj: int, positions: np.ndarray) -> ObjectContact:
        m = self._vertex_counts[obj]
        return ObjectContact(np.zeros((m, 3)), np.zeros(3), np.zeros(3),
                             np.asarray(positions).mean(axis=0), np.zeros(0, dtype=np.int32),
                             np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int32))

    def _empty_answer(self, positions, start, updated, screened, deadline) -> CollisionAnswer:
        objects = [self._no_contact(o, positions[o]) for o in range(len(self.names))]
        done = self.clock()
        return CollisionAnswer(objects, None, None, np.zeros((0, 2), dtype=np.int32),
                               np.zeros(0, dtype=np.int32), updated - start, screened - updated,
                               0.0, done - screened, done - start, deadline)


# ----------------------------------------------------------------------------- closed loop

@dataclass
class CycleReport:
    """One closed-loop cycle: the collision answer on state k and the physics step to k+1."""

    answer: CollisionAnswer
    physics: PhysicsStep
    wall_s: float


class Simulation:
    """Physics and collision in one process, closed loop (no ROS).

    Each :meth:`cycle` answers the collision query on the current state, applies those forces
    and steps the physics once: the same order as the two ROS nodes in lockstep mode.
    """

    def __init__(self, scene: Scene, prepared: Optional[Sequence[PreparedObject]] = None,
                 cache: Optional[PreparedCache] = None, tree_update: Optional[str] = None,
                 order: str = 'breadth_first', clock: Callable[[], float] = time.perf_counter):
        self.scene = scene
        self.plan = plan_scene(scene)
        self.prepared = list(prepared) if prepared is not None else prepare_scene(
            scene, cache, self.plan)
        self.physics = PhysicsWorld(scene, self.prepared, self.plan)
        self.collision = CollisionWorld(scene, self.prepared, self.plan, tree_update, order,
                                        clock)
        self.clock = clock
        self.last_answer: Optional[CollisionAnswer] = None

    def warm_up(self) -> None:
        self.collision.warm_up()

    def cycle(self, budget: Optional[Budget] = None) -> CycleReport:
        start = self.clock()
        positions, velocities = self.physics.coarse_states()
        answer = self.collision.answer(positions, velocities, budget)
        forces = [o.forces for o in answer.objects]
        step = self.physics.step(forces)
        self.last_answer = answer
        return CycleReport(answer, step, self.clock() - start)
