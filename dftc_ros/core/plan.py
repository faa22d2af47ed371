"""What a scene needs (a plan of what runs, and why) and the rigid pose helpers.

:func:`plan_scene` decides once, from the scene, what each object needs (FEM, rigid dynamics or
just a pose; a sphere tree or not) and says why; :func:`prepare_scene` prepares each object
accordingly. Both the physics and the collision half (:mod:`dftc_ros.core.world`,
:mod:`dftc_ros.core.collision.collision_world`) use them.
"""

from dataclasses import dataclass
from typing import List, Optional, Tuple

from dftc_ros.core.physics.rigid import quaternion_to_matrix
from dftc_ros.core.prepare import (check_ground_clearance, check_mesh_files, prepare_object,
                                   PreparedCache, PreparedObject)
from dftc_ros.core.scene import Scene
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
            if spec.sphere_tree.get('build') == 'always':
                reasons.append('in no collision pair: its sphere tree is built '
                               '(sphere_tree.build: always) but not used for contact')
            else:
                reasons.append('in no collision pair: no sphere tree built (dftc prepare '
                               '--all-trees or sphere_tree.build: always builds it)')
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
                  plan: Optional[ScenePlan] = None,
                  all_trees: bool = False, progress=None) -> List[PreparedObject]:
    """Prepare every object of ``scene``.

    Trees where the plan needs them, for objects whose ``sphere_tree.build`` is 'always',
    and with ``all_trees`` for every object (``dftc prepare --all-trees``). progress:
    optional ``progress(fraction, text)`` passed to each object's preparation.
    """
    plan = plan or plan_scene(scene)
    cache = cache if cache is not None else PreparedCache()
    check_mesh_files(scene)
    prepared = [prepare_object(spec, cache=cache, needs_tree=plan.objects[i].sphere_tree
                               or all_trees or spec.sphere_tree.get('build') == 'always',
                               where=f'{scene.path}: objects[{i}]', progress=progress)
                for i, spec in enumerate(scene.objects)]
    check_ground_clearance(scene, prepared)
    return prepared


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
