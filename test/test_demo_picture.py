"""The demo picture: limits from the objects in contact, spheres clipped, a time plot."""

from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.demo import draw, panel_limits
import numpy as np


def _shot(far=5.0):
    v, f = make_shape('sphere')
    v = v * 0.05
    meshes = [(v + [-0.04, 0, 0], f), (v + [0.04, 0, 0], f), (v + [far, 0, 0], f)]
    contact = (np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 30.0]]), np.array([0.004, 3.0]))
    spheres = [contact, contact, (np.zeros((0, 3)), np.zeros(0))]
    return {'time': 0.1, 'meshes': meshes, 'spheres': spheres, 'levels': [3, 2, -1],
            'leaf_level': 3, 'interrupted': False}


def test_limits_come_from_the_objects_in_contact_not_far_objects_or_spheres():
    low, high = panel_limits(_shot())
    assert high[0] < 1.0                    # the far third object does not widen the view
    assert np.all(high - low < 0.25)        # nor does the huge sphere centred at z = 30
    np.testing.assert_allclose(high - low, (high - low)[0])   # a cube: equal aspect


def test_draw_writes_panels_and_the_time_plot(tmp_path):
    rows = [{'sim_time_s': 0.001 * k, 'level_reached': min(k // 3, 3), 'force_a_n': 0.1 * k,
             'force_b_n': 0.1 * k, 'force_c_n': 0.0} for k in range(12)]
    path = tmp_path / 'demo.png'
    draw(path, [('peak contact', _shot()), ('final state', _shot(0.3))], ['a', 'b', 'c'], rows)
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert path.stat().st_size > 20000
