"""The factored preconditioner of the implicit step: factor, triangular solves, CG, policy."""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.fem import elastic_parameters, lumped_masses, prepare_tets
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.implicit import FACTOR_AFTER_ITERATIONS
from dftc_ros.core.physics.implicit_system import (apply_factor, assemble_implicit_system,
                                                   block_jacobi_cg, factor_system,
                                                   factored_cg, invert_vertex_blocks)
from dftc_ros.core.physics.material import Material
from dftc_ros.core.physics.tangent import TangentAssembler
import numpy as np
import scipy.sparse.linalg

STIFF = Material(5e7, 0.3, 1000.0, damping_phi=0.0, damping_psi=2.0)


def _system(seed, noise=0.003, material=STIFF, dt=1e-3):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    geometry = prepare_tets(rest, tets, 'box')
    rng = np.random.default_rng(seed)
    x = rest + noise * rng.standard_normal(rest.shape)
    v = rng.standard_normal(rest.shape)
    params = elastic_parameters(material)
    masses = lumped_masses(geometry, material.density, len(rest))
    assembler = TangentAssembler(geometry, len(rest))
    data = np.zeros(assembler.nnz)
    assemble_implicit_system(x, v, geometry.tets, geometry.inv_rest_edges, geometry.rest_volumes,
                             params.lame_lambda, params.lame_mu, params.damping_phi,
                             params.damping_psi, params.inversion_stiffness,
                             params.inversion_threshold, dt, np.repeat(masses, 3),
                             assembler.block_slots, assembler.diagonal_slots, data,
                             np.zeros_like(x))
    return assembler, data


def test_factor_solves_the_system_like_scipy():
    assembler, data = _system(1)
    matrix = assembler.matrix(data)
    factor = factor_system(matrix)
    assert factor is not None and factor.nnz >= matrix.nnz // 2
    rhs = np.random.default_rng(2).standard_normal(matrix.shape[0])
    exact = scipy.sparse.linalg.spsolve(matrix.tocsc(), rhs)
    out = np.empty_like(rhs)
    apply_factor(*factor, rhs, np.empty_like(rhs), out)
    np.testing.assert_allclose(out, exact, rtol=0, atol=1e-10 * np.abs(exact).max())


def test_factored_cg_converges_from_the_factor_of_another_system():
    assembler, data = _system(1)
    _, other = _system(1, noise=0.0035)  # the body deformed 17 % further: a stale factor
    rhs = np.random.default_rng(3).standard_normal(3 * assembler.vertex_count)
    exact = scipy.sparse.linalg.spsolve(assembler.matrix(data).tocsc(), rhs)
    own = np.zeros_like(rhs)
    iterations, residual = factored_cg(assembler.indptr, assembler.indices, data,
                                       *factor_system(assembler.matrix(data)), rhs, own, 1e-10,
                                       100)
    assert iterations <= 2 and residual <= 1e-10
    stale = np.zeros_like(rhs)
    stale_iterations, residual = factored_cg(assembler.indptr, assembler.indices, data,
                                             *factor_system(assembler.matrix(other)), rhs,
                                             stale, 1e-10, 100)
    assert 2 < stale_iterations < 100 and residual <= 1e-10
    np.testing.assert_allclose(stale, exact, rtol=0, atol=1e-8 * np.abs(exact).max())
    inverse = np.zeros((assembler.vertex_count, 3, 3))
    invert_vertex_blocks(data, assembler.vertex_block_slots, inverse)
    jacobi = np.zeros_like(rhs)
    jacobi_iterations, _ = block_jacobi_cg(assembler.indptr, assembler.indices, data, inverse,
                                           rhs, jacobi, 1e-10, 1000)
    assert stale_iterations < jacobi_iterations / 2  # stiff: the factor pays even when stale


def test_a_singular_indefinite_or_nan_system_is_not_factored():
    assembler, data = _system(1)
    indefinite = data.copy()
    indefinite[assembler.diagonal_slots[7]] = -1e9
    assert factor_system(assembler.matrix(indefinite)) is None
    broken = data.copy()
    broken[assembler.diagonal_slots[7]] = np.nan
    assert factor_system(assembler.matrix(broken)) is None
    singular = data.copy()
    singular[:] = 0.0
    assert factor_system(assembler.matrix(singular)) is None


def _dropped_cube(factor_after, tolerance=None, material=STIFF, steps=120):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (4, 4, 4))
    spin = np.cross([0.0, 0.0, 2.0], rest - rest.mean(axis=0))
    body = DeformableBody(rest, tets, material, integrator='implicit',
                          ground=GroundPlane(0.0, 2e4, 20.0), fallback=None,
                          positions=rest + np.array([0.0, 0.0, 0.003]), velocities=spin)
    integrator = body._integrator('implicit')
    integrator.factor_after_iterations = factor_after
    if tolerance is not None:
        integrator.cg_tolerance = tolerance
    for _ in range(steps):
        report = body.step(1e-3)
        assert report.ok and np.all(np.isfinite(body.positions))
    return body, integrator


def test_factored_steps_are_the_jacobi_steps():
    """The preconditioner changes the cost, not the step: both solve to the same residual."""
    jacobi_body, jacobi = _dropped_cube(None, tolerance=1e-10)
    factored_body, factored = _dropped_cube(0, tolerance=1e-10)
    assert jacobi.factorizations == 0 and factored.factorizations >= 1
    assert factored.lu_solves == 0 and jacobi.lu_solves == 0
    assert factored.cg_iterations_total < jacobi.cg_iterations_total / 3
    np.testing.assert_allclose(factored_body.positions, jacobi_body.positions, rtol=0,
                               atol=1e-7)
    np.testing.assert_allclose(factored_body.velocities, jacobi_body.velocities, rtol=0,
                               atol=1e-4)


def test_stiff_body_switches_to_the_factor_and_renews_it():
    body, integrator = _dropped_cube(FACTOR_AFTER_ITERATIONS, steps=300)
    assert integrator.factorizations >= 2  # switched, then renewed as the body moved
    assert integrator.factorizations < integrator.solves / 4  # and kept for many solves
    assert integrator.cg_iterations_total / integrator.solves < 10
    assert body.positions[:, 2].min() < 1e-3  # it landed: the ground springs were in it


def test_soft_body_keeps_block_jacobi():
    material = Material(5e4, 0.3, 1000.0, damping_psi=2.0)
    _, integrator = _dropped_cube(FACTOR_AFTER_ITERATIONS, material=material)
    assert integrator.factorizations == 0
