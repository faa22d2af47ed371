from dftc_ros.core.mesh.shapes import make_shape
from dftc_ros.core.spheretree import fit_error, mesh_query, sampling
import numpy as np
import pytest
from reference import naive_spheretree


def test_sphere_errors_match_the_reference():
    vertices, faces = make_shape('blob', subdivisions=3)
    q = mesh_query.build_mesh_query(vertices, faces)
    rng = np.random.default_rng(2)
    centers = rng.normal(scale=0.05, size=(6, 3))
    radii = rng.uniform(0.02, 0.12, size=6)
    got = fit_error.sphere_errors(q, centers, radii, subdivisions=1)
    dirs = sampling.sphere_directions(1)
    expected = [naive_spheretree.sphere_error(vertices, faces, c, r, dirs)
                for c, r in zip(centers, radii)]
    assert np.allclose(got, expected, atol=1e-12)


def test_error_is_zero_inside_and_the_gap_outside():
    vertices, faces = make_shape('sphere', radius=0.1, subdivisions=4)
    q = mesh_query.build_mesh_query(vertices, faces)
    e = fit_error.sphere_errors(q, np.zeros((3, 3)), np.array([0.05, 0.13, -1.0]), 2)
    assert e[0] == 0.0                      # inside the object
    assert e[1] == pytest.approx(0.03, abs=2e-4)  # concentric: 3 cm outside everywhere
    assert e[2] == -1.0                     # empty slot


def test_levels_report_toolkit_units_and_volume_outside():
    vertices, faces = make_shape('sphere', radius=0.1, subdivisions=4)
    centers = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    radii = np.array([0.12, 0.1])
    rows = fit_error.evaluate_levels(vertices, faces, centers, radii, np.array([0, 1, 2]), 1,
                                     volume_cells=48)
    scale = fit_error.toolkit_scale(vertices)
    assert scale == pytest.approx(2000 / 0.2, rel=1e-3)
    assert rows[0]['worst_error'] == pytest.approx(0.02 * scale, rel=0.02)
    shell = 4 / 3 * np.pi * (0.12 ** 3 - 0.1 ** 3)
    assert rows[0]['volume_outside_m3'] == pytest.approx(shell, rel=0.1)
    assert rows[1]['volume_outside_m3'] < 0.05 * shell
