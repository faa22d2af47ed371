"""Fixtures of the sphere-tree tests: procedural and shared objects with coarse models."""

from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseParams
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape
import pytest
from spheretree_support import SHAPES, SHARED


@pytest.fixture(scope='session')
def objects():
    """Return get(kind) -> (DenseMesh, CoarseModel), each built once per session."""
    cache = {}

    def get(kind):
        if kind not in cache:
            dense = load_shape(kind) if kind in SHAPES else load_mesh(SHARED / f'{kind}.obj')
            cache[kind] = (dense, build_coarse_model(dense, CoarseParams(target_faces=300)))
        return cache[kind]
    return get
