"""The tiny procedural scene the collision report tests run on."""

import yaml


def blob(name, x, vx, seed):
    return {'name': name, 'kind': 'deformable',
            'shape': {'type': 'blob', 'radius': 0.05, 'noise': 0.2, 'seed': seed,
                      'subdivisions': 3},
            'pose': {'position': [x, 0.002 * seed, 0.0]},
            'velocity': {'linear': [vx, 0.0, 0.0]},
            'material': {'youngs_modulus': 3.0e4, 'poisson_ratio': 0.3, 'density': 1000.0,
                         'damping_psi': 2.0},
            'coarse': {'target_faces': 120},
            'sphere_tree': {'method': 'kmeans', 'depth': 2}}


def write_tiny_blobs(folder):
    """Write two small blobs that meet head-on within a few cycles (depth-2 trees)."""
    path = folder / 'tiny_blobs.yaml'
    path.write_text(yaml.safe_dump({
        'name': 'tiny_blobs', 'time_step': 1e-3, 'duration': 0.2, 'gravity': [0, 0, 0],
        'contact': {'stiffness': 400.0, 'damping': 1.0},
        'objects': [blob('left', -0.058, 0.4, 1), blob('right', 0.058, -0.4, 2)]}))
    return path
