"""Fit quality regression: speed-ups of the builder must not loosen the trees.

Reference errors (toolkit units: model scaled to largest extent 2000, 42 samples per sphere)
of the QUICK trees built by BUILDER_VERSION 7 (main at 121cd03), per level below the root:
(spheres, worst, mean). A later builder may be tighter; it may not be looser than 3 % on any
level's worst or mean error, nor use fewer spheres.
"""

from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, shared_mesh_folder
from dftc_ros.core.spheretree import build
from dftc_ros.core.spheretree.fit_error import evaluate_levels
import pytest
from spheretree_support import QUICK

REFERENCE = {
    'blob': [(8, 34.393, 22.855), (64, 7.469, 2.503)],
    'torus': [(8, 188.487, 165.971), (64, 15.466, 5.759)],
    'box': [(8, 354.879, 322.122), (64, 135.461, 80.983)],
    'sphere': [(8, 2.8, 1.976), (64, 9.467, 3.343)],
    'capsule': [(8, 44.365, 22.025), (63, 5.983, 2.537)],
    'bunny-1500': [(8, 349.0, 256.215), (64, 120.149, 58.716)],
    'dragon-1500': [(8, 336.613, 278.075), (64, 101.985, 69.021)],
}
MARGIN = 1.03


def _check(dense, name):
    tree = build.build_sphere_tree(dense.vertices, dense.faces, dense.vertices, QUICK)
    rows = evaluate_levels(dense.vertices, dense.faces, tree.rest_centers, tree.rest_radii,
                           tree.level_offsets, volume_cells=4)[1:]
    for level, (row, (spheres, worst, mean)) in enumerate(zip(rows, REFERENCE[name]), 1):
        assert row['spheres'] >= spheres, (name, level, row)
        assert row['worst_error'] <= MARGIN * worst, (name, level, row['worst_error'], worst)
        assert row['mean_error'] <= MARGIN * mean, (name, level, row['mean_error'], mean)


@pytest.mark.parametrize('kind', ['blob', 'torus', 'box', 'sphere', 'capsule'])
def test_procedural_trees_are_no_looser_than_the_reference(kind):
    _check(load_shape(kind), kind)


@pytest.mark.shared_meshes
@pytest.mark.parametrize('name', ['bunny-1500', 'dragon-1500'])
def test_shared_model_trees_are_no_looser_than_the_reference(name):
    path = shared_mesh_folder() / f'{name}.obj'
    if not path.exists():
        pytest.skip(f'{path} absent (set DFTC_MESH_DIR)')
    _check(load_mesh(path), name)
