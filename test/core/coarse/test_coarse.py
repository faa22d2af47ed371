"""Coarse model: lattice and TetGen, positive well-shaped tets, boundary = coarse surface."""

from pathlib import Path

from dftc_ros.core.coarse.coarse import (boundary_faces, build_coarse_model, build_tetgen,
                                         CoarseParams, tet_radius_ratio, tet_signed_volumes)
from dftc_ros.core.errors import ParameterRangeError, PreparationError
from dftc_ros.core.mesh import shapes
from dftc_ros.core.mesh.mesh_io import load_mesh, load_shape, signed_volume
import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[4] / 'shared' / 'meshes'


def check_model(model, dense, params, volume_tolerance=0.08):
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
    # the coarse model stays close to the dense one, and its mass is rho x dense volume
    assert tet_volume == pytest.approx(dense.volume(), rel=volume_tolerance)
    assert tet_volume * model.density_scale == pytest.approx(dense.volume(), rel=volume_tolerance)


@pytest.mark.parametrize('kind', sorted(shapes.SHAPES))
def test_each_shape_gets_a_valid_tetgen_model(kind):
    dense = load_shape(kind)
    params = CoarseParams(method='tetgen', target_faces=300)
    model = build_coarse_model(dense, params)
    check_model(model, dense, params)
    assert model.density_scale == 1.0
    assert model.surface_vertices.shape[0] <= max(dense.vertices.shape[0], 200)


def test_radius_ratio_of_regular_and_flat_tets():
    regular = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    assert tet_radius_ratio(regular, np.array([[0, 1, 2, 3]]))[0] == pytest.approx(1.0)
    flat = regular.copy()
    flat[3] = [0.0, 0.0, -1.0 + 1e-6]
    assert tet_radius_ratio(flat, np.array([[0, 1, 2, 3]]))[0] < 1e-5


def test_tetgen_slivers_fall_back_to_the_lattice_with_a_named_reason():
    params = CoarseParams(method='tetgen', target_faces=300, min_radius_ratio=0.45)
    with pytest.raises(PreparationError, match='radius ratio .* < coarse.min_radius_ratio'):
        build_tetgen(load_shape('torus'), params)
    model = build_coarse_model(load_shape('torus'), params)
    assert model.min_radius_ratio >= 0.45
    assert any('defect is in the tets we generated' in n and 'coarse.method: lattice' in n
               for n in model.notes)


def test_parameters_are_range_checked():
    with pytest.raises(ParameterRangeError, match='target_faces'):
        CoarseParams(target_faces=3)
    with pytest.raises(ParameterRangeError, match='aggressiveness'):
        CoarseParams(aggressiveness=0)
    with pytest.raises(ParameterRangeError, match="method.*'lattice', 'tetgen'"):
        CoarseParams(method='voxels')
    with pytest.raises(ParameterRangeError, match='cells'):
        CoarseParams(cells=1)
    with pytest.raises(ParameterRangeError, match='cells'):
        CoarseParams(cells=101)
    with pytest.raises(ParameterRangeError, match='snap'):
        CoarseParams(snap='yes')


@pytest.mark.shared_meshes
@pytest.mark.skipif(not SHARED.is_dir(), reason='shared bunny/dragon models absent')
@pytest.mark.parametrize('name', ['bunny-1500', 'bunny-5000', 'dragon-1500', 'dragon-5000'])
def test_shared_models_prepare_with_tetgen(name):
    dense = load_mesh(SHARED / f'{name}.obj')
    params = CoarseParams(method='tetgen')
    check_model(build_coarse_model(dense, params), dense, params)


def test_scene_coarse_section_names_field_value_and_range():
    from dftc_ros.core.errors import SceneError
    from dftc_ros.core.scene import scene_from_mapping

    def scene(coarse):
        return scene_from_mapping({'objects': [{'name': 'a', 'shape': {'type': 'sphere'},
                                                'coarse': coarse}]}, 'x.yaml')

    assert scene({'method': 'tetgen'}).objects[0].coarse.method == 'tetgen'
    assert scene({}).objects[0].coarse.method == 'lattice'
    with pytest.raises(SceneError, match=r"objects\[0\]\.coarse\.method.*'voxel'.*'lattice'"):
        scene({'method': 'voxel'})
    with pytest.raises(SceneError, match=r'objects\[0\]\.coarse\.cells.*500'):
        scene({'cells': 500})
