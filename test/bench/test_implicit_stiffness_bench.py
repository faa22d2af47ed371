"""Checks of ``dftc bench implicit-stiffness`` on a box (no shared meshes needed)."""

from types import SimpleNamespace

from dftc_ros.bench import implicit_stiffness as bench
from dftc_ros.core.coarse.tet_grid import box_tet_mesh
import numpy as np


def _box():
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (6, 6, 6))
    return SimpleNamespace(name='box', vertices=rest, tets=tets.astype(np.int32), lift=0.0005)


def test_errors_are_zero_against_itself_and_measure_a_shift():
    trajectory = np.random.default_rng(0).standard_normal((5, 8, 3))
    assert bench.errors_mm(trajectory, trajectory) == (0.0, 0.0)
    shifted = trajectory + np.array([0.0, 0.0, 1e-3])
    centroid, end = bench.errors_mm(shifted, trajectory)
    assert np.isclose(centroid, 1.0) and np.isclose(end, 1.0)


def test_sweep_rows_of_a_stiff_box():
    rows = bench.sweep([_box()], [5e8], seconds=0.03, rounds=1)  # stiff: RK4 ~60 substeps
    by_variant = {row['variant']: row for row in rows}
    assert set(by_variant) == {label for label, _, _ in bench.VARIANTS}
    rk4, implicit = by_variant['rk4'], by_variant['implicit']
    jacobi = by_variant['implicit block-Jacobi']
    assert rk4['substeps_mean'] > 5 and implicit['substeps_mean'] == 1.0
    assert rk4['cpu_ratio_to_rk4'] == 1.0
    assert implicit['factorizations'] >= 1 and jacobi['factorizations'] == 0
    assert implicit['cg_iterations_per_solve'] < jacobi['cg_iterations_per_solve']
    # the preconditioner changes the cost, not the step
    assert abs(implicit['centroid_rms_error_mm'] - jacobi['centroid_rms_error_mm']) < 0.01
    for row in rows:
        assert row['ok'] and set(row) == set(bench.COLUMNS)
        assert 0.0 <= row['centroid_rms_error_mm'] < 10.0
        assert 0.0 <= row['end_max_error_mm'] < 10.0
