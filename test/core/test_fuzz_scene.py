"""Fuzzing of the scene loader (issue 11 item 4): a SceneError naming file and field, or a scene.

Documents are drawn from the scene vocabulary (every key the loader knows, at the depth it
knows it, plus strangers) with arbitrary YAML values, and as raw text; each must load into a
valid scene with finite numbers or be refused with a :class:`SceneError` that names the file.
"""

import math

from dftc_ros.core.errors import SceneError
from dftc_ros.core.scene import load_scene, scene_from_mapping
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import yaml

FUZZ = settings(max_examples=200, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

LEAF = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 6, 10 ** 6),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                 st.sampled_from(['all', 'rk4', 'box', 'sphere', 'blob', 'kinematic', 'tests',
                                  '5e4', '-1', '1e-5', 'nan', '${HOME}/x.obj']))
VALUE = st.recursive(LEAF, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def numbers(size):
    return st.lists(st.one_of(st.floats(-2.0, 2.0), LEAF), min_size=size, max_size=size)


def maybe(mapping):
    """Return a strategy of sub-dicts of ``mapping`` (each key kept or dropped)."""
    return st.fixed_dictionaries({}, optional=mapping)


SHAPE = st.one_of(
    maybe({'type': st.sampled_from(['box', 'sphere', 'capsule', 'torus', 'blob', 'cube']),
           'extents': st.one_of(numbers(3), VALUE), 'resolution': st.one_of(
               st.floats(1e-6, 0.1), LEAF),
           'radius': st.one_of(st.floats(-0.1, 0.2), LEAF),
           'subdivisions': st.one_of(st.integers(-1, 9), LEAF), 'noise': LEAF,
           'minor_radius': LEAF, 'sections': LEAF}),
    VALUE)
OBJECT = st.one_of(maybe({
    'name': st.one_of(st.sampled_from(['a', 'b', 'tool', '1bad']), LEAF),
    'shape': SHAPE, 'mesh': st.one_of(st.just('missing.obj'), LEAF),
    'kind': st.one_of(st.sampled_from(['deformable', 'rigid', 'kinematic', 'static']), LEAF),
    'pose': maybe({'position': numbers(3), 'orientation': numbers(4)}),
    'velocity': maybe({'linear': numbers(3), 'angular': numbers(3)}),
    'material': maybe({'youngs_modulus': LEAF, 'poisson_ratio': LEAF, 'density': LEAF}),
    'coarse': maybe({'target_faces': LEAF, 'aggressiveness': LEAF}),
    'sphere_tree': maybe({'branching': LEAF, 'depth': LEAF, 'method': LEAF,
                          'level_spheres': VALUE, 'distance_grid_cells': LEAF}),
    'fixed_below': LEAF, 'motion': maybe({'linear': numbers(3), 'start': LEAF,
                                          'stop': LEAF}),
    'scale': LEAF, 'integrator': LEAF, 'steering': LEAF, 'colour': LEAF}), VALUE)
SCENE = st.one_of(maybe({
    'name': LEAF, 'time_step': st.one_of(st.floats(1e-5, 0.01), LEAF), 'duration': LEAF,
    'gravity': numbers(3), 'ground': st.one_of(st.none(), maybe(
        {'height': LEAF, 'stiffness': LEAF, 'damping': LEAF})),
    'contact': maybe({'stiffness': LEAF, 'damping': LEAF}),
    'collision': maybe({'deadline': LEAF, 'budget_mode': LEAF, 'test_budget': LEAF,
                        'pairs': st.one_of(st.just('all'), VALUE)}),
    'limits': maybe({'max_tets': LEAF, 'max_dense_vertices': LEAF}),
    'objects': st.one_of(st.lists(OBJECT, max_size=3), VALUE), 'extra': VALUE}), VALUE)


def _finite_numbers(value):
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, (tuple, list)):
        return all(_finite_numbers(v) for v in value)
    if isinstance(value, dict):
        return all(_finite_numbers(v) for v in value.values())
    if hasattr(value, '__dataclass_fields__'):
        return all(_finite_numbers(getattr(value, name)) for name in value.__dataclass_fields__
                   if name not in ('stop',))  # an open-ended motion may stop at inf
    return True


@FUZZ
@given(SCENE)
def test_scene_mappings_load_or_are_refused_naming_file_and_field(raw):
    try:
        scene = scene_from_mapping(raw, '/fuzz/scene.yaml')
    except SceneError as error:
        assert str(error).startswith('/fuzz/scene.yaml: ')
        assert error.field
        return
    assert scene.objects and _finite_numbers(scene)


@FUZZ
@given(st.one_of(SCENE.map(lambda raw: yaml.safe_dump(raw)), st.text(max_size=200)))
def test_scene_files_load_or_are_refused(tmp_path_factory, text):
    path = tmp_path_factory.mktemp('fuzz') / 'scene.yaml'
    path.write_text(text)
    try:
        scene = load_scene(path)
    except SceneError as error:
        assert str(error).startswith(str(path))
        return
    assert _finite_numbers(scene)
