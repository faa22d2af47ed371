"""Scene files: shipped scenes validate; every bad field is named with value and range."""

from pathlib import Path

from dftc_ros.core.errors import SceneError
from dftc_ros.core.scene import config_dir, find_scene, load_scene, scene_from_mapping
import pytest
import yaml

SHIPPED = sorted(config_dir().glob('*.yaml'))


def minimal(**overrides):
    raw = {'objects': [{'name': 'a', 'shape': {'type': 'blob'}},
                       {'name': 'b', 'shape': {'type': 'sphere'}, 'kind': 'static'}]}
    raw.update(overrides)
    return raw


def error_of(raw, path='scene.yaml'):
    with pytest.raises(SceneError) as info:
        scene_from_mapping(raw, path)
    return info.value


def test_shipped_scenes_exist_and_validate():
    names = {p.stem for p in SHIPPED}
    assert {'default', 'bunny_bunny', 'bunny_dragon', 'dragon_dragon', 'tool_press'} <= names
    for path in SHIPPED:
        if path.stem.endswith('_params'):
            continue  # ROS parameter files, not scenes
        scene = load_scene(path)
        assert scene.objects, path
        assert scene.collision_pairs(), path


def test_default_scene_is_two_deformable_blobs_that_meet():
    scene = load_scene(find_scene('default'))
    assert [o.kind for o in scene.objects] == ['deformable', 'deformable']
    assert all(o.shape['type'] == 'blob' for o in scene.objects)
    left, right = scene.objects
    closing_speed = left.velocity.linear[0] - right.velocity.linear[0]
    assert left.pose.position[0] < right.pose.position[0] and closing_speed > 0


def test_tool_scene_has_a_kinematic_tool_and_a_deformable_body():
    scene = load_scene(find_scene('tool_press'))
    kinds = {o.name: o.kind for o in scene.objects}
    assert kinds == {'block': 'deformable', 'tool': 'kinematic'}
    assert scene.object_named('tool').motion.twist.linear[2] < 0


def test_unknown_keys_are_errors_at_every_level():
    e = error_of(minimal(colour='red'))
    assert e.field == 'colour' and 'unknown key' in str(e)
    raw = minimal()
    raw['objects'][0]['material'] = {'youngs_modulus': 1e5, 'poisson': 0.3}
    e = error_of(raw)
    assert e.field == 'objects[0].material.poisson'
    raw = minimal(collision={'deadline': 1e-3, 'budget': 5})
    assert error_of(raw).field == 'collision.budget'


@pytest.mark.parametrize('field, value, expected_text', [
    ('poisson_ratio', 0.5, '[0, 0.5)'),
    ('poisson_ratio', -0.1, '[0, 0.5)'),
    ('youngs_modulus', 0.0, 'Pa'),
    ('density', float('nan'), 'finite'),
    ('damping_psi', -1.0, 'Pa s'),
])
def test_out_of_range_material_names_file_field_value_and_range(field, value, expected_text):
    raw = minimal()
    raw['objects'][1]['material'] = {field: value}
    e = error_of(raw, '/tmp/my_scene.yaml')
    text = str(e)
    assert text.startswith('/tmp/my_scene.yaml: objects[1].material.' + field)
    assert expected_text in text
    assert repr(value) in text or 'nan' in text


def test_other_range_and_type_errors():
    assert error_of(minimal(time_step=0.5)).field == 'time_step'
    assert error_of(minimal(gravity=[0, 0])).field == 'gravity'
    assert error_of(minimal(collision={'deadline': 0})).field == 'collision.deadline'
    raw = minimal()
    raw['objects'][0]['pose'] = {'orientation': [0, 0, 0, 2]}
    assert 'unit quaternion' in str(error_of(raw))
    raw = minimal()
    raw['objects'][1]['name'] = 'a'
    assert 'duplicate object name' in str(error_of(raw))
    raw = minimal()
    raw['objects'][0]['name'] = 'bad name'
    assert error_of(raw).field == 'objects[0].name'
    raw = minimal()
    raw['objects'][0]['mesh'] = 'x.obj'
    assert 'exactly one of mesh' in str(error_of(raw))
    raw = minimal()
    raw['objects'][0]['kind'] = 'jelly'
    assert error_of(raw).field == 'objects[0].kind'
    raw = minimal(collision={'pairs': [['a', 'ghost']]})
    assert 'unknown object' in str(error_of(raw))
    raw = minimal()
    raw['objects'][0]['coarse'] = {'target_faces': 2}
    assert error_of(raw).field == 'objects[0].coarse.target_faces'
    raw = minimal()
    raw['objects'][0]['motion'] = {'linear': [0, 0, 1]}
    assert 'only kinematic' in str(error_of(raw))


def test_mesh_paths_resolve_against_the_scene_file_and_environment(tmp_path, monkeypatch):
    scene_file = tmp_path / 'sub' / 'scene.yaml'
    scene_file.parent.mkdir()
    raw = minimal()
    raw['objects'][0] = {'name': 'a', 'mesh': '../models/thing.obj'}
    raw['objects'][1]['mesh'] = '${MY_MODELS:-/opt/models}/other.stl'
    del raw['objects'][1]['shape']
    scene_file.write_text(yaml.safe_dump(raw))
    scene = load_scene(scene_file)
    assert scene.objects[0].mesh == str((tmp_path / 'models' / 'thing.obj').resolve())
    assert scene.objects[1].mesh == str(Path('/opt/models/other.stl').resolve())
    monkeypatch.setenv('MY_MODELS', str(tmp_path))
    assert load_scene(scene_file).objects[1].mesh == str(tmp_path / 'other.stl')


def test_missing_and_malformed_scene_files(tmp_path):
    with pytest.raises(SceneError, match='does not exist'):
        load_scene(tmp_path / 'none.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('objects: [unclosed\n')
    with pytest.raises(SceneError, match='not valid YAML'):
        load_scene(bad)
    with pytest.raises(SceneError, match='no such scene'):
        find_scene('no_such_scene_name')


def test_collision_pairs_skip_passive_pairs_and_honour_explicit_lists():
    raw = minimal()
    raw['objects'].append({'name': 'c', 'shape': {'type': 'box'}, 'kind': 'kinematic'})
    assert scene_from_mapping(raw).collision_pairs() == [(0, 1), (0, 2)]
    raw['collision'] = {'pairs': [['c', 'a']]}
    assert scene_from_mapping(raw).collision_pairs() == [(0, 2)]
