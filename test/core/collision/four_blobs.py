"""A small crowd for the fused-query tests: four soft blobs on a square, pressing."""

from dftc_ros.core.prepare import PreparedCache
from dftc_ros.core.scene import scene_from_mapping
from dftc_ros.core.world import prepare_scene
import numpy as np


#: The quick k-means tree of the four blobs.
QUICK_TREE = {'method': 'kmeans', 'branching': 8, 'depth': 2, 'surface_samples': 2000}


def blob(name, x, y, seed, radius=0.03, sphere_tree=None):
    """Return a scene object: a soft blob at (x, y, 0) (default: 3 cm, QUICK_TREE)."""
    return {'name': name, 'kind': 'deformable',
            'shape': {'type': 'blob', 'radius': radius, 'noise': 0.2, 'seed': seed,
                      'subdivisions': 3},
            'pose': {'position': [x, y, 0.0]}, 'velocity': {'linear': [0.0, 0.0, 0.0]},
            'material': {'youngs_modulus': 3.0e4, 'poisson_ratio': 0.3, 'density': 1000.0,
                         'damping_psi': 2.0},
            'coarse': {'target_faces': 120},
            'sphere_tree': dict(QUICK_TREE if sphere_tree is None else sphere_tree)}


def four_blobs(cache_folder, seed):
    """Return (scene, prepared, positions, velocities): neighbours press into each other.

    The states are the rest shapes at their poses, jittered by 1 mm, with 5 cm/s random
    velocities, from ``numpy.random.default_rng(seed)``.
    """
    scene = scene_from_mapping({
        'name': 'four', 'time_step': 1e-3, 'gravity': [0, 0, 0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'collision': {'budget_mode': 'tests', 'test_budget': 100000, 'pairs': 'all'},
        'objects': [blob(f'b{k}', 0.05 * (k % 2), 0.05 * (k // 2), k + 1) for k in range(4)]})
    prepared = prepare_scene(scene, PreparedCache(cache_folder))
    rng = np.random.default_rng(seed)
    positions = [p.coarse.vertices + spec.pose.position
                 + rng.normal(scale=1e-3, size=p.coarse.vertices.shape)
                 for p, spec in zip(prepared, scene.objects)]
    velocities = [rng.normal(scale=0.05, size=x.shape) for x in positions]
    return scene, prepared, positions, velocities
