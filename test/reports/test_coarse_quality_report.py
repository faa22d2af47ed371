"""``dftc report coarse-quality``: rows for both methods, lattice free of slivers."""

from dftc_ros.core.mesh.mesh_io import load_shape
from dftc_ros.reports import coarse_quality


def test_rows_compare_lattice_and_tetgen_on_a_thin_torus():
    kind, params = coarse_quality.THIN['thin_torus']
    dense = load_shape(kind, **params)
    lattice = coarse_quality.measure('thin_torus', dense, 'lattice')
    tetgen = coarse_quality.measure('thin_torus', dense, 'tetgen')
    assert set(lattice) == set(coarse_quality.COLUMNS)
    assert lattice['defect'] == '' and float(lattice['min_radius_ratio']) >= 0.3
    assert float(lattice['step_ratio']) >= 0.5
    # TetGen slivers on the thin tube: written in scientific notation, a much shorter step
    assert 'e-' in tetgen['min_radius_ratio']
    assert float(tetgen['stable_step_s']) < 0.2 * float(lattice['stable_step_s'])
