"""Tests of dftc_ros.core.physics.integrators: kernels against the reference, orders, limits."""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics import fem
from dftc_ros.core.physics import integrators as it
from dftc_ros.core.physics.ground import implicit_ground_correction, vertex_ground_correction
from dftc_ros.core.physics.material import Material
import numpy as np
import pytest
from reference import naive_fem

UNDAMPED = Material(1e5, 0.3, 1000.0)
DAMPED = Material(1e5, 0.3, 1000.0, damping_phi=2.0, damping_psi=4.0)
NO_BOUNDS = it.Bounds(1e9, np.zeros(3), 1e9)


class Setup:
    """A small box mesh with everything the integrators need."""

    def __init__(self, material=UNDAMPED, cells=(2, 2, 2)):
        # the single-diagonal split these energy tolerances were tuned on (the symmetric
        # default split shifts the symplectic energy oscillation past them)
        self.rest, tets = box_tet_mesh((0.1, 0.08, 0.06), cells, split='uniform')
        self.material = material
        self.params = fem.elastic_parameters(material)
        self.geometry = fem.prepare_tets(self.rest, tets)
        self.masses = fem.lumped_masses(self.geometry, material.density, len(self.rest))
        omega_sq, rate = fem.rest_spectrum(self.rest, self.geometry, self.masses, self.params)
        self.omega, self.rate = np.sqrt(omega_sq), rate

    def model(self, constant=None, ground=None, driven=()):
        driven = np.asarray(driven, dtype=np.int32)
        inv = 1.0 / self.masses
        inv[driven] = 0.0
        g, p = self.geometry, self.params
        constant = np.zeros_like(self.rest) if constant is None else constant
        height, stiffness, damping = ground if ground is not None else (0.0, 0.0, 0.0)
        count = len(self.rest)
        return it.ForceModel(g.tets, g.inv_rest_edges, g.rest_volumes, p.lame_lambda,
                             p.lame_mu, p.damping_phi, p.damping_psi, p.inversion_stiffness,
                             p.inversion_threshold, p.damped, inv, constant,
                             ground is not None, np.array([0.0, 0.0, 1.0]), height,
                             np.full(count, float(stiffness)), np.full(count, float(damping)),
                             driven, g.gradient_norms, self.material.density,
                             np.zeros((count, 3)), np.zeros(len(fem.MONITOR_FIELDS)),
                             np.zeros(count), self.masses, np.zeros(3), np.zeros(9),
                             np.zeros(count))

    def smooth_velocity(self, amplitude=0.3):
        v = amplitude * np.sin(20.0 * self.rest[:, [1, 2, 0]])
        return v - (self.masses[:, None] * v).sum(axis=0) / self.masses.sum()

    def energy(self, x, v):
        return fem.kinetic_energy(self.masses, v) + fem.elastic_energy(x, self.geometry,
                                                                       self.params)

    def limit(self, name):
        return it.explicit_step_limit(name, self.omega, self.rate)


def integrator(name, setup):
    return it.make_integrator(name, setup.geometry, setup.masses)


def amplification_radius(step, omega, c, h):
    """Spectral radius of one reference step on x'' = -omega^2 x - c x'."""

    def accel(x, v):
        return -omega ** 2 * x - c * v

    columns = [step(np.array([1.0]), np.array([0.0]), h, accel),
               step(np.array([0.0]), np.array([1.0]), h, accel)]
    matrix = np.array([[columns[0][0][0], columns[1][0][0]],
                       [columns[0][1][0], columns[1][1][0]]])
    return np.max(np.abs(np.linalg.eigvals(matrix)))


@pytest.mark.parametrize('name,step', [('rk4', naive_fem.rk4_step),
                                       ('symplectic', naive_fem.symplectic_euler_step)])
@pytest.mark.parametrize('omega,c', [(100.0, 0.0), (100.0, 30.0), (100.0, 400.0),
                                     (0.0, 50.0)])
