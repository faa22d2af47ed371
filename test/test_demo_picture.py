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


def test_every_title_stays_inside_the_picture():
    from dftc_ros.demo import demo_figure, FIGURE_DPI
    import matplotlib.pyplot as plt

    rows = [{'sim_time_s': 0.001 * k, 'level_reached': 3, 'force_a_n': 0.5, 'force_b_n': 0.5,
             'force_c_n': 0.0} for k in range(4)]
    # the demo's longest titles: a peak force, a time and a label of 100+ leaf spheres
    # (one line, they ran 4 px past the left edge of a 3-panel picture)
    shot = _shot()
    centres = np.random.default_rng(0).uniform(-0.01, 0.01, (120, 3))
    shot['spheres'] = [(centres, np.full(120, 0.002)), (centres, np.full(120, 0.002)),
                       (np.zeros((0, 3)), np.zeros(0))]
    shot['levels'] = [3, 3, -1]
    figure = demo_figure([('peak contact (0.494 N)', shot), ('final state', shot)],
                         ['a', 'b', 'c'], rows)
    figure.set_dpi(FIGURE_DPI)
    renderer = figure.canvas.get_renderer()
    width, height = figure.bbox.width, figure.bbox.height
    titles = [axes.title for axes in figure.axes if axes.get_title()]
    assert len(titles) == 3
    for text in titles + [figure._suptitle]:
        box = text.get_window_extent(renderer)
        assert box.x0 >= 0 and box.x1 <= width and box.y1 <= height, text.get_text()
    plt.close(figure)
