"""Checks of the pieces of ``dftc bench fem`` that do not need the shared meshes."""

from dftc_ros.bench import fem as bench
from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics import fem
import numpy as np


def test_numpy_baseline_computes_the_same_forces():
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (2, 2, 2))
    geometry = fem.prepare_tets(rest, tets)
    params = fem.elastic_parameters(bench.MATERIAL)
    rng = np.random.default_rng(0)
    x = rest + 0.01 * rng.standard_normal(rest.shape)
    x[0] += 0.08  # some tets below the inversion threshold
    v = rng.standard_normal(rest.shape)
    expected = fem.tet_forces(x, v, geometry, params)
    assert np.allclose(bench.numpy_tet_forces(x, v, geometry, params), expected,
                       rtol=1e-10, atol=1e-10 * np.abs(expected).max())


def test_vtk_file_lists_points_and_tets(tmp_path):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (1, 1, 1))
    path = tmp_path / 'box.vtk'
    bench.write_vtk(path, rest, tets)
    lines = path.read_text().splitlines()
    assert lines[4] == f'POINTS {len(rest)} double'
    cells = lines.index(f'CELLS {len(tets)} {5 * len(tets)}')
    assert [int(i) for i in lines[cells + 1].split()] == [4] + tets[0].tolist()
    assert lines[-1] == '10'


def test_peer_ratios_pair_each_round_so_a_slow_round_does_not_skew_them():
    # the machine slowed down 4x in the middle round, ours and the peer timed in it alike;
    # in the last round the peer was slower (per round: 4, 4, 6)
    ours = [2.0, 0.5, 2.4]
    theirs = [0.5, 0.125, 0.4]
    assert bench.paired_ratios(ours, theirs) == 4.0
    # the ratio of the medians mixes rounds (2.0 / 0.4 = 5)
    assert float(np.median(ours) / np.median(theirs)) == 5.0