def test_explicit_step_limit_is_the_edge_of_stability(name, step, omega, c):
    limit = it.explicit_step_limit(name, omega, c)
    assert amplification_radius(step, omega, c, 0.999 * limit) <= 1.0 + 1e-9
    assert amplification_radius(step, omega, c, 1.01 * limit) > 1.0
    if c == 0.0:
        expected = {'rk4': 2.0 * np.sqrt(2.0), 'symplectic': 2.0}[name] / omega
        assert limit == pytest.approx(expected, rel=1e-9)
    assert it.explicit_step_limit('implicit', omega, c) == np.inf


@pytest.mark.parametrize('name,step', [('rk4', naive_fem.rk4_step),
                                       ('symplectic', naive_fem.symplectic_euler_step)])
def test_explicit_kernels_match_the_reference_step(name, step):
    setup = Setup(DAMPED)
    rng = np.random.default_rng(0)
    x = setup.rest + np.array([0.0, 0.0, 0.004]) + 0.003 * rng.standard_normal(
        setup.rest.shape)
    v = rng.standard_normal(setup.rest.shape) * 0.2
    external = 0.01 * rng.standard_normal(setup.rest.shape)
    gravity = np.array([0.0, 0.0, -9.81])
    constant = external + setup.masses[:, None] * gravity
    ground = (0.005, 3e3, 5.0)
    driven = [3]
    inv = 1.0 / setup.masses
    inv[driven] = 0.0
    p = setup.params

    push = np.zeros(len(x))

    def accel(xx, vv):
        forces = constant + push[:, None] * np.array([0.0, 0.0, 1.0]) + naive_fem.mesh_forces(
            setup.rest, setup.geometry.tets, xx, vv, p.lame_lambda, p.lame_mu, p.damping_phi,
            p.damping_psi, p.inversion_stiffness, p.inversion_threshold)
        return inv[:, None] * forces

    dt = 0.3 * setup.limit(name)

    def ground_correction(xx, vv, start):
        nonlocal push
        height, k, c = ground
        count = len(xx)
        xx, vv, _, push = naive_fem.vertex_ground_correction(
            xx, vv, inv, dt, [0, 0, 1], height, np.full(count, k), np.full(count, c),
            0.5 if name == 'rk4' else 1.0, push)
        return xx, vv

    ref_x, ref_v = x.copy(), v.copy()
    if name == 'symplectic':
        # the kernel is leapfrog: symplectic Euler between a first and a last half kick
        ref_x, ref_v = naive_fem.leapfrog_run(
            ref_x, ref_v, dt, 4, accel, lambda xx, vv: ground_correction(xx, vv, None))
    for _ in range(4 if name == 'rk4' else 0):
        # explicit step without the ground, then the ground implicitly per vertex
        start = ref_x
        ref_x, ref_v = ground_correction(*step(ref_x, ref_v, dt, accel), start)
    ours_x, ours_v = x.copy(), v.copy()
    result = integrator(name, setup).run(ours_x, ours_v, dt, 4,
                                         setup.model(constant, ground, driven), NO_BOUNDS)
    assert result.status == it.STATUS_OK and result.substeps == 4
    assert np.max(np.abs(ours_x - ref_x)) < 1e-13
    assert np.max(np.abs(ours_v - ref_v)) < 1e-10 * np.max(np.abs(ref_v))
    assert np.allclose(ours_x[3], x[3] + 4 * dt * v[3], rtol=0, atol=1e-15)
    assert np.any(ours_x[:, 2] < ground[0])  # the ground took part


