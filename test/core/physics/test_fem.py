"""Tests of dftc_ros.core.physics.fem against the O'Brien & Hodgins reference and physics."""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.errors import MeshError
from dftc_ros.core.physics import fem
from dftc_ros.core.physics.material import Material
import numpy as np
import pytest
from reference import naive_fem
from scipy.linalg import eigh
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

MATERIAL = Material(youngs_modulus=2e5, poisson_ratio=0.3, density=1100.0, damping_phi=3.0,
                    damping_psi=5.0)


def mesh(cells=(2, 2, 2), size=(0.1, 0.08, 0.06)):
    return box_tet_mesh(size, cells)


def params_of(material=MATERIAL, **kw):
    return fem.elastic_parameters(material, **kw)


def reference_forces(rest, tets, x, v, p):
    return naive_fem.mesh_forces(rest, tets, x, v, p.lame_lambda, p.lame_mu, p.damping_phi,
                                 p.damping_psi, p.inversion_stiffness, p.inversion_threshold)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_forces_match_the_printed_formula(seed):
    rest, tets = mesh()
    rng = np.random.default_rng(seed)
    x = rest + 0.015 * rng.standard_normal(rest.shape)
    x[:4] = -0.5 * x[:4]  # drives some tets through inversion: the volume term acts
    v = rng.standard_normal(rest.shape)
    p = params_of()
    geometry = fem.prepare_tets(rest, tets)
    assert fem.volume_ratios(x, geometry).min() < p.inversion_threshold
    ours = fem.tet_forces(x, v, geometry, p)
    ref = reference_forces(rest, tets, x, v, p)
    assert np.max(np.abs(ours - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_per_element_kernel_and_undamped_branch():
    rng = np.random.default_rng(3)
    rest = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=float)
    x = rest + 0.02 * rng.standard_normal((4, 3))
    v = rng.standard_normal((4, 3))
    for material in (MATERIAL, Material(2e5, 0.3, 1100.0)):
        p = params_of(material)
        ref = naive_fem.element_forces(rest, x, v, p.lame_lambda, p.lame_mu, p.damping_phi,
                                       p.damping_psi, p.inversion_stiffness,
                                       p.inversion_threshold)
        ours = fem.element_forces(x, v, rest, p)
        assert np.max(np.abs(ours - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_energy_matches_reference_and_force_is_its_negative_gradient():
    rest, tets = mesh()
    rng = np.random.default_rng(4)
    x = rest + 0.01 * rng.standard_normal(rest.shape)
    x[0] = x[0] + np.array([0.07, 0.07, 0.07])  # inverts the corner tets
    p = params_of()._replace(damping_phi=0.0, damping_psi=0.0)
    geometry = fem.prepare_tets(rest, tets)
    energy = fem.elastic_energy(x, geometry, p)
    ref = naive_fem.mesh_energy(rest, tets, x, p.lame_lambda, p.lame_mu,
                                p.inversion_stiffness, p.inversion_threshold)
    assert energy == pytest.approx(ref, rel=1e-12)
    h = 1e-7
    gradient = np.zeros_like(x)
    for i in range(x.shape[0]):
        for d in range(3):
            plus, minus = x.copy(), x.copy()
            plus[i, d] += h
            minus[i, d] -= h
            gradient[i, d] = (fem.elastic_energy(plus, geometry, p)
                              - fem.elastic_energy(minus, geometry, p)) / (2 * h)
    forces = fem.tet_forces(x, np.zeros_like(x), geometry, p)
    assert np.max(np.abs(forces + gradient)) <= 1e-6 * np.max(np.abs(forces))


def test_zero_force_at_rest_and_under_rigid_motion():
    rest, tets = mesh()
    geometry = fem.prepare_tets(rest, tets)
    p = params_of()
    scale = MATERIAL.youngs_modulus * 0.1 * 0.1  # force of unit strain on a 10 cm face
    at_rest = fem.tet_forces(rest, np.zeros_like(rest), geometry, p)
    assert np.max(np.abs(at_rest)) < 1e-12 * scale  # round-off of F = I only
    rotation = Rotation.from_rotvec([0.4, -1.1, 2.0]).as_matrix()
    x = rest @ rotation.T + np.array([1.0, -2.0, 0.5])
    omega = np.array([3.0, -1.0, 2.0])
    v = np.cross(omega, x - x.mean(axis=0)) + np.array([0.3, 0.2, -0.1])
    forces = fem.tet_forces(x, v, geometry, p)
    assert np.max(np.abs(forces)) < 1e-12 * scale
    assert fem.elastic_energy(x, geometry, p) < 1e-15 * scale * 0.1


def test_internal_forces_conserve_momentum_and_angular_momentum():
    rest, tets = mesh((3, 2, 2))
    rng = np.random.default_rng(5)
    x = rest + 0.02 * rng.standard_normal(rest.shape)
    v = rng.standard_normal(rest.shape)
    geometry = fem.prepare_tets(rest, tets)
    forces = fem.tet_forces(x, v, geometry, params_of())
    magnitude = np.abs(forces).max()
    assert np.max(np.abs(forces.sum(axis=0))) < 1e-12 * magnitude * len(x)
    torque = np.cross(x, forces).sum(axis=0)
    assert np.max(np.abs(torque)) < 1e-12 * magnitude * len(x)


def analytic_uniaxial(material, stretch, p):
    """Return (t, axial P, J) of the uniaxial state F = diag(s, t, t).

    t makes the sides traction-free; P is the axial first Piola-Kirchhoff stress of St.
    Venant-Kirchhoff plus the one-sided volume term.
    """
    lam, mu, kappa, jc = p.lame_lambda, p.lame_mu, p.inversion_stiffness, \
        p.inversion_threshold

    def stresses(t):
        exx, eyy = (stretch ** 2 - 1) / 2, (t ** 2 - 1) / 2
        trace = exx + 2 * eyy
        sxx, syy = lam * trace + 2 * mu * exx, lam * trace + 2 * mu * eyy
        det = stretch * t * t
        push = kappa * (jc - det) if det < jc else 0.0
        # P = F S - kappa (J_c - J) cof F, cof F = diag(t^2, s t, s t).
        return stretch * sxx - push * t * t, t * syy - push * stretch * t

    t = brentq(lambda t: stresses(t)[1], 0.2, 3.0)
    return t, stresses(t)[0], stretch * t * t


@pytest.mark.parametrize('stretch', [1.001, 1.3, 2.0, 0.8, 0.4])
def test_uniaxial_stress_matches_the_analytic_model(stretch):
    length, width, height = 0.12, 0.05, 0.04
    rest, tets = box_tet_mesh((length, width, height), (3, 2, 2))
    p = params_of(Material(1e6, 0.3, 1000.0))
    t, axial, det = analytic_uniaxial(MATERIAL, stretch, p)
    if stretch == 0.4:
        assert det < p.inversion_threshold  # this case exercises the inversion term
    x = rest * np.array([stretch, t, t])
    geometry = fem.prepare_tets(rest, tets)
    forces = fem.tet_forces(x, np.zeros_like(x), geometry, p)
    end = np.isclose(rest[:, 0], length)
    interior = np.all((rest > 1e-9) & (rest < np.array([length, width, height]) - 1e-9),
                      axis=1)
    face_force = forces[end, 0].sum()
    assert face_force == pytest.approx(-axial * width * height, rel=1e-10)
    scale = abs(axial) * width * height
    assert np.max(np.abs(forces[interior])) < 1e-10 * scale
    assert abs(forces[:, 1].sum()) < 1e-10 * scale
    if 1.0 < stretch < 1.01:  # small strain: Young's modulus and Poisson's ratio recovered
        assert axial / (stretch - 1) == pytest.approx(1e6, rel=3e-3)
        assert (1 - t) / (stretch - 1) == pytest.approx(0.3, rel=3e-3)


def test_inversion_term_pushes_a_reflected_tet_back():
    rest = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=float)
    reflected = rest.copy()
    reflected[3, 2] = -0.1  # mirror image: F^T F = I, so St. Venant-Kirchhoff sees no strain
    zero = np.zeros((4, 3))
    plain = fem.element_forces(reflected, zero, rest, params_of(inversion_stiffness=0.0))
    assert np.max(np.abs(plain)) < 1e-9
    forces = fem.element_forces(reflected, zero, rest, params_of())
    assert forces[3, 2] > 0.0  # the mirrored apex is pushed back through its base
    assert np.max(np.abs(forces.sum(axis=0))) < 1e-12 * np.abs(forces).max()


def test_lumped_masses_match_reference_and_total_mass():
    rest, tets = mesh((2, 3, 1))
    geometry = fem.prepare_tets(rest, tets)
    masses = fem.lumped_masses(geometry, 1100.0, len(rest))
    assert np.allclose(masses, naive_fem.lumped_masses(rest, tets, 1100.0), rtol=1e-13)
    assert masses.sum() == pytest.approx(1100.0 * 0.1 * 0.08 * 0.06, rel=1e-12)


def test_tangents_match_finite_differences_and_projection_is_definite():
    rest, tets = mesh()
    rng = np.random.default_rng(6)
    x = rest + 0.012 * rng.standard_normal(rest.shape)
    x[0] = x[0] + 0.06
    v = rng.standard_normal(rest.shape)
    p = params_of()
    geometry = fem.prepare_tets(rest, tets)
    assembler = fem.TangentAssembler(geometry, len(rest))
    stiffness, damping, _ = assembler.assemble(x, v, p, project=False)
    elastic_only = p._replace(damping_phi=0.0, damping_psi=0.0)
    viscous_only = p._replace(lame_lambda=0.0, lame_mu=0.0, inversion_stiffness=0.0)
    fd_k = naive_fem.finite_difference_jacobian(
        lambda y: fem.tet_forces(y, v, geometry, elastic_only), x, 1e-7)
    fd_d = naive_fem.finite_difference_jacobian(
        lambda w: fem.tet_forces(x, w, geometry, viscous_only), v, 1e-4)
    k = assembler.matrix(stiffness).toarray()
    d = assembler.matrix(damping).toarray()
    assert np.max(np.abs(k - fd_k)) < 1e-6 * np.max(np.abs(fd_k))
    assert np.max(np.abs(d - fd_d)) < 1e-8 * np.max(np.abs(fd_d))
    assert np.allclose(k, k.T, atol=1e-9 * np.abs(k).max())
    assert np.linalg.eigvalsh(0.5 * (k + k.T)).max() > 0.0  # unfiltered: indefinite here
    filtered, _, count = assembler.assemble(x, v, p, project=True)
    kp = assembler.matrix(filtered).toarray()
    assert count > 0
    assert np.linalg.eigvalsh(0.5 * (kp + kp.T)).max() <= 1e-9 * np.abs(kp).max()
    assert np.linalg.eigvalsh(-d).min() >= -1e-9 * np.abs(d).max()


@pytest.mark.parametrize('deformation', ['rest', 'stretched', 'crushed'])
def test_health_bounds_the_highest_frequency(deformation):
    rest, tets = mesh()
    geometry = fem.prepare_tets(rest, tets)
    p = params_of()
    rng = np.random.default_rng(7)
    x = {'rest': rest, 'stretched': rest * np.array([1.8, 1.0, 1.2])
         + 0.003 * rng.standard_normal(rest.shape),
         'crushed': rest * np.array([0.3, 1.0, 1.0])}[deformation]
    masses = np.repeat(fem.lumped_masses(geometry, MATERIAL.density, len(rest)), 3)
    assembler = fem.TangentAssembler(geometry, len(rest))
    stiffness, damping, _ = assembler.assemble(x, np.zeros_like(x), p, project=False)
    omega_sq = np.abs(eigh(-assembler.matrix(stiffness).toarray(), np.diag(masses),
                           eigvals_only=True)).max()
    rate = eigh(-assembler.matrix(damping).toarray(), np.diag(masses), eigvals_only=True).max()
    health = fem.element_health(x, geometry, p, MATERIAL.density)
    assert health.omega_squared_bound >= omega_sq
    assert health.damping_rate_bound >= rate
    assert health.omega_squared_bound < 20 * omega_sq  # a bound, but not a useless one
    rest_omega_sq, rest_rate = fem.rest_spectrum(rest, geometry, masses[::3], p)
    # the scaled exact rest spectrum (what the bodies use) also covers these states
    assert rest_omega_sq * health.stiffness_factor >= omega_sq
    assert rest_rate * health.stretch_factor >= rate
    if deformation == 'rest':
        assert health.stiffness_factor == pytest.approx(1.0)
        assert rest_omega_sq == pytest.approx(omega_sq, rel=2e-3)
        assert health.min_volume_ratio == pytest.approx(1.0) and health.inverted_count == 0


def test_rest_spectrum_lanczos_path_matches_dense():
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (6, 6, 6))  # 1029 DOFs: Lanczos path
    geometry = fem.prepare_tets(rest, tets)
    masses = fem.lumped_masses(geometry, 1000.0, len(rest))
    p = params_of()
    omega_sq, rate = fem.rest_spectrum(rest, geometry, masses, p)
    assembler = fem.TangentAssembler(geometry, len(rest))
    stiffness, _, _ = assembler.assemble(rest, np.zeros_like(rest), p, project=False)
    dense = eigh(-assembler.matrix(stiffness).toarray(), np.diag(np.repeat(masses, 3)),
                 eigvals_only=True).max()
    assert dense <= omega_sq <= dense * 1.002


@pytest.mark.parametrize('count', [1, 7, 8, 9, 23, 48])
def test_blocked_kernels_match_the_references_for_any_tet_count(count):
    """Forces and monitoring of the blocked kernels: whole, partial and tail blocks.

    The kernels take the tets TET_BLOCK at a time (the last block padded); every count
    around a block boundary must give the printed formula's forces, and the monitored
    passes the stand-alone energy and health figures (health.tet_state_bounds), with the
    inversion term acting on some tets.
    """
    from dftc_ros.core.physics import elements

    assert elements.TET_BLOCK == 8  # the counts above straddle its multiples
    rest, all_tets = mesh((3, 2, 2))
    tets = all_tets[np.random.default_rng(count).permutation(len(all_tets))[:count]]
    used = np.unique(tets)
    rest = rest[used]
    tets = np.searchsorted(used, tets).astype(np.int32)
    rng = np.random.default_rng(10 + count)
    x = rest + 0.012 * rng.standard_normal(rest.shape)
    x[0] = x[1] + 0.5 * (x[0] - x[1]) - 0.05  # crush/invert the tets around vertex 0
    v = rng.standard_normal(rest.shape)
    p = params_of()
    geometry = fem.prepare_tets(rest, tets)
    ref = reference_forces(rest, tets, x, v, p)
    ours = fem.tet_forces(x, v, geometry, p)
    assert np.max(np.abs(ours - ref)) <= 1e-12 * np.max(np.abs(ref))
    health = fem.element_health(x, geometry, p, MATERIAL.density)
    energy = fem.elastic_energy(x, geometry, p)
    for full in (True, False):
        forces = np.zeros_like(x)
        stats = np.full(len(fem.MONITOR_FIELDS), -7.0)
        fem.accumulate_tet_forces_monitored(
            x, v, geometry.tets, geometry.inv_rest_edges, geometry.rest_volumes,
            geometry.gradient_norms, MATERIAL.density, p.lame_lambda, p.lame_mu,
            p.damping_phi, p.damping_psi, p.inversion_stiffness, p.inversion_threshold,
            p.damped, forces, stats, full)
        assert np.max(np.abs(forces - ref)) <= 1e-12 * np.max(np.abs(ref))
        assert stats[0] == pytest.approx(energy, rel=1e-12)
        assert stats[1] == pytest.approx(health.min_volume_ratio, rel=1e-12)
        assert stats[2] == health.inverted_count
        assert stats[6] == pytest.approx(health.stretch_factor, rel=1e-12)
        if full:
            assert stats[3:6] == pytest.approx([health.omega_squared_bound,
                                                health.damping_rate_bound,
                                                health.stiffness_factor], rel=1e-12)
        else:
            assert np.all(stats[3:6] == -7.0)  # a light pass leaves the bounds alone
    assert health.min_volume_ratio < p.inversion_threshold
    # a sub-range (unaligned start, tail) adds exactly its tets' forces
    first, last = min(3, count - 1), count
    part = np.zeros_like(x)
    elements._forces_damped(first, last, x, v, geometry.tets, geometry.inv_rest_edges,
                            geometry.rest_volumes, p.lame_lambda, p.lame_mu, p.damping_phi,
                            p.damping_psi, p.inversion_stiffness, p.inversion_threshold, part,
                            geometry.gradient_norms, 1.0, np.zeros(len(fem.MONITOR_FIELDS)))
    sub_ref = reference_forces(rest, tets[first:last], x, v, p)
    assert np.max(np.abs(part - sub_ref)) <= 1e-12 * np.max(np.abs(ref))


def test_health_counts_inverted_tets():
    rest, tets = mesh()
    geometry = fem.prepare_tets(rest, tets)
    x = rest.copy()
    x[:, 2] *= -1.0  # mirror the whole mesh: every tet inverted, no strain
    health = fem.element_health(x, geometry, params_of(), MATERIAL.density)
    assert health.inverted_count == len(tets)
    assert health.min_volume_ratio == pytest.approx(-1.0)
    assert np.allclose(fem.volume_ratios(x, geometry), -1.0)


@pytest.mark.parametrize('problem,match', [
    ('index', 'vertex index'), ('repeat', 'repeats a vertex'), ('flat', 'rest volume'),
    ('unused', 'belongs to no tet'), ('nan', 'not finite'), ('shape', 'shape'),
])
def test_bad_meshes_are_refused_with_the_defect(problem, match):
    rest, tets = mesh((1, 1, 1))
    rest, tets = rest.copy(), tets.copy()
    if problem == 'index':
        tets[2, 1] = 99
    elif problem == 'repeat':
        tets[1, 3] = tets[1, 0]
    elif problem == 'flat':
        rest = np.vstack([rest, rest[0] + [1e-3, 0, 0], rest[0] + [2e-3, 0, 0],
                          rest[0] + [3e-3, 0, 0], rest[0] + [0, 1e-3, 0]])
        tets = np.vstack([tets, [8, 9, 10, 11]])
    elif problem == 'unused':
        rest = np.vstack([rest, [5.0, 5.0, 5.0]])
    elif problem == 'nan':
        rest[3, 1] = np.nan
    elif problem == 'shape':
        tets = tets[:, :3]
    with pytest.raises(MeshError, match=match):
        fem.prepare_tets(rest, tets, 'test mesh')


def test_positive_part_of_the_stress_matches_an_eigendecomposition():
    rng = np.random.default_rng(8)
    out = np.empty((3, 3))
    for k in range(300):
        if k % 3 == 0:  # repeated eigenvalues take the other path
            q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
            m = q @ np.diag(rng.choice([-1.0, -1.0, 2.0], 3)) @ q.T
        else:
            a = rng.standard_normal((3, 3))
            m = a + a.T
        fem._clamp_negative_eigenvalues(m, out)
        values, vectors = np.linalg.eigh(m)
        expected = (vectors * np.maximum(values, 0.0)) @ vectors.T
        assert np.max(np.abs(out - expected)) < 1e-12 * max(1.0, np.abs(m).max())
