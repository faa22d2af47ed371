"""Preparation errors name the scene file, the object, the field, whose mesh and the fix."""

from dftc_ros.core.errors import DftcError
from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.prepare import ObjectPreparationError, PreparedCache
from dftc_ros.core.scene import scene_from_mapping
from dftc_ros.core.world import prepare_scene
from dftc_ros.prepare_cli import _quality
import numpy as np
import pytest


def test_a_broken_user_file_is_named_with_scene_object_field_and_fix(tmp_path):
    # a big hole (MeshFix, when installed, would close it) in a file of two bodies: refused
    v, f = make_shape('blob')
    keep = v[f].mean(axis=1)[:, 2] < 0.3 * v[:, 2].max()
    other, other_faces = make_shape('sphere')
    v = np.vstack([v, 0.2 * other + np.array([5.0, 0.0, 0.0])])
    f = np.vstack([f[keep], other_faces + (v.shape[0] - other.shape[0])])
    path = tmp_path / 'scan.obj'
    lines = [f'v {x} {y} {z}' for x, y, z in v]
    lines += [f'f {a + 1} {b + 1} {c + 1}' for a, b, c in f]
    path.write_text('\n'.join(lines) + '\n')
    scene = scene_from_mapping({'objects': [
        {'name': 'ball', 'shape': {'type': 'sphere'}},
        {'name': 'scan', 'mesh': str(path)}]}, str(tmp_path / 'scene.yaml'))
    with pytest.raises(ObjectPreparationError) as info:
        prepare_scene(scene, PreparedCache(tmp_path / 'cache'))
    text = str(info.value)
    assert 'scene.yaml: objects[1] (scan), field mesh' in text
    assert 'your mesh file' in text and 'scan.obj' in text and 'fix:' in text
    assert isinstance(info.value, DftcError)


def test_small_quality_values_use_scientific_notation():
    assert _quality(8.7e-4) == '8.7e-04'
    assert _quality(0.25) == '0.250'
    assert _quality(0.0) == '0.000'
    assert np.isfinite(float(_quality(3e-7)))


def test_a_missing_mesh_file_asks_for_the_path_not_for_a_repair(tmp_path, monkeypatch):
    import dftc_ros.core.plan as plan

    def no_build(*args, **kwargs):
        raise AssertionError('an object was built before the missing file was reported')

    monkeypatch.setattr(plan, 'prepare_object', no_build)
    (tmp_path / 'scenes').mkdir()
    scene = scene_from_mapping({'objects': [
        {'name': 'ball', 'shape': {'type': 'sphere'}},
        {'name': 'part', 'mesh': 'meshes/part.stl'}]}, str(tmp_path / 'scenes' / 'scene.yaml'))
    with pytest.raises(ObjectPreparationError) as info:
        prepare_scene(scene, PreparedCache(tmp_path / 'cache'))
    text = str(info.value)
    assert 'scene.yaml: objects[1] (part), field mesh' in text
    assert str(tmp_path / 'scenes' / 'meshes' / 'part.stl') in text  # resolved where it looked
    assert 'file does not exist' in text and 'correct the path' in text
    assert 'repair the file' not in text


def test_a_file_read_in_metres_larger_than_ten_metres_gets_a_unit_hint(tmp_path):
    from dftc_ros.core.mesh.mesh_io import DenseMesh
    from dftc_ros.core.prepare import large_extent_hint

    vertices, faces = make_shape('sphere')
    unit = vertices / np.ptp(vertices, axis=0).max()  # largest extent 1
    scene = scene_from_mapping({'objects': [
        {'name': 'part', 'mesh': 'part.stl'},
        {'name': 'part_mm', 'mesh': 'part.stl', 'units': 'mm'},
        {'name': 'sized', 'mesh': 'part.stl', 'size': 0.06},
        {'name': 'ball', 'shape': {'type': 'sphere'}}]}, str(tmp_path / 'scene.yaml'))
    big = DenseMesh(60.0 * unit, faces, 'part.stl')
    hint = large_extent_hint(scene.objects[0], big)
    assert 'largest extent 60 m' in hint and 'units:' in hint and 'part.stl' in hint
    assert large_extent_hint(scene.objects[0], DenseMesh(5.0 * unit, faces, 'part.stl')) == ''
    for spec in scene.objects[1:]:  # a unit, a size or a shape given: no hint
        assert large_extent_hint(spec, big) == ''
