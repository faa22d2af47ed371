"""The one-pass implicit system, its block-Jacobi CG and the implicit integrator built on them."""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.fem import elastic_parameters, lumped_masses, prepare_tets
from dftc_ros.core.physics.implicit_system import (assemble_implicit_system, block_jacobi_cg,
                                                   has_vertex_blocks, invert_vertex_blocks)
from dftc_ros.core.physics.material import Material
from dftc_ros.core.physics.static import body_static_equilibrium
from dftc_ros.core.physics.tangent import TangentAssembler
import numpy as np
import pytest
import scipy.sparse.linalg

DAMPED = Material(5e4, 0.3, 1000.0, damping_phi=0.5, damping_psi=2.0)


def _deformed_box(seed=3, noise=0.02):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    geometry = prepare_tets(rest, tets, 'box')
    rng = np.random.default_rng(seed)
    x = rest + noise * rng.standard_normal(rest.shape)
    x[5] = x[30]  # degenerate and inverted tets: the projection and the inversion term
    v = rng.standard_normal(rest.shape)
    return rest, geometry, x, v


def _assemble(geometry, x, v, params, masses, dt):
    assembler = TangentAssembler(geometry, len(x))
    data = np.zeros(assembler.nnz)
    kv = np.zeros_like(x)
    filtered = assemble_implicit_system(
        x, v, geometry.tets, geometry.inv_rest_edges, geometry.rest_volumes,
        params.lame_lambda, params.lame_mu, params.damping_phi, params.damping_psi,
        params.inversion_stiffness, params.inversion_threshold, dt, np.repeat(masses, 3),
        assembler.block_slots, assembler.diagonal_slots, data, kv)
    return assembler, data, kv, filtered


@pytest.mark.parametrize('noise', [0.0, 0.002, 0.02])
def test_one_pass_system_matches_the_column_tangent(noise):
    rest, geometry, x, v = _deformed_box(noise=noise)
    if noise == 0.0:
        x = rest.copy()
    params = elastic_parameters(DAMPED)
    masses = lumped_masses(geometry, DAMPED.density, len(rest))
    dt = 1e-3
    assembler, data, kv, filtered = _assemble(geometry, x, v, params, masses, dt)
    stiffness, damping, reference_filtered = assembler.assemble(x, v, params, project=True)
    reference = -dt * damping - dt * dt * stiffness
    reference[assembler.diagonal_slots] += np.repeat(masses, 3)
    assert filtered == reference_filtered
    if noise == 0.02:
        assert filtered > 0  # the definite projection was exercised
    np.testing.assert_allclose(data, reference, rtol=0, atol=1e-12 * np.abs(reference).max())
    expected_kv = (assembler.matrix(stiffness) @ v.ravel()).reshape(-1, 3)
    np.testing.assert_allclose(kv, expected_kv, rtol=0,
                               atol=1e-12 * np.abs(expected_kv).max())


def test_vertex_block_inverses_and_cg_against_numpy_and_scipy():
    rest, geometry, x, v = _deformed_box()
    params = elastic_parameters(DAMPED)
    masses = lumped_masses(geometry, DAMPED.density, len(rest))
    assembler, data, _, _ = _assemble(geometry, x, v, params, masses, 1e-3)
    assert has_vertex_blocks(assembler.indptr, assembler.indices)
    inverse = np.zeros((len(rest), 3, 3))
    assert invert_vertex_blocks(data, assembler.vertex_block_slots, inverse) == 0
    blocks = data[assembler.vertex_block_slots]
    np.testing.assert_allclose(inverse, np.linalg.inv(blocks), rtol=1e-10, atol=0)
    rhs = np.random.default_rng(0).standard_normal(3 * len(rest))
    exact = scipy.sparse.linalg.spsolve(assembler.matrix(data).tocsc(), rhs)
    for start in (np.zeros_like(rhs), exact + 1e-3):
        solution = start.copy()
        iterations, residual = block_jacobi_cg(assembler.indptr, assembler.indices, data,
                                               inverse, rhs, solution, 1e-10, 500)
        assert 0 < iterations < 500 and residual <= 1e-10
        np.testing.assert_allclose(solution, exact, rtol=0, atol=1e-8 * np.abs(exact).max())
    loose = np.zeros_like(rhs)
    block_jacobi_cg(assembler.indptr, assembler.indices, data, inverse, rhs, loose, 1e-3, 500)
    residual = np.linalg.norm(assembler.matrix(data) @ loose - rhs) / np.linalg.norm(rhs)
    assert residual <= 1e-3