def test_ground_correction_is_backward_euler_and_unconditionally_stable():
    # One vertex on a very stiff ground spring: explicit would need dt < 2 sqrt(m / k).
    x = np.array([[0.0, 0.0, -0.01]])
    v = np.array([[0.0, 0.0, -1.0]])
    inv_m = np.array([1.0 / 1e-5])
    k, c = 1e7, 50.0
    for dt in (1e-6, 1e-4, 1e-3, 1e-1):
        ours_x, ours_v = x.copy(), v.copy()
        ref_x, ref_v = naive_fem.implicit_ground_correction(x, v, inv_m, dt, [0, 0, 1], 0.0,
                                                            k, c)
        implicit_ground_correction(ours_x, ours_v, inv_m, dt, np.array([0.0, 0.0, 1.0]), 0.0,
                                   k, c)
        assert np.allclose(ours_v, ref_v, rtol=1e-9, atol=1e-12)
        assert np.allclose(ours_x, ref_x, rtol=1e-9, atol=1e-15)
        assert ours_x[0, 2] <= 1e-15  # never pushed past the plane
        energy = 0.5 * ours_v[0, 2] ** 2 / inv_m[0] + 0.5 * k * max(-ours_x[0, 2], 0) ** 2
        start = 0.5 * v[0, 2] ** 2 / inv_m[0] + 0.5 * k * 0.01 ** 2
        assert energy <= start  # backward Euler: dissipative, never gains energy


def convergence_order(name, counts, reference_count, span_steps):
    setup = Setup()
    x0, v0 = setup.rest.copy(), setup.smooth_velocity()
    total_time = span_steps * 0.2 * setup.limit('rk4')

    def run(count, which):
        x, v = x0.copy(), v0.copy()
        integrator(which, setup).run(x, v, total_time / count, count, setup.model(),
                                     NO_BOUNDS)
        return x

    reference = run(reference_count, 'rk4')
    errors = [np.max(np.abs(run(n, name) - reference)) for n in counts]
    return np.log2(np.array(errors[:-1]) / np.array(errors[1:]))


def test_rk4_converges_with_fourth_order():
    orders = convergence_order('rk4', [200, 400, 800], 3200, 40)
    assert np.all((orders > 3.7) & (orders < 4.4)), orders


def test_symplectic_leapfrog_converges_with_second_order():
    orders = convergence_order('symplectic', [800, 1600, 3200], 6400, 40)
    assert np.all((orders > 1.8) & (orders < 2.4)), orders


def test_symplectic_energy_is_conserved_without_damping():
    # Leapfrog conserves a modified energy; the true energy oscillates around it with an
    # amplitude proportional to (omega dt)^2 (first-order symplectic Euler: omega dt) and
    # does not drift.
    setup = Setup()
    deviations = []
    for fraction in (0.25, 0.125):
        x, v = setup.rest.copy(), setup.smooth_velocity()
        start = setup.energy(x, v)
        dt = fraction * setup.limit('symplectic')
        run = integrator('symplectic', setup)
        energies = []
        for _ in range(100):
            steps = int(round(0.25 / fraction * 20))
            assert run.run(x, v, dt, steps, setup.model(), NO_BOUNDS).status == it.STATUS_OK
            energies.append(setup.energy(x, v))
        deviations.append(np.max(np.abs(np.array(energies) - start)) / start)
        drift = abs(np.mean(energies[-30:]) - np.mean(energies[:30])) / start
        assert drift < 0.005, drift
    assert deviations[0] < 0.05, deviations
    assert 3.0 < deviations[0] / deviations[1] < 5.5, deviations


@pytest.mark.parametrize('name', ['rk4', 'symplectic', 'implicit'])
def test_energy_decays_with_damping(name):
    setup = Setup(DAMPED)
    x, v = setup.rest.copy(), setup.smooth_velocity()
    start = setup.energy(x, v)
    dt = 0.5 * setup.limit('symplectic')
    run = integrator(name, setup)
    energies = [start]
    for _ in range(40):
        assert run.run(x, v, dt, 10, setup.model(), NO_BOUNDS,
                       setup.params).status == it.STATUS_OK
        energies.append(setup.energy(x, v))
    assert energies[-1] < 0.5 * start
    assert np.all(np.diff(energies) <= 1e-3 * start)  # never gains energy, within noise


