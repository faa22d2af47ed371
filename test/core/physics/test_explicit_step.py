"""Tests of the one-call explicit step (explicit_step, batch_step) against references.

The kernel path of DeformableBody.step is checked against the plain reference of
test/reference/naive_step.py, against the general Python path of the same body (same rules
written in Python: identical states and reports) and, for the concurrent step of several
bodies, against stepping them one by one.
"""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics import batch_step
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.integrators import explicit_step_limit
from dftc_ros.core.physics.material import Material
from dftc_ros.core.physics.step_limit import cached_step_limit
import numpy as np
import pytest
from reference import naive_step

SOFT = Material(1e5, 0.3, 1000.0, damping_phi=1.0, damping_psi=2.0)


def box(cells=(2, 2, 2)):
    return box_tet_mesh((0.1, 0.08, 0.06), cells, split='uniform')


def disturbed(rest, seed=0):
    rng = np.random.default_rng(seed)
    return rest + 2e-3 * rng.standard_normal(rest.shape), 0.05 * rng.standard_normal(
        rest.shape)


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_kernel_step_matches_the_reference_step(integrator):
    rest, tets = box()
    x, v = disturbed(rest)
    body = DeformableBody(rest, tets, SOFT, integrator=integrator, positions=x, velocities=v)
    external = np.zeros_like(rest)
    external[3] = (0.5, -0.2, 1.0)
    health = body.health()
    start_terms = body.energy()
    start = start_terms.total
    dt = 3e-3
    from dftc_ros.core.physics import deformable

    factor = (deformable.SYMPLECTIC_ACCURACY / max(body.safety, deformable.SYMPLECTIC_ACCURACY)
              if integrator == 'symplectic' else 1.0)
    stable, substeps = naive_step.planned_substeps(
        integrator, dt, health, body.rest_omega_squared, body.rest_damping_rate, body.safety,
        factor)
    report = body.step(dt, external)
    assert report.ok and report.outcome == 'ok' and report.attempts == 1
    # the kernel plans from a table within 0.3 % of the exact limit, never above it
    assert stable * 0.997 <= report.stable_dt <= stable * (1 + 1e-12)
    assert report.substeps in (substeps, substeps + 1)
    p = body.params
    constant = body.masses[:, None] * body.gravity + external
    xr, vr = naive_step.step(integrator, rest, tets, body.masses, p.lame_lambda, p.lame_mu,
                             p.damping_phi, p.damping_psi, x, v, dt, report.substeps, constant,
                             p.inversion_stiffness, p.inversion_threshold)
    np.testing.assert_allclose(body.positions, xr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(body.velocities, vr, rtol=0, atol=1e-9)
    end = naive_step.mechanical_energy(rest, tets, body.masses, p.lame_lambda, p.lame_mu,
                                       body.gravity, xr, vr, p.inversion_stiffness,
                                       p.inversion_threshold)
    assert report.energy.total == pytest.approx(end, rel=1e-9, abs=1e-12)
    work = float(np.sum(external * (xr - x)))
    scale = max(start_terms.kinetic + start_terms.elastic + start_terms.ground
                + body.total_mass * 9.81 * body.rest_radius, body._energy_floor)
    assert report.energy_growth == pytest.approx(
        naive_step.energy_growth(start, end, work, scale), rel=1e-6, abs=1e-12)


def twin_bodies(integrator, ground, seed):
    rest, tets = box((3, 2, 2))
    x, v = disturbed(rest, seed)
    lift = np.array([0.0, 0.0, 0.01]) if ground else np.zeros(3)
    make = lambda: DeformableBody(rest, tets, SOFT, integrator=integrator,  # noqa: E731
                                  ground=GroundPlane(0.0, 2e4, 20.0) if ground else None,
                                  positions=x + lift, velocities=v)
    return make(), make()


def force_general_path(body, monkeypatch):
    """Keep ``body`` off the kernel: its buffers never bind, so step() runs in Python."""
    monkeypatch.setattr(body._buffers, 'bind', lambda *a, **k: None)


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
@pytest.mark.parametrize('ground', [False, True])
def test_kernel_path_equals_the_general_python_path(integrator, ground, monkeypatch):
    kernel, general = twin_bodies(integrator, ground, seed=1)
    force_general_path(general, monkeypatch)
    rng = np.random.default_rng(2)
    pushed = 0.0
    for step in range(40):
        external = None if step % 3 == 0 else rng.standard_normal((kernel.vertex_count, 3))
        if step == 20:
            for body in (kernel, general):
                body.set_prescribed([0, 1], body.positions[[0, 1]], np.full((2, 3), 0.05))
        a = kernel.step(2e-3, external)
        b = general.step(2e-3, external)
        assert kernel._buffers.arguments is not None and general._buffers.arguments is None
        np.testing.assert_array_equal(kernel.positions, general.positions)
        np.testing.assert_array_equal(kernel.velocities, general.velocities)
        assert (a.ok, a.outcome, a.substeps, a.attempts, a.events) == \
            (b.ok, b.outcome, b.substeps, b.attempts, b.events)
        assert a.stable_dt == b.stable_dt
        assert a.energy == b.energy
        assert a.energy_growth == pytest.approx(b.energy_growth, rel=1e-12, abs=1e-15)
        assert a.ground_force == pytest.approx(b.ground_force, rel=1e-12, abs=1e-12)
        pushed = max(pushed, a.ground_force)
    assert (pushed > 0.0) == ground  # the ground case reaches the ground


@pytest.mark.parametrize('fallback', ['implicit', None])
def test_kernel_and_python_paths_recover_and_refuse_alike(fallback, monkeypatch):
    from dftc_ros.core.physics.explicit_step import SET_PLAN_FACTOR

    rest, tets = box()
    start = rest * np.array([1.3, 1.0, 1.0])
    make = lambda: DeformableBody(rest, tets, Material(1e5, 0.3, 1000.0),  # noqa: E731
                                  gravity=(0, 0, 0), positions=start, fallback=fallback)
    kernel, general = make(), make()
    force_general_path(general, monkeypatch)
    honest = kernel.stable_time_step()
    for body, factor in ((kernel, 60.0), (general, 60.0)):  # a wrong stable-step prediction
        original = body._limit
        monkeypatch.setattr(body, '_limit',
                            lambda *a, _o=original, _f=factor, **k: _f * _o(*a, **k))
    kernel._force_model()
    kernel._buffers.settings[SET_PLAN_FACTOR] *= 60.0
    a = kernel.step(50 * honest if fallback else 150 * honest)
    b = general.step(50 * honest if fallback else 150 * honest)
    assert a.attempts >= 2 and 'state restored' in ' '.join(a.events)
    assert (a.ok, a.outcome, a.integrator, a.substeps, a.attempts, a.events) == \
        (b.ok, b.outcome, b.integrator, b.substeps, b.attempts, b.events)
    np.testing.assert_array_equal(kernel.positions, general.positions)


def test_kernel_rejects_non_finite_forces_and_leaves_the_state():
    rest, tets = box()
    body = DeformableBody(rest, tets, SOFT)
    body.step(1e-3)
    before = body.positions.copy()
    forces = np.zeros_like(rest)
    forces[5, 1] = np.nan
    with pytest.raises(DftcError, match='external_forces: row 5 is not finite'):
        body.step(1e-3, forces)
    np.testing.assert_array_equal(body.positions, before)
    assert body.step(1e-3).ok


def test_tabulated_rk4_limit_is_within_the_table_spacing_and_never_above():
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(400):
        omega = 10.0 ** rng.uniform(0.0, 5.0)
        rate = omega * 10.0 ** rng.uniform(-4.0, 3.0)
        ratios.append(cached_step_limit('rk4', omega, rate)
                      / explicit_step_limit('rk4', omega, rate))
    assert max(ratios) <= 1.0 + 1e-12
    assert min(ratios) >= 0.997
    assert cached_step_limit('rk4', 0.0, 5.0) == pytest.approx(
        explicit_step_limit('rk4', 0.0, 5.0), rel=1e-12)
    assert cached_step_limit('symplectic', 7.0, 3.0) == pytest.approx(
        explicit_step_limit('symplectic', 7.0, 3.0), rel=1e-12)
    assert cached_step_limit('rk4', 0.0, 0.0) == np.inf


@pytest.fixture
def two_threads(monkeypatch):
    """Switch the concurrent step on (DFTC_FEM_THREADS=2)."""
    monkeypatch.setattr(batch_step, 'FEM_THREADS', 2)


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_concurrent_step_of_several_bodies_equals_stepping_them_one_by_one(
        integrator, two_threads):
    first = twin_bodies(integrator, True, seed=4)
    second = twin_bodies(integrator, True, seed=5)
    together = [first[0], 'not a body', second[0]]
    alone = [first[1], second[1]]
    rng = np.random.default_rng(6)
    for step in range(15):
        forces = [rng.standard_normal((first[0].vertex_count, 3)), None,
                  None if step % 2 else rng.standard_normal((second[0].vertex_count, 3))]
        reports = batch_step.step_bodies(together, forces, 2e-3, min_tets=0)
        assert sorted(reports) == [0, 2]
        for index, body in zip((0, 2), alone):
            expected = body.step(2e-3, forces[index])
            got = reports[index]
            np.testing.assert_array_equal(together[index].positions, body.positions)
            assert (got.outcome, got.substeps, got.energy, got.events) == \
                (expected.outcome, expected.substeps, expected.energy, expected.events)
            assert 0.0 <= got.monitoring_fraction <= 1.0


class _IdlePool:
    """A pool whose worker never starts during the step (other processes hold the cores)."""

    def __init__(self):
        self.tasks = []

    def submit(self, function, *args):
        self.tasks.append((function, args))


def test_the_calling_thread_steps_the_bodies_a_late_worker_did_not_claim(monkeypatch):
    monkeypatch.setattr(batch_step, 'FEM_THREADS', 2)
    pool = _IdlePool()
    monkeypatch.setattr(batch_step, '_pool', lambda: pool)
    bodies = [twin_bodies('rk4', True, seed=seed) for seed in (9, 10, 11)]
    together = [pair[0] for pair in bodies]
    reports = batch_step.step_bodies(together, None, 2e-3, min_tets=0)  # returns: no deadlock
    assert sorted(reports) == [0, 1, 2] and len(pool.tasks) == 1
    for body, (_, alone) in zip(together, bodies):
        assert reports[together.index(body)].outcome == alone.step(2e-3).outcome
        np.testing.assert_array_equal(body.positions, alone.positions)
    before = [body.positions.copy() for body in together]
    function, args = pool.tasks[0]
    function(*args)  # the worker starts after the step: every body is claimed already
    for body, positions in zip(together, before):
        np.testing.assert_array_equal(body.positions, positions)


def test_concurrent_step_is_off_with_one_fem_thread(monkeypatch):
    a, b = twin_bodies('rk4', False, seed=8)
    monkeypatch.setattr(batch_step, 'FEM_THREADS', 1)  # DFTC_FEM_THREADS=1
    assert batch_step.step_bodies([a, b], None, 1e-3, min_tets=0) == {}


def test_concurrent_step_stays_out_of_small_or_single_scenes(two_threads):
    a, b = twin_bodies('rk4', False, seed=7)
    implicit = DeformableBody(*box(), SOFT, integrator='implicit')
    assert batch_step.step_bodies([a, b], None, 1e-3) == {}  # 2 x 48 tets < the threshold
    assert batch_step.step_bodies([a, implicit], None, 1e-3, min_tets=0) == {}
    assert batch_step.step_bodies([a, b], None, 1e-3, min_tets=0).keys() == {0, 1}


def test_fem_threads_setting_is_read_or_refused_naming_the_variable():
    assert batch_step._fem_threads('1') == 1
    assert batch_step._fem_threads('3') == 3
    assert batch_step._fem_threads('') >= 1  # unset: the number of cores
    with pytest.raises(DftcError, match="DFTC_FEM_THREADS='two'"):
        batch_step._fem_threads('two')


def test_bound_call_and_dispatched_call_step_alike():
    # forces of the bound call's type take its compiled entry point; read-only or
    # Fortran-ordered ones are converted and dispatched: same states and reports
    bound, dispatched = twin_bodies('rk4', True, seed=12)
    rng = np.random.default_rng(13)
    for step in range(6):
        forces = rng.standard_normal((bound.vertex_count, 3))
        other = np.asfortranarray(forces) if step % 2 else forces.copy()
        other.flags.writeable = False
        a = bound.step(2e-3, forces)
        b = dispatched.step(2e-3, other)
        np.testing.assert_array_equal(bound.positions, dispatched.positions)
        assert a == b._replace(monitoring_fraction=a.monitoring_fraction)
    assert bound._call is not None


def test_a_deep_copy_binds_and_steps_its_own_arrays():
    import copy

    body, twin = twin_bodies('symplectic', False, seed=14)
    body.step(2e-3)
    twin.step(2e-3)
    clone = copy.deepcopy(body)
    before = body.positions.copy()
    clone.step(2e-3)
    np.testing.assert_array_equal(body.positions, before)  # the original did not move
    twin.step(2e-3)
    np.testing.assert_array_equal(clone.positions, twin.positions)
    assert clone._state is not None and clone._state is not body._state


def test_monitoring_time_is_the_kernels_own_account_of_its_monitoring():
    from dftc_ros.core.physics import explicit_step as kernel

    rest, tets = box()
    x, v = disturbed(rest, seed=3)
    body = DeformableBody(rest, tets, SOFT, integrator='rk4', positions=x, velocities=v,
                          ground=GroundPlane(-0.01, 2e4, 20.0))
    body.step(1e-3)
    body.step_seconds = body.monitoring_seconds = 0.0
    measured = 0.0
    for _ in range(20):
        report = body.step(1e-3)
        out = body._buffers.out
        monitor = out[kernel.OUT_MONITOR_SECONDS]
        assert monitor > 0.0 and out[kernel.OUT_INTEGRATION_SECONDS] > 0.0
        # the three parts of the kernel's time do not exceed it, and it is all of them
        assert out[kernel.OUT_INPUT_SECONDS] >= 0.0
        assert out[kernel.OUT_INTEGRATION_SECONDS] + out[kernel.OUT_INPUT_SECONDS] + monitor \
            == pytest.approx(out[kernel.OUT_KERNEL_SECONDS], rel=1e-9)
        assert 0.0 < report.monitoring_fraction < 1.0
        measured += monitor
    # the body accounts what the kernel measured, not its wall time minus the integration
    # (which would add the Python around the call)
    assert body.monitoring_seconds == pytest.approx(measured, rel=1e-12)
    assert body.monitoring_seconds < body.step_seconds


def test_one_pass_input_check_names_the_first_bad_row_and_takes_finite_huge_forces():
    rest, tets = box()
    body = DeformableBody(rest, tets, SOFT, integrator='rk4')
    forces = np.zeros_like(rest)
    forces[2, 1] = np.inf
    forces[7, 0] = np.nan
    before = body.positions.copy()
    with pytest.raises(DftcError, match='external_forces: row 2 is not finite'):
        body.step(1e-3, forces)
    np.testing.assert_array_equal(body.positions, before)
    # finite but with an overflowing square: not refused as input (the blow-up bounds
    # and the energy balance handle it: refused or recovered, never a non-finite state)
    forces[:] = 0.0
    forces[4, 2] = 1e200
    report = body.step(1e-3, forces)
    assert np.all(np.isfinite(body.positions))
    assert not report.ok or np.all(np.isfinite(body.velocities))
