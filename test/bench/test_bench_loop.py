"""``dftc bench loop`` runs every section end to end on a tiny scene and tiny meshes."""

import argparse

import pytest

pytest.importorskip('rclpy')

from dftc_ros.bench import loop  # noqa: E402, I100
from dftc_ros.bench.loop_dense import dense_scene  # noqa: E402
from dftc_ros.core.mesh.shapes import make_shape  # noqa: E402
from dftc_ros.core.scene import scene_from_mapping  # noqa: E402
from nodes.node_scenes import two_blobs_scene, write_scene  # noqa: E402 (test/ is on sys.path)

pytestmark = [pytest.mark.ros, pytest.mark.integration]


@pytest.mark.parametrize('count', [500, 5_000, 100_000])
def test_dense_scene_has_the_vertex_count_it_reports(count):
    mapping, vertices = dense_scene(count)
    params = dict(scene_from_mapping(mapping).objects[0].shape)
    assert make_shape(params.pop('type'), **params)[0].shape[0] == vertices
    assert abs(vertices - count) / count < 0.05


def test_every_section_runs_on_tiny_inputs(tmp_path, capsys):
    scene = write_scene(tmp_path, two_blobs_scene(budget_mode='wall'))
    parser = argparse.ArgumentParser()
    loop.add_arguments(parser)
    args = parser.parse_args(['--scenes', str(scene), '--base-scene', str(scene),
                              '--steps', '4', '--warmup', '2', '--dense-sizes', '300',
                              '--dense-seconds', '0.3',
                              '--cache-dir', str(tmp_path / 'cache')])
    assert loop.run(args) == 0
    out = capsys.readouterr().out
    assert '| test_two_blobs | deadline 2 ms |' in out  # the cycle row, with its target
    assert '## dense' in out and '## leave-out' in out
    for variant in ('as shipped', 'dense_points subscriber', 'markers', 'static',
                    'broad phase rules every pair out', 'no collision pair'):
        assert variant in out
