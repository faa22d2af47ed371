"""Constants shared by the sphere-tree tests (imported by name: this folder is on sys.path)."""

from pathlib import Path

from dftc_ros.core.spheretree.build import TreeParams

SHARED = Path(__file__).resolve().parents[4] / 'shared' / 'meshes'
SHAPES = ('sphere', 'capsule', 'box', 'torus', 'blob')
SHARED_MODELS = ('bunny-1500', 'bunny-5000', 'dragon-1500', 'dragon-5000')

# Small enough for seconds per tree, big enough to exercise every stage.
QUICK = TreeParams(depth=2, surface_samples=2500, medial_samples=600, adaptive_rounds=1,
                   distance_grid_cells=48, sphere_samples=1)
