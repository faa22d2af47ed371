"""Per-object units and size: mm / cm / m / inch and a target largest extent."""

from dftc_ros.core.errors import MeshError, SceneError
from dftc_ros.core.mesh.mesh_io import load_mesh, mesh_from_spec
from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.scene import scene_from_mapping
import numpy as np
import pytest


def _scene(**fields):
    obj = {'name': 'a', 'shape': {'type': 'blob'}}
    obj.update(fields)
    return scene_from_mapping({'objects': [obj]}, 'scene.yaml')


def _write_obj(path, vertices, faces):
    lines = [f'v {x} {y} {z}' for x, y, z in vertices]
    lines += [f'f {a + 1} {b + 1} {c + 1}' for a, b, c in faces]
    path.write_text('\n'.join(lines) + '\n')


@pytest.mark.parametrize('units, factor', [('mm', 1e-3), ('cm', 1e-2), ('m', 1.0),
                                           ('inch', 0.0254)])
def test_units_become_metres_per_mesh_unit(units, factor):
    spec = _scene(units=units, scale=2.0).objects[0]
    assert spec.scale == pytest.approx(2.0 * factor)
    assert spec.size is None


def test_size_scales_a_millimetre_file_to_its_target_extent(tmp_path):
    v, f = make_shape('blob')
    v = v / np.ptp(v, axis=0).max() * 2000.0      # a 2000-unit model, like the toolkit's
    path = tmp_path / 'big.obj'
    _write_obj(path, v, f)
    with pytest.raises(MeshError, match='units'):
        load_mesh(path)                            # refused in metres, and told how
    dense = mesh_from_spec(str(path), None, size=0.2)
    assert dense.extent == pytest.approx(0.2)
    assert load_mesh(path, scale=1e-3).extent == pytest.approx(2.0)
    # the tree command's own units: no range refusal
    assert load_mesh(path, check_extent=False).extent == pytest.approx(2000.0)


def test_bad_units_and_size_name_file_field_value_and_range():
    with pytest.raises(SceneError) as info:
        _scene(units='furlong')
    text = str(info.value)
    assert 'scene.yaml' in text and 'objects[0].units' in text and 'furlong' in text
    assert 'mm' in text and 'inch' in text
    with pytest.raises(SceneError) as info:
        _scene(size=500.0)
    assert 'objects[0].size' in str(info.value) and '100' in str(info.value)
    with pytest.raises(SceneError, match='objects\\[0\\].size: sets the scale itself'):
        _scene(size=0.2, scale=3.0)
    with pytest.raises(SceneError, match='give size or units'):
        _scene(size=0.2, units='mm')
