"""The physics node's warm-up leaves no kernel to compile at the real world's first steps."""

import copy

from dftc_ros.core.physics.explicit_step import explicit_step
from dftc_ros.core.physics.step_state import step_explicit_state
from dftc_ros.core.scene import scene_from_mapping
from dftc_ros.core.world import PhysicsWorld, plan_scene, prepare_scene
from dftc_ros.nodes.node_support import make_cache
from dftc_ros.nodes.warm_up import scratch_world
from node_scenes import two_blobs_scene
import numba
import numpy as np


def _world(tmp_path):
    scene = scene_from_mapping(two_blobs_scene())
    plan = plan_scene(scene)
    return PhysicsWorld(scene, prepare_scene(scene, make_cache(str(tmp_path)), None), plan)


def _contact_forces(world):
    forces = []
    for i in range(len(world.bodies)):
        f = np.zeros((world.coarse_positions(i).shape[0], 3))
        f[0] = (0.0, 0.0, 0.5)
        forces.append(f)
    return forces


def _kernel_types(body):
    return [numba.typeof(a) for a in body.kernel_arguments]


def test_the_scratch_copy_compiles_what_the_real_first_steps_call(tmp_path):
    world = _world(tmp_path)
    scratch = scratch_world(world)
    for body, twin in zip(world.bodies, scratch.bodies):
        assert _kernel_types(twin) == _kernel_types(body)  # whatever this process compiled
    scratch.step()
    scratch.step(_contact_forces(scratch))
    compiled = set(explicit_step.signatures)
    bound = set(step_explicit_state.signatures)
    world.step()
    world.step(_contact_forces(world))  # the first contact
    assert set(explicit_step.signatures) == compiled
    assert set(step_explicit_state.signatures) == bound


def test_a_plain_deep_copy_does_not_keep_the_read_only_argument_types(tmp_path):
    # why scratch_world exists: numba types a read-only array apart from a writeable one
    world = _world(tmp_path)
    scratch = scratch_world(world)
    plain = copy.deepcopy(world)
    body, twin, copied = world.bodies[0], scratch.bodies[0], plain.bodies[0]
    read_only = [k for k, a in enumerate(body.kernel_arguments)
                 if isinstance(a, np.ndarray) and not a.flags.writeable]
    assert read_only  # the shared stable-step table
    for k in read_only:
        assert not twin.kernel_arguments[k].flags.writeable
        assert copied.kernel_arguments[k].flags.writeable
