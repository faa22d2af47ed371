"""Shape parameters and build sizes are judged at scene load (issue 11 D2, D4, D9)."""

import math
import warnings

from dftc_ros.core.errors import SceneError
from dftc_ros.core.mesh.shapes import make_shape, SHAPE_PARAMETERS, surface_size
from dftc_ros.core.resources import estimate_object
from dftc_ros.core.scene import scene_from_mapping
import pytest


def scene_with(shape, **extra):
    return {'name': 'limits_test', 'objects': [{'name': 'thing', 'shape': shape}], **extra}


def error_of(raw):
    with pytest.raises(SceneError) as info:
        scene_from_mapping(raw, '/scenes/limits_test.yaml')
    return info.value


@pytest.mark.parametrize('shape, field, value', [
    ({'type': 'box', 'extents': [-0.1, 0.1, 0.1]}, 'objects[0].shape.extents[0]', -0.1),
    ({'type': 'box', 'extents': [0.1, 0.0, 0.1]}, 'objects[0].shape.extents[1]', 0.0),
    ({'type': 'box', 'resolution': 1e-5}, 'objects[0].shape.resolution', 1e-5),
    ({'type': 'sphere', 'radius': float('nan')}, 'objects[0].shape.radius', None),
    ({'type': 'sphere', 'subdivisions': 12}, 'objects[0].shape.subdivisions', 12),
    ({'type': 'blob', 'noise': 0.8}, 'objects[0].shape.noise', 0.8),
    ({'type': 'capsule', 'sections': 2.5}, 'objects[0].shape.sections', 2.5),
    ({'type': 'torus', 'major_radius': 0.05, 'minor_radius': 0.06},
     'objects[0].shape.minor_radius', 0.06),
    ({'type': 'sphere', 'radius': 'big'}, 'objects[0].shape.radius', 'big'),
])
def test_bad_shape_parameters_name_file_field_value_and_range(shape, field, value):
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # no numpy warning reaches the user
        error = error_of(scene_with(shape))
    text = str(error)
    assert error.path == '/scenes/limits_test.yaml' and error.field == field
    assert text.startswith('/scenes/limits_test.yaml: ' + field)
    if value is not None:
        assert repr(value) in text
    else:
        assert 'nan' in text
    assert 'expected' in text or 'must' in text


def test_unknown_shape_parameter_and_shape_type_name_the_field():
    error = error_of(scene_with({'type': 'box', 'extent': [0.1, 0.1, 0.1]}))
    assert error.field == 'objects[0].shape.extent' and 'resolution' in str(error)
    error = error_of(scene_with({'type': 'cube'}))
    assert error.field == 'objects[0].shape.type' and 'box' in str(error)
    error = error_of(scene_with('box'))
    assert error.field == 'objects[0].shape'
    error = error_of(scene_with({'type': 'box', 'extents': 0.1}))
    assert error.field == 'objects[0].shape.extents' and 'list of 3' in str(error)


def test_a_negative_extent_no_longer_builds_other_geometry():
    vertices, faces = make_shape('box', extents=(0.1, 0.1, 0.1), resolution=0.0125)
    assert faces.shape[0] == 768 and surface_size('box', {'extents': [0.1, 0.1, 0.1],
                                                          'resolution': 0.0125}) == (386, 768)
    error = error_of(scene_with({'type': 'box', 'extents': [0.1, -0.1, 0.1]}))
    assert 'out of range' in str(error)


def test_surface_sizes_are_what_the_generators_make():
    cases = [('sphere', {'subdivisions': 2}), ('blob', {'subdivisions': 3}),
             ('capsule', {'sections': 12}), ('box', {'extents': [0.1, 0.05, 0.02],
                                                     'resolution': 0.01}),
             ('torus', {'major_sections': 20, 'minor_sections': 10})]
    for kind, params in cases:
        vertices, faces = make_shape(kind, **params)
        assert surface_size(kind, params) == (vertices.shape[0], faces.shape[0]), kind
    assert set(SHAPE_PARAMETERS) == {kind for kind, _ in cases}


def test_a_huge_build_is_refused_before_any_work_with_the_estimate():
    raw = scene_with({'type': 'box', 'extents': [0.12, 0.12, 0.06], 'resolution': 1e-4})
    error = error_of(raw)
    assert error.field == 'objects[0].shape'
    text = str(error)
    assert 'build too large' in text and 'limits.max_dense_vertices' in text
    assert '5760002 dense vertices' in text  # 2 * (1200^2 + 2 * 1200 * 600) + 2
    assert 'limits.max_dense_vertices = 2000000' in text
    raw['limits'] = {'max_dense_vertices': 10_000_000, 'max_memory_mb': 1e6}
    scene = scene_from_mapping(raw, '/scenes/limits_test.yaml')  # raised on purpose: allowed
    assert scene.limits.max_dense_vertices == 10_000_000
    small = scene_with({'type': 'sphere'}, limits={'max_tets': 10})
    error = error_of(small)
    assert error.field == 'objects[0].coarse.target_faces' and 'limits.max_tets' in str(error)
    deep = scene_with({'type': 'sphere'})
    deep['objects'][0]['sphere_tree'] = {'branching': 16, 'depth': 6}
    error = error_of(deep)
    assert error.field == 'objects[0].sphere_tree' and 'limits.max_spheres' in str(error)
    grid = scene_with({'type': 'sphere'})
    grid['objects'][0]['sphere_tree'] = {'distance_grid_cells': 512}
    error = error_of(grid)
    assert 'limits.max_memory_mb' in str(error) and 'MiB' in str(error)
    error = error_of(scene_with({'type': 'sphere'}, limits={'max_tets': -1}))
    assert error.field == 'limits.max_tets'


def test_the_estimate_of_a_shipped_sized_object_is_modest():
    scene = scene_from_mapping(scene_with({'type': 'blob', 'subdivisions': 4}))
    estimate = estimate_object(scene.objects[0])
    assert estimate.dense_vertices == 2562 and estimate.dense_faces == 5120
    assert 0 < estimate.tets < 10_000 and estimate.spheres == 1 + 8 + 64 + 512
    assert math.isfinite(estimate.memory_mb) and estimate.memory_mb < 200


def test_an_unknown_method_name_is_an_unknown_value_not_out_of_range():
    raw = scene_with({'type': 'box'})
    raw['objects'][0]['coarse'] = {'method': 'voxels'}
    error = error_of(raw)
    assert error.field == 'objects[0].coarse.method'
    assert 'unknown value' in str(error) and 'out of range' not in str(error)
    assert "'voxels'" in str(error) and 'lattice' in str(error)
    raw['objects'][0]['coarse'] = {'cells': 1}
    assert 'out of range' in str(error_of(raw))