def test_scalar_pattern_is_not_taken_for_vertex_blocks():
    assembler = TangentAssembler(_deformed_box()[1], 64)
    indices = assembler.indices.copy()
    indices[1], indices[2] = indices[2], indices[1]
    assert has_vertex_blocks(assembler.indptr, assembler.indices)
    assert not has_vertex_blocks(assembler.indptr, indices)
    assert not has_vertex_blocks(assembler.indptr[:-1], assembler.indices)


def test_reused_system_gives_the_fresh_stiffness_times_velocity():
    rest, _, x, _ = _deformed_box(noise=0.003)
    x[5] = rest[5]
    body = DeformableBody(rest, box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))[1], DAMPED,
                          integrator='implicit')
    integrator = body._integrator('implicit')
    model = body._force_model()
    velocities = np.random.default_rng(1).standard_normal(rest.shape)
    integrator._system(x, np.zeros_like(x), 1e-3, model, body.params)  # assembles
    assert integrator.assemblies == 1
    integrator._system(x, velocities, 1e-3, model, body.params)  # reuses
    assert integrator.assemblies == 1
    reused = integrator._stiffness_velocity.copy()
    integrator._jacobian_age = -1
    integrator._system(x, velocities, 1e-3, model, body.params)
    assert integrator.assemblies == 2
    np.testing.assert_allclose(reused, integrator._stiffness_velocity, rtol=0,
                               atol=1e-9 * np.abs(reused).max())
    # a move beyond the drift limit reassembles
    moved = x.copy()
    moved[0] += 10 * integrator._drift_limit
    integrator._system(moved, velocities, 1e-3, model, body.params)
    assert integrator.assemblies == 3


def test_implicit_cantilever_settles_on_the_static_solution():
    """A damped clamped beam at 1 ms steps ends where the static solver puts it."""
    rest, tets = box_tet_mesh((0.2, 0.02, 0.02), (10, 1, 1))
    beam = Material(1e7, 0.3, 1000.0, damping_phi=0.0, damping_psi=2e5)
    clamped = np.flatnonzero(rest[:, 0] < 1e-9)
    tip = np.flatnonzero(rest[:, 0] > 0.2 - 1e-9)
    body = DeformableBody(rest, tets, beam, integrator='implicit', fixed=clamped)
    for _ in range(600):
        report = body.step(1e-3)
        assert report.ok and report.substeps == 1
    static = body_static_equilibrium(body, start=rest)
    expected = (static - rest)[tip, 2].mean()
    measured = (body.positions - rest)[tip, 2].mean()
    assert expected < -1e-3  # a real deflection (mm), not a rounding
    assert measured == pytest.approx(expected, rel=0.01)
    assert body.energy().kinetic < 1e-6 * abs(body.masses.sum() * 9.81 * expected)
    integrator = body._integrator('implicit')
    assert integrator.assemblies < integrator.substeps_total  # the system was reused


def test_implicit_undamped_energy_never_grows_and_decays():
    """Backward Euler dissipates: an undamped cube from 30 % compression loses energy."""
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    undamped = Material(1e5, 0.3, 1000.0)
    body = DeformableBody(rest, tets, undamped, integrator='implicit', gravity=(0, 0, 0),
                          positions=rest * np.array([0.7, 1.0, 1.0]))
    start = body.energy().total
    energies = []
    for _ in range(300):
        report = body.step(1e-3)
        assert report.ok
        energies.append(report.energy.total)
    assert max(energies) <= start * (1 + 1e-6)
    assert energies[-1] < 0.9 * start
    assert report.inverted_count == 0
