"""A moving body that starts inside the ground plane is refused before it is thrown out of it."""

from pathlib import Path
from types import SimpleNamespace

from dftc_ros.core.errors import SceneError
from dftc_ros.core.prepare import check_ground_clearance, prepare_dense
from dftc_ros.core.scene import find_scene, load_scene
import numpy as np
import pytest

CONFIG = Path(__file__).resolve().parents[2] / 'config'

SCENE = """
name: sunk
time_step: 0.001
gravity: [0, 0, -9.81]
ground: {{height: {height}, stiffness: 2.0e3, damping: 0.5}}
objects:
  - name: ball
    kind: {kind}
    shape: {{type: sphere, radius: 0.03}}
    pose: {{position: [0.0, 0.0, {z}], orientation: {orientation}}}
"""


def _sphere_points(radius=0.03):
    """Return points of a sphere of ``radius`` around the origin (the dense mesh stand-in)."""
    rng = np.random.default_rng(3)
    points = rng.normal(size=(400, 3))
    points = np.vstack([points, [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]])  # the poles
    return radius * points / np.linalg.norm(points, axis=1, keepdims=True)


def _check(tmp_path, z, kind='deformable', height=0.0, orientation='[0, 0, 0, 1]', points=None):
    path = tmp_path / 'sunk.yaml'
    path.write_text(SCENE.format(z=z, kind=kind, height=height, orientation=orientation))
    scene = load_scene(str(path))
    vertices = _sphere_points() if points is None else points
    check_ground_clearance(scene, [SimpleNamespace(dense=SimpleNamespace(vertices=vertices))])
    return path


@pytest.mark.parametrize('kind', ['deformable', 'rigid'])
def test_a_body_started_deep_in_the_ground_is_refused_with_a_position_that_fits(
        tmp_path, kind):
    with pytest.raises(SceneError) as caught:
        _check(tmp_path, z=0.006, kind=kind)
    message = str(caught.value)
    assert str(tmp_path / 'sunk.yaml') in message
    assert 'objects[0].pose.position (ball)' in message
    assert f'the {kind} body starts 24 mm inside the ground plane' in message
    lowest = float(message.split('e.g. [')[1].split(']')[0].split(',')[2])
    assert lowest == pytest.approx(0.03, abs=2e-3)  # the radius: the sphere then touches


def test_a_body_resting_on_or_above_the_ground_and_passive_bodies_pass(tmp_path):
    _check(tmp_path, z=0.03)              # touching
    _check(tmp_path, z=0.0298)            # 0.2 mm: within 1 % of its 60 mm extent
    _check(tmp_path, z=0.5)
    _check(tmp_path, z=-1.0, kind='kinematic')   # feels no ground
    _check(tmp_path, z=-1.0, kind='static')


def test_the_ground_height_and_the_orientation_are_taken_into_account(tmp_path):
    with pytest.raises(SceneError, match='starts 20 mm inside'):
        _check(tmp_path, z=0.06, height=0.05)   # lowest point 0.03 below the plane at 0.05
    rod = np.array([[0.0, 0.0, -0.05], [0.0, 0.0, 0.05], [0.01, 0.0, 0.0]])
    _check(tmp_path, z=0.06, points=rod)         # upright: lowest point at 0.01
    half_turn_x = '[0.7071068, 0, 0, 0.7071068]'  # lies along y: lowest point 0.06 - 0
    _check(tmp_path, z=0.02, points=rod, orientation=half_turn_x)
    with pytest.raises(SceneError, match='starts 30 mm inside'):
        _check(tmp_path, z=0.02, points=rod)


@pytest.mark.parametrize('name', ['default', 'tool_press', 'crowd'])
def test_the_shipped_procedural_scenes_clear_their_ground(name, tmp_path):
    from dftc_ros.core.prepare import PreparedCache

    scene = load_scene(str(find_scene(name)))
    cache = PreparedCache(tmp_path, enabled=False)
    dense = [SimpleNamespace(dense=prepare_dense(spec, cache, {})) for spec in scene.objects]
    check_ground_clearance(scene, dense)
