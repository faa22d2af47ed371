"""The physics node's warm-up: compile the stepping and steering kernels before ``ready``.

The kernels are compiled on a throwaway copy of the world (:func:`scratch_world`), so the
real world's first step is a step like any other. numba compiles one specialization per
argument type, and an array's type includes whether it is writeable: ``copy.deepcopy`` makes
every array writeable, so a warm-up on a plain copy compiled ``explicit_step`` for a
writeable stable-step ``table`` while the world's own table is read-only (shared by every
body), and the real world compiled a second specialization inside
``DeformableBody.step`` at its first step after ``ready`` (seconds with an empty numba cache,
~0.1 s loading it from the cache). The copy therefore keeps the world's read-only flags.
"""

import copy

from dftc_ros.core.coarse import steering
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.world import PhysicsWorld
import numpy as np


def scratch_world(world: PhysicsWorld) -> PhysicsWorld:
    """Return a deep copy of ``world`` whose step kernels see the same argument types."""
    bodies = [body for body in world.bodies if isinstance(body, DeformableBody)]
    for body in bodies:
        if body.explicit:
            body.prepare_step()  # what its first step does anyway: binds the kernel arguments
    scratch = copy.deepcopy(world)
    for body, twin in zip(world.bodies, scratch.bodies):
        if not isinstance(body, DeformableBody) or body.kernel_arguments is None:
            continue
        for mine, theirs in zip(body.kernel_arguments, twin.kernel_arguments):
            if isinstance(mine, np.ndarray) and not mine.flags.writeable:
                theirs.flags.writeable = False
    return scratch


def warm_up_physics(world: PhysicsWorld, scene, objects, prepared) -> None:
    """Compile the stepping and steering kernels of ``world`` on a scratch copy.

    objects: the node's ObjectIO list (``index``, ``dynamics``). The steering kernels are
    compiled on a few dense vertices: binding a whole dense mesh waits until someone
    subscribes to it.
    """
    scratch = scratch_world(world)
    scratch.step()
    done = set()
    for o in objects:
        method = getattr(scene.objects[o.index], 'steering', 'rigid_links')
        if o.dynamics != 'fem' or method in done:
            continue
        done.add(method)
        prep = prepared[o.index]
        sample = prep.dense.vertices[:min(8, prep.dense.vertices.shape[0])]
        positions = scratch.coarse_positions(o.index)
        if method == 'barycentric':
            embedding = steering.bind_barycentric(sample, prep.coarse.vertices,
                                                  prep.coarse.tets)
            steering.steer_embedded(embedding, positions)
        else:
            links = steering.bind_rigid_links(sample, prep.coarse.vertices,
                                              prep.coarse.surface_vertices,
                                              source=prep.name)
            steering.steer_rigid_links(links, positions)
