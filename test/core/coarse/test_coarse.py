"""Coarse model: simplified surface, positive well-shaped tets, boundary = coarse surface."""

from pathlib import Path

from dftc_ros.core.coarse.coarse import (boundary_faces, build_coarse_model, CoarseParams,
                                         tet_radius_ratio, tet_signed_volumes)
from dftc_ros.core.errors import ParameterRangeError, PreparationError
from dftc_ros.core.mesh import shapes
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, signed_volume
import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[4] / 'shared' / 'meshes'


def check_model(model, dense, params):
    assert np.all(tet_signed_volumes(model.vertices, model.tets) > 0)
    assert tet_radius_ratio(model.vertices, model.tets).min() >= params.min_radius_ratio
    k = model.surface_vertices.shape[0]
    np.testing.assert_array_equal(model.surface_vertices, np.arange(k))
    boundary = boundary_faces(model.tets)
    np.testing.assert_array_equal(np.unique(boundary), np.arange(k))
    expected = {tuple(sorted(f)) for f in model.surface_faces}
    assert {tuple(sorted(f)) for f in boundary} == expected
    tet_volume = tet_signed_volumes(model.vertices, model.tets).sum()
    assert tet_volume == pytest.approx(signed_volume(model.vertices, model.surface_faces))
    # the simplified surface stays close to the dense one
    assert tet_volume == pytest.approx(dense.volume(), rel=0.08)


@pytest.mark.parametrize('kind', sorted(shapes.SHAPES))
def test_each_shape_gets_a_valid_coarse_model(kind):
    dense = load_shape(kind)
    params = CoarseParams(target_faces=300)
    model = build_coarse_model(dense, params)
    check_model(model, dense, params)
    assert model.surface_vertices.shape[0] <= max(dense.vertices.shape[0], 200)


def test_radius_ratio_of_regular_and_flat_tets():
    regular = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    assert tet_radius_ratio(regular, np.array([[0, 1, 2, 3]]))[0] == pytest.approx(1.0)
    flat = regular.copy()
    flat[3] = [0.0, 0.0, -1.0 + 1e-6]
    assert tet_radius_ratio(flat, np.array([[0, 1, 2, 3]]))[0] < 1e-5


def test_quality_threshold_refuses_with_a_named_reason():
    with pytest.raises(PreparationError, match='radius ratio .* < coarse.min_radius_ratio'):
        params = CoarseParams(target_faces=300, min_radius_ratio=0.45)
        build_coarse_model(load_shape('torus'), params)


def test_parameters_are_range_checked():
    with pytest.raises(ParameterRangeError, match='target_faces'):
        CoarseParams(target_faces=3)
    with pytest.raises(ParameterRangeError, match='aggressiveness'):
        CoarseParams(aggressiveness=0)


@pytest.mark.shared_meshes
@pytest.mark.skipif(not SHARED.is_dir(), reason='shared bunny/dragon models absent')
@pytest.mark.parametrize('name', ['bunny-1500', 'bunny-5000', 'dragon-1500', 'dragon-5000'])
def test_shared_models_prepare_at_default_size(name):
    dense = load_mesh(SHARED / f'{name}.obj')
    params = CoarseParams()
    check_model(build_coarse_model(dense, params), dense, params)
