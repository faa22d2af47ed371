"""The sphere moves the one-call query does not make: conservative, rigid and static trees.

The fused query (:mod:`~dftc_ros.core.collision.fused_query`) moves the packed heuristic
trees itself, lazily. :class:`UnpackedMoves` moves the others before it: a deformable
object's conservative update (and the heuristic copy its penalty depth is measured on), and
the exact rigid transform of a rigid or static object's tree (a static tree once).
"""

from dftc_ros.core.collision.rigid_update import move_rigid_tree
from dftc_ros.core.spheretree.update import (update_conservative_kernel,
                                             update_heuristic_kernel)
import numpy as np


class UnpackedMoves:
    """Per object the one-call query does not move, what its move needs (built once).

    world: the :class:`~dftc_ros.core.collision.collision_world.CollisionWorld` (its trees,
    updaters, force copies and objects are read here once, so a query does no per-object
    lookups).
    """

    def __init__(self, world):
        self._prepared = world.prepared
        self._rest_vertices = world._rest_vertices
        self._static_done = set()
        self._moves = []
        starts = world._vertex_starts
        trees = world.trees
        for obj in world._unpacked_objects:
            rows = trees.sphere_range(world.slot_of[obj])
            vertices = slice(int(starts[obj]), int(starts[obj + 1]))
            updater = world._updaters.get(obj)
            dynamics = world.plan.objects[obj].dynamics
            if updater is None and dynamics == 'fem':
                continue
            force = world._force_updaters.get(obj)
            force_views = (None, None) if world._force_centers is None else (
                world._force_centers[rows], world._force_radii[rows])
            if updater is not None:
                kind, binding = updater
                kernel = (update_heuristic_kernel if kind == 'heuristic'
                          else update_conservative_kernel)
            else:
                kernel, binding = None, None
            self._moves.append((obj, kernel, binding, vertices, trees.centers[rows],
                                trees.radii[rows], None if force is None else force[1],
                                force_views[0], force_views[1], dynamics == 'static'))

    def forget_static(self) -> None:
        """Move the static trees again at the next :meth:`run` (after a warm-up)."""
        self._static_done.clear()

    def run(self, all_positions: np.ndarray, tree_updates: np.ndarray) -> None:
        """Move the trees; count each move in ``tree_updates`` (per scene object, in place).

        all_positions: the checked positions of all objects (scene order), (M, 3) float64.
        """
        for (obj, kernel, binding, vertices, centers, radii, force_binding, force_centers,
             force_radii, static) in self._moves:
            mine = all_positions[vertices]   # checked float64 rows
            if kernel is not None:
                kernel(binding, mine, centers, radii)
                if force_binding is not None:
                    update_heuristic_kernel(force_binding, mine, force_centers, force_radii)
            else:
                if static and obj in self._static_done:
                    continue
                tree = self._prepared[obj].tree
                move_rigid_tree(self._rest_vertices[obj], mine, tree.rest_centers, centers)
                radii[...] = tree.rest_radii
                if force_centers is not None:
                    force_centers[...] = centers
                    force_radii[...] = tree.rest_radii
                self._static_done.add(obj)
            tree_updates[obj] += 1