@pytest.mark.parametrize('material', [UNDAMPED, DAMPED])
def test_implicit_stays_bounded_at_100x_the_explicit_limit(material):
    setup = Setup(material, cells=(3, 2, 2))
    x = setup.rest * np.array([1.3, 0.9, 1.0])  # start stretched
    v = setup.smooth_velocity(1.0)
    start = setup.energy(x, v)
    dt = 100.0 * setup.limit('rk4')
    run = integrator('implicit', setup)
    momentum = (setup.masses[:, None] * v).sum(axis=0)
    for _ in range(30):
        result = run.run(x, v, dt, 1, setup.model(), NO_BOUNDS, setup.params)
        assert result.status == it.STATUS_OK
        assert setup.energy(x, v) <= start * (1 + 1e-6)
    assert np.all(np.isfinite(x)) and fem.volume_ratios(x, setup.geometry).min() > 0.0
    assert np.allclose((setup.masses[:, None] * v).sum(axis=0), momentum, atol=1e-9)


def test_runs_stop_at_the_first_bad_substep():
    setup = Setup()
    x, v = setup.rest.copy(), setup.smooth_velocity()
    dt = 1.5 * setup.limit('symplectic')
    bounds = it.Bounds(50.0, setup.rest.mean(axis=0), 1.0)
    result = integrator('symplectic', setup).run(x, v, dt, 100000, setup.model(), bounds)
    assert result.status in (it.STATUS_TOO_FAST, it.STATUS_ESCAPED, it.STATUS_NOT_FINITE)
    assert result.substeps < 100000
    assert it.check_state(x, v, bounds) == result.status


def test_check_state_codes():
    x = np.zeros((3, 3))
    v = np.zeros((3, 3))
    bounds = it.Bounds(1.0, np.zeros(3), 1.0)
    assert it.check_state(x, v, bounds) == it.STATUS_OK
    v[1, 0] = 2.0
    assert it.check_state(x, v, bounds) == it.STATUS_TOO_FAST
    v[1, 0] = 0.0
    x[2, 2] = 3.0
    assert it.check_state(x, v, bounds) == it.STATUS_ESCAPED
    x[0, 1] = np.nan
    assert it.check_state(x, v, bounds) == it.STATUS_NOT_FINITE


@pytest.mark.parametrize('theta', [0.5, 1.0])
def test_vertex_ground_correction_matches_the_reference_and_lands_inelastically(theta):
    rng = np.random.default_rng(3)
    count = 40
    x = np.zeros((count, 3))
    x[:, 2] = -np.abs(rng.normal(0.0, 1e-3, count))
    x[::7, 2] = 1e-3  # above the plane: untouched unless pushed
    v = rng.normal(0.0, 0.5, (count, 3))
    v[:5, 2] = -30.0  # fast impacts: the spring would let go during the step
    inv_m = 1.0 / rng.uniform(1e-4, 1e-2, count)
    inv_m[3] = 0.0  # driven
    k = rng.uniform(1e2, 1e7, count)
    c = rng.uniform(0.0, 20.0, count)
    normal = np.array([0.0, 0.0, 1.0])
    landed = 0
    for dt in (1e-5, 1e-3):
        ours_x, ours_v, impulses = x.copy(), v.copy(), np.zeros(count)
        push = rng.uniform(0.0, 0.05, count) * (rng.uniform(size=count) < 0.5)
        ours_push = push.copy()
        ref_x, ref_v, ref_impulses, ref_push = naive_fem.vertex_ground_correction(
            x, v, inv_m, dt, normal, 0.0, k, c, theta, push)
        vertex_ground_correction(ours_x, ours_v, inv_m, dt, normal, 0.0, k, c, theta,
                                 impulses, ours_push)
        assert np.allclose(ours_push, ref_push, rtol=1e-9, atol=1e-12)
        assert np.allclose(ours_x, ref_x, rtol=1e-9, atol=1e-13)
        assert np.allclose(ours_v, ref_v, rtol=1e-9, atol=1e-9)
        assert np.allclose(impulses, ref_impulses, rtol=1e-9, atol=1e-12)
        assert np.all(impulses >= 0.0)  # never a pull
        # the free state (the step without its push) against the corrected one
        reach = theta * dt * dt * inv_m
        free_z = x[:, 2] - reach * push
        free_vz = v[:, 2] - dt * inv_m * push
        touching = (free_z < 0.0) & (inv_m > 0)
        assert np.all(ours_x[touching, 2] <= 1e-15)  # never pushed past the plane
        on_plane = touching & (np.abs(ours_x[:, 2]) < 1e-15)
        landed += int(on_plane.sum())
        # a landing keeps position and velocity consistent and slows the vertex down
        assert np.all(np.abs(ours_v[on_plane, 2]) <= np.abs(free_vz[on_plane]) + 1e-12)
        assert np.allclose(ours_v[:, 2] - free_vz, (ours_x[:, 2] - free_z) / (theta * dt),
                           rtol=1e-9, atol=1e-9)
    assert landed > 0


