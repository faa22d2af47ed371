"""``dftc bench messages`` runs end to end on tiny sizes, and its torus is a closed mesh."""

import argparse

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.bench import messages  # noqa: E402, I100

pytestmark = pytest.mark.ros


def test_torus_is_closed_and_consistently_wound():
    vertices, faces = messages.torus(600)
    assert len(faces) == 2 * len(vertices)
    edges = np.concatenate((faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]))
    directed = {tuple(edge) for edge in edges.tolist()}
    assert len(directed) == len(edges)  # no directed edge twice: consistent winding
    assert all((b, a) in directed for a, b in directed)  # every edge has its twin: closed
    assert len(vertices) - len(directed) // 2 + len(faces) == 0  # Euler characteristic of a torus


def test_bench_runs_on_tiny_sizes(capsys):
    parser = argparse.ArgumentParser()
    messages.add_arguments(parser)
    args = parser.parse_args(['--sizes', '50', '--repeats', '1', '--delivery-points', '500',
                              '--mesh-vertices', '200', '--naive-limit', '0.1'])
    assert messages.run(args) == 0
    output = capsys.readouterr().out
    assert 'naive/fast' in output
    assert 'in-process delivery' in output
    assert 'shape_msgs/Mesh' in output
