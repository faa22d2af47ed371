"""``dftc demo`` end to end on a small scene: summary, picture and per-query table."""

import pytest

pytest.importorskip('rclpy')

from dftc_ros import cli  # noqa: E402, I100
from node_scenes import two_blobs_scene, write_scene  # noqa: E402

pytestmark = pytest.mark.ros


def test_demo_runs_the_nodes_and_writes_summary_picture_and_table(tmp_path, node_cache,
                                                                  capsys):
    scene = write_scene(tmp_path, two_blobs_scene())
    out = tmp_path / 'demo'
    code = cli.main(['demo', '--scene', str(scene), '--duration', '0.03', '--out', str(out),
                     '--cache-dir', node_cache])
    assert code == 0
    printed = capsys.readouterr()
    assert 'scene test_two_blobs: 30 steps (0.030 s simulated)' in printed.out
    assert 'sphere tests per query' in printed.out  # the scene's deterministic budget
    assert 'contacts: in' in printed.out and 'peak net force' in printed.out
    assert 'answers from root spheres only' in printed.out
    assert 'blow-ups 0, refused steps 0, adapted steps 0' in printed.out
    assert '100.0%' in printed.err  # the progress bar reached the end
    assert 'dftc demo: prepare: 2 objects in' in printed.err  # preparation is not silent
    png = (out / 'demo.png').read_bytes()
    assert png.startswith(b'\x89PNG') and len(png) > 10_000
    rows = (out / 'cycles.csv').read_text().splitlines()
    assert rows[0].startswith('sim_time_s,total_s,interrupted,contacts')
    assert len(rows) == 1 + 30  # one query per step in lockstep
    assert (out / 'summary.txt').read_text().startswith('scene test_two_blobs')


def test_demo_refuses_bad_options_with_the_reason(tmp_path, capsys):
    assert cli.main(['demo', '--duration', '-1', '--out', str(tmp_path)]) == 2
    assert '--duration' in capsys.readouterr().err
    assert cli.main(['demo', '--deadline', '0', '--out', str(tmp_path)]) == 2
    assert 'out of range' in capsys.readouterr().err


def test_the_picture_label_says_which_tree_level_it_draws():
    from dftc_ros.demo import sphere_label

    root = {'levels': [0, 0], 'leaf_level': 3, 'interrupted': True}
    assert sphere_label(root, 2) == ('2 contact spheres at tree level 0 of 3 (root spheres), '
                                     'interrupted answer')
    leaves = {'levels': [3, 3], 'leaf_level': 3, 'interrupted': False}
    assert sphere_label(leaves, 40) == '40 contact spheres at tree level 3 of 3 (leaves)'
    mixed = {'levels': [2, 3, -1], 'leaf_level': 3, 'interrupted': True}
    assert sphere_label(mixed, 9) == ('9 contact spheres at tree level 2, 3 of 3, '
                                      'interrupted answer')
    assert sphere_label(leaves, 0) == 'no contact spheres'


def test_summary_names_the_objects_that_blew_up_or_were_adapted():
    from types import SimpleNamespace

    from dftc_ros.demo import physics_problems

    counters = SimpleNamespace(blowups=[0, 3], refused_steps=[0, 1], adapted_steps=[2, 2])
    assert physics_problems(counters, ['a', 'b']) == (
        'blow-ups 3 (b 3), refused steps 1 (b 1), adapted steps 4 (a 2, b 2)')