@pytest.mark.parametrize('theta', [0.5, 1.0])
@pytest.mark.parametrize('mass', [1e-6, 1e-3, 1.0])
def test_a_vertex_bouncing_on_the_ground_never_gains_energy(theta, mass):
    # Undamped ground spring, k dt^2 / m from 2e-2 to 2e4: a vertex dropped from 1 mm at
    # 0.1 m/s under gravity, stepped as the integrators do (the push as a constant force:
    # leapfrog's kick-drift for theta 1, the exact constant-force step of RK4 for 1/2), never
    # has more energy (kinetic, gravity, ground spring) than it started with (the normal
    # speed rewritten to its substep mean after RK4 gained energy here).
    k, g, dt = 2e4, 9.81, 1e-3
    x = np.array([[0.0, 0.0, 1e-3]])
    v = np.array([[0.0, 0.0, -0.1]])
    push = np.zeros(1)
    inv = np.array([1.0 / mass])
    start = 0.5 * mass * 0.01 + mass * g * 1e-3
    highest = -np.inf
    for _ in range(3000):
        accel = -g + push[0] / mass
        if theta == 1.0:
            v[0, 2] += accel * dt
            x[0, 2] += v[0, 2] * dt
        else:
            x[0, 2] += v[0, 2] * dt + 0.5 * accel * dt * dt
            v[0, 2] += accel * dt
        vertex_ground_correction(x, v, inv, dt, np.array([0.0, 0.0, 1.0]), 0.0,
                                 np.array([k]), np.zeros(1), theta, np.zeros(1), push)
        energy = 0.5 * mass * v[0, 2] ** 2 + mass * g * x[0, 2] \
            + 0.5 * k * min(x[0, 2], 0.0) ** 2
        highest = max(highest, energy)
    assert highest <= start * (1.0 + 1e-9), (highest, start)


def test_rk4_resting_vertex_is_in_equilibrium_at_the_penalty_solution():
    # One free vertex on a spring ground under gravity: RK4 + the theta = 1/2 correction keep
    # it at depth m g / k with zero velocity (the static solution), not drifting or sinking,
    # and the push it carries to the next step is its weight.
    mass, k, c, g, dt = 1e-3, 2e4, 20.0, 9.81, 1e-3
    depth = mass * g / k
    x = np.array([[0.0, 0.0, -depth]])
    v = np.zeros((1, 3))
    push = np.zeros(1)
    for _ in range(100):
        # the explicit step: gravity and the ground push of the last step
        accel = -g + push[0] / mass
        x[0, 2] += v[0, 2] * dt + 0.5 * accel * dt * dt
        v[0, 2] += accel * dt
        vertex_ground_correction(x, v, np.array([1.0 / mass]), dt, np.array([0.0, 0.0, 1.0]),
                                 0.0, np.array([k]), np.array([c]), 0.5, np.zeros(1), push)
    assert x[0, 2] == pytest.approx(-depth, rel=1e-9)
    assert abs(v[0, 2]) < 1e-12
    assert push[0] == pytest.approx(mass * g, rel=1e-9)
