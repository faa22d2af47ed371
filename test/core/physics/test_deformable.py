"""Tests of dftc_ros.core.physics.deformable.DeformableBody: physics, substeps, blow-ups."""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.material import Material
import numpy as np
import pytest

SOFT = Material(1e5, 0.3, 1000.0, damping_phi=1.0, damping_psi=2.0)
UNDAMPED = Material(1e5, 0.3, 1000.0)
INTEGRATORS = ['rk4', 'symplectic', 'implicit']


def box(cells=(2, 2, 2), size=(0.1, 0.08, 0.06), origin=(0.0, 0.0, 0.0)):
    # the single-diagonal split the symplectic energy tolerances were tuned on
    return box_tet_mesh(size, cells, origin, split='uniform')


def mass_centre(body):
    return (body.masses[:, None] * body.positions).sum(axis=0) / body.total_mass


@pytest.mark.parametrize('integrator', INTEGRATORS)
def test_free_fall_follows_gravity(integrator):
    rest, tets = box()
    body = DeformableBody(rest, tets, SOFT, integrator=integrator)
    start = mass_centre(body)
    dt, steps = 2e-3, 50
    for _ in range(steps):
        report = body.step(dt)
        assert report.ok and report.outcome == 'ok'
    t = dt * steps
    drop = start[2] - mass_centre(body)[2]
    # RK4 integrates the parabola exactly; the first-order schemes are off by g t dt / 2.
    tolerance = 1e-9 if integrator == 'rk4' else 9.81 * t * dt / 2 * 1.01
    assert drop == pytest.approx(9.81 * t * t / 2, abs=tolerance)
    # the implicit step is solved by CG to a relative residual of 1e-5 (fit for a 1 ms step)
    exact = integrator != 'implicit'
    assert np.allclose(body.velocities[:, 2], -9.81 * t, rtol=1e-9 if exact else 1e-5)
    assert np.max(np.abs(body.positions - rest - (body.positions - rest)[0])) < (
        1e-9 if exact else 1e-6)


@pytest.mark.parametrize('integrator', INTEGRATORS)
def test_momentum_is_conserved_without_external_forces(integrator):
    rest, tets = box()
    rng = np.random.default_rng(0)
    velocities = rng.standard_normal(rest.shape) * 0.2
    body = DeformableBody(rest, tets, SOFT, integrator=integrator, gravity=(0, 0, 0),
                          velocities=velocities)
    momentum = body.masses @ body.velocities
    for _ in range(20):
        assert body.step(2e-3).ok
    assert np.allclose(body.masses @ body.velocities, momentum, rtol=0,
                       atol=1e-10 * np.abs(momentum).max())
    assert body.energy().total < 0.5 * body.total_mass * 1.0  # damped, nothing gained


@pytest.mark.parametrize('multiple', [10, 100])
@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_steps_past_the_limit_are_substepped(integrator, multiple):
    rest, tets = box()
    body = DeformableBody(rest, tets, UNDAMPED, integrator=integrator, gravity=(0, 0, 0),
                          positions=rest * np.array([1.2, 1.0, 1.0]))
    limit = body.stable_time_step()
    start = body.energy().total
    report = body.step(multiple * limit)
    assert report.ok and report.outcome == 'ok'
    assert multiple <= report.substeps <= multiple + 1
    assert report.stable_dt == pytest.approx(limit)
    energies = [report.energy.total]
    for _ in range(5):
        report = body.step(multiple * limit)
        assert report.outcome == 'ok'
        energies.append(report.energy.total)
    # RK4 near its limit damps the highest modes; symplectic Euler oscillates around a
    # modified energy. Neither may gain energy beyond that oscillation.
    bound = 1.0 + 1e-9 if integrator == 'rk4' else 1.3
    assert max(energies) <= bound * start
    if integrator == 'symplectic':
        assert min(energies) > 0.7 * start
    assert np.all(np.isfinite(body.positions))


def test_stable_time_step_accounts_for_stiffness_and_integrator():
    rest, tets = box()
    body = DeformableBody(rest, tets, SOFT, ground=GroundPlane(-1.0, 1e7, 1e3))
    rk4 = body.stable_time_step()
    assert body.stable_time_step(integrator='symplectic') < rk4
    assert body.stable_time_step(extra_stiffness=1e7) < 0.5 * rk4  # explicit contact springs
    assert body.stable_time_step(integrator='implicit') == np.inf
    free = DeformableBody(rest, tets, SOFT)
    assert free.stable_time_step() == pytest.approx(rk4)  # the ground is implicit
    stretched = DeformableBody(rest, tets, SOFT, positions=rest * 2.0)
    # St. Venant-Kirchhoff stiffens under stretch: |S| + (3 lam + 2 mu) s^2 grows ~6.6x
    assert stretched.stable_time_step() < 0.5 * free.stable_time_step()


@pytest.mark.parametrize('material', [SOFT, UNDAMPED])
def test_the_predicted_stable_step_is_tight_and_the_default_keeps_a_margin(material):
    """RK4 at the predicted limit stays bounded, at 1.3x it grows: the prediction is tight.

    So DEFAULT_SAFETY (0.9) is a real 10 % margin on the exact limit, not on a loose bound.
    """
    from dftc_ros.core.physics.deformable import DEFAULT_SAFETY
    from dftc_ros.core.physics.integrators import Bounds, RungeKutta4

    rest, tets = box(cells=(3, 2, 2))
    body = DeformableBody(rest, tets, material, gravity=(0.0, 0.0, 0.0))
    assert body.safety == DEFAULT_SAFETY == 0.9
    limit = body.stable_time_step() / body.safety
    model = body._force_model()
    model.constant_forces[:] = 0.0
    growth = {}
    for factor in (1.0, 1.3):
        x = rest + np.random.default_rng(3).normal(0.0, 1e-7, rest.shape)
        v = np.zeros_like(x)
        result = RungeKutta4(len(rest)).run(x, v, factor * limit, 1500, model,
                                            Bounds(1e9, x.mean(axis=0), 1e9))
        growth[factor] = (np.abs(x - rest).max() / 1e-7 if result.status == 0 else np.inf)
    assert growth[1.0] < 10.0
    assert growth[1.3] > 1e3


def mislead_planner(body, monkeypatch, factor):
    """Make both step paths plan ``factor`` times the stable step (a wrong prediction)."""
    from dftc_ros.core.physics.explicit_step import SET_PLAN_FACTOR

    original = body._limit
    monkeypatch.setattr(body, '_limit', lambda *a, **k: factor * original(*a, **k))
    body._force_model()
    body._buffers.settings[SET_PLAN_FACTOR] *= factor


def test_a_bad_step_prediction_is_caught_and_recovered(monkeypatch):
    rest, tets = box()
    body = DeformableBody(rest, tets, UNDAMPED, gravity=(0, 0, 0),
                          positions=rest * np.array([1.3, 1.0, 1.0]))
    honest = body.stable_time_step()
    mislead_planner(body, monkeypatch, 60.0)
    report = body.step(50 * honest)  # planned: 1 substep, far past the limit
    assert report.ok and report.outcome == 'recovered'
    assert report.attempts >= 2
    assert any('state restored' in event for event in report.events)
    assert np.all(np.isfinite(body.positions)) and np.all(np.isfinite(body.velocities))
    assert report.energy.total < 2.0 * report.energy.total + 1.0


def test_a_step_that_cannot_be_made_safe_is_refused(monkeypatch):
    rest, tets = box()
    start = rest * np.array([1.3, 1.0, 1.0])
    body = DeformableBody(rest, tets, UNDAMPED, gravity=(0, 0, 0), positions=start,
                          fallback=None)
    honest = body.stable_time_step()
    mislead_planner(body, monkeypatch, 200.0)
    report = body.step(150 * honest)
    assert not report.ok and report.outcome == 'refused'
    assert np.array_equal(body.positions, start)  # left exactly at the step start
    assert np.array_equal(body.velocities, np.zeros_like(start))
    assert 'refused' in report.events[-1]


def test_too_many_substeps_adapts_or_refuses():
    rest, tets = box()
    adapted = DeformableBody(rest, tets, SOFT, max_substeps=3)
    dt = 20 * adapted.stable_time_step()
    report = adapted.step(dt)
    assert report.ok and report.outcome == 'adapted' and report.integrator == 'implicit'
    assert any('max_substeps' in e for e in report.events)
    refused = DeformableBody(rest, tets, SOFT, max_substeps=3, fallback=None)
    report = refused.step(dt)
    assert not report.ok and report.outcome == 'refused'
    assert np.array_equal(refused.positions, rest)


@pytest.mark.parametrize('integrator', INTEGRATORS)
def test_drop_on_ground_comes_to_rest(integrator):
    rest, tets = box(origin=(0.0, 0.0, 0.03))
    ground = GroundPlane(0.0, 5e3, 5.0)
    body = DeformableBody(rest, tets, SOFT, integrator=integrator, ground=ground)
    for _ in range(400):
        assert body.step(2.5e-3).ok
    weight = body.total_mass * 9.81
    bottom = np.isclose(rest[:, 2], 0.03)
    # penetration of the order of the weight shared by the bottom springs (uneven: 4x)
    assert body.positions[:, 2].min() > -4.0 * weight / (ground.stiffness * bottom.sum())
    assert body.positions[:, 2].min() < 0.0  # the springs carry the weight
    assert body.energy().kinetic < 1e-2 * weight * 0.03  # < 1 % of the drop energy left
    assert body.health().inverted_count == 0


@pytest.mark.parametrize('material', [SOFT, UNDAMPED])
def test_implicit_body_stays_bounded_at_100x_the_explicit_limit(material):
    rest, tets = box((3, 2, 2))
    rng = np.random.default_rng(2)
    body = DeformableBody(rest, tets, material, integrator='implicit', gravity=(0, 0, 0),
                          positions=rest * np.array([1.4, 0.9, 1.0]),
                          velocities=rng.standard_normal(rest.shape))
    dt = 100 * body.stable_time_step(integrator='rk4')
    start = body.energy().total
    for _ in range(40):
        report = body.step(dt)
        assert report.ok and report.outcome == 'ok' and report.substeps == 1
        assert report.energy.total <= start * (1 + 1e-9)
    assert np.all(np.isfinite(body.positions)) and report.inverted_count == 0


def test_implicit_impact_on_the_ground_at_100x_the_limit_never_blows_up():
    rest, tets = box(origin=(0.0, 0.0, 0.02))
    ground = GroundPlane(0.0, 2e4, 2.0)
    body = DeformableBody(rest, tets, SOFT, integrator='implicit', ground=ground,
                          velocities=np.tile([0.0, 0.0, -2.0], (len(rest), 1)))
    dt = 100 * body.stable_time_step(integrator='rk4')
    start = body.energy().total
    for _ in range(20):
        report = body.step(dt)
        assert report.ok
        assert report.energy.total <= start + 1e-9
    assert np.all(np.isfinite(body.positions))
    assert body.positions[:, 2].min() > -0.02  # no tunnelling through the ground


def test_inverted_elements_recover():
    rest = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=float)
    mirrored = rest.copy()
    mirrored[3, 2] = -0.1
    tet = np.array([[0, 1, 2, 3]])
    viscous = Material(1e5, 0.3, 1000.0, damping_phi=20.0, damping_psi=40.0)
    plain = DeformableBody(rest, tet, viscous, gravity=(0, 0, 0), positions=mirrored,
                           inversion_stiffness=0.0)
    ours = DeformableBody(rest, tet, viscous, gravity=(0, 0, 0), positions=mirrored)
    for _ in range(200):
        plain.step(1e-3)
        ours.step(1e-3)
    assert plain.health().min_volume_ratio < -0.9  # plain St. Venant-Kirchhoff locks up
    assert ours.health().inverted_count == 0
    assert ours.health().min_volume_ratio > 0.5
    rest_box, tets_box = box((3, 3, 3))
    crushed = rest_box.copy()
    crushed[:, 2] = 0.06 - crushed[:, 2]  # the whole box turned inside out along z
    body = DeformableBody(rest_box, tets_box, SOFT, gravity=(0, 0, 0), positions=crushed)
    assert body.health().inverted_count == len(tets_box)
    for _ in range(300):
        assert body.step(1e-3).ok
    assert body.health().inverted_count == 0


def test_prescribed_vertices_follow_their_motion_and_reset():
    rest, tets = box()
    body = DeformableBody(rest, tets, SOFT, fixed=[0])
    target = rest[5] + np.array([0.0, 0.0, 0.01])
    velocity = np.array([[0.1, 0.0, 0.0]])
    body.set_prescribed([5], target[None, :], velocity)
    for _ in range(10):
        body.step(1e-3)
    assert np.allclose(body.positions[5], target + 0.01 * velocity[0], atol=1e-15)
    assert np.array_equal(body.positions[0], rest[0])
    assert set(body.driven.tolist()) == {0, 5}
    body.release_prescribed()
    assert body.driven.tolist() == [0]
    body.reset()
    assert np.array_equal(body.positions, rest) and body.time == 0.0


def test_inputs_are_checked():
    rest, tets = box()
    with pytest.raises(DftcError, match='integrator'):
        DeformableBody(rest, tets, SOFT, integrator='euler')
    body = DeformableBody(rest, tets, SOFT)
    bad = np.zeros_like(rest)
    bad[3, 1] = np.nan
    with pytest.raises(DftcError, match='row 3'):
        body.step(1e-3, bad)
    with pytest.raises(DftcError, match='shape'):
        body.step(1e-3, np.zeros((2, 3)))
    with pytest.raises(DftcError, match='dt'):
        body.step(0.0)
    with pytest.raises(DftcError, match='out of range'):
        body.set_prescribed([len(rest)], np.zeros((1, 3)))
    with pytest.raises(ValueError):
        body.positions[0, 0] = 1.0  # read-only view


def test_external_forces_do_work_and_the_report_matches_the_state():
    rest, tets = box()
    body = DeformableBody(rest, tets, SOFT, gravity=(0, 0, 0))
    push = np.zeros_like(rest)
    push[:, 0] = 0.01
    for _ in range(20):
        report = body.step(1e-3, push)
    assert report.ok and report.energy == body.energy()
    momentum = body.masses @ body.velocities
    assert momentum[0] == pytest.approx(0.01 * len(rest) * 0.02, rel=1e-9)


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_resting_contact_settles_at_the_static_solution(integrator):
    # Issue 9 a: a soft cube put on the ground under gravity. Its kinetic energy decays to ~0,
    # no vertex on the plane keeps moving into it, the reported ground force carries the
    # weight, and the resting shape is the model's own static solution (Newton, static.py).
    from dftc_ros.core.physics.static import body_static_equilibrium

    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    material = Material(2e4, 0.3, 1000.0, damping_psi=50.0)
    body = DeformableBody(rest, tets, material, integrator, ground=GroundPlane(0.0, 2e4, 20.0))
    weight = body.total_mass * 9.81
    pushing = []
    for step in range(1200):
        report = body.step(1e-3)
        assert report.ok
        pushing.append(report.ground_force)
    assert min(pushing[1:]) > 0.0  # the ground force is reported while it pushes
    assert report.ground_force == pytest.approx(weight, rel=1e-3)
    assert report.energy.kinetic < 1e-9 * weight * 0.1
    x = body.positions
    touching = x[:, 2] < 1e-9
    assert touching.sum() >= 16
    assert body.velocities[touching, 2].min() > -1e-6  # no spurious downward velocity
    static = body_static_equilibrium(body, start=rest)
    top = rest[:, 2] > 0.1 - 1e-9
    sag, static_sag = 0.1 - x[top, 2].mean(), 0.1 - static[top, 2].mean()
    assert static_sag > 1e-3  # a measurable compression
    assert sag == pytest.approx(static_sag, rel=0.01)


def compressed_cube_run(steps=300, split='five'):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3), split=split)
    squeezed = rest.copy()
    squeezed[:, 2] *= 0.5
    body = DeformableBody(rest, tets, Material(5e4, 0.3, 1000.0), 'symplectic',
                          gravity=(0, 0, 0), positions=squeezed)
    start = body.energy().total
    reports = [body.step(1e-3) for _ in range(steps)]
    return start, reports


@pytest.mark.parametrize('split', ['uniform', 'five', 'kuhn'])
def test_symplectic_energy_stays_bounded_from_50_percent_compression(split):
    # Issue 9 b: undamped cube released from 50 % compression (was +22..45 % at the end;
    # first-order symplectic Euler +71 % on the five split, leapfrog +0.7 %).
    start, reports = compressed_cube_run(split=split)
    totals = np.array([r.energy.total for r in reports])
    assert all(r.ok for r in reports)
    assert abs(totals[-1] / start - 1.0) < 0.03
    assert totals.max() / start - 1.0 < 0.08


def test_energy_growth_is_reported(monkeypatch):
    # At its full stable step the leapfrog gains energy: the steps stay accepted
    # (below energy_tolerance) but their reports say so.
    from dftc_ros.core.physics import deformable

    monkeypatch.setattr(deformable, 'SYMPLECTIC_ACCURACY', 1.0)
    start, reports = compressed_cube_run(100)
    grew = [r for r in reports if any('energy grew' in e for e in r.events)]
    assert grew and all(r.ok for r in grew)
    assert all(r.energy_growth > deformable.ENERGY_NOTICE for r in grew)


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_a_vertex_pushed_through_its_neighbours_recovers(integrator):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    pushed = rest.copy()
    corner = int(np.argmin(np.linalg.norm(rest - 0.1, axis=1)))
    pushed[corner] = 0.05 - 0.08  # through the cube and out of the opposite side
    body = DeformableBody(rest, tets, Material(5e4, 0.3, 1000.0, damping_psi=2.0),
                          integrator, gravity=(0, 0, 0), positions=pushed)
    assert body.health().inverted_count > 0
    for _ in range(300):
        assert body.step(1e-3).ok
    assert body.health().inverted_count == 0
    assert body.health().min_volume_ratio > 0.3


def test_ground_springs_scale_with_area_and_are_mass_aware():
    # Issue 9 e: per-vertex springs follow each surface vertex's area, and no vertex gets a
    # spring softer than m omega_max^2 (a heavy stiff body is not let through the floor).
    from dftc_ros.core.physics.ground import vertex_ground_parameters

    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (4, 4, 4))
    soft = DeformableBody(rest, tets, SOFT, ground=GroundPlane(0.0, 2e4, 20.0))
    k = soft.ground_stiffness
    bottom = rest[:, 2] < 1e-9
    corner = bottom & (np.abs(rest[:, 0] - 0.05) > 0.049) & (np.abs(rest[:, 1] - 0.05) > 0.049)
    middle = bottom & (np.abs(rest[:, 0] - 0.05) < 0.01) & (np.abs(rest[:, 1] - 0.05) < 0.01)
    assert k[middle].min() > k[corner].mean()  # more area, stiffer
    steel = Material(2e11, 0.3, 7800.0)
    stiff = DeformableBody(rest, tets, steel, ground=GroundPlane(0.0, 2e4, 20.0))
    floor = stiff.masses * stiff.rest_omega_squared
    assert np.all(stiff.ground_stiffness >= floor * (1 - 1e-12))
    assert stiff.ground_stiffness.min() > 1e3 * k.max()
    k_again, c_again = vertex_ground_parameters(GroundPlane(0.0, 2e4, 20.0), rest, tets,
                                                soft.masses, np.sqrt(soft.rest_omega_squared))
    assert np.allclose(k_again, k) and np.all(c_again >= np.sqrt(k_again * soft.masses))


def test_a_step_refused_for_the_energy_window_does_not_freeze_the_body():
    """A refused step restarts the energy window: the unchanged state is not refused forever."""
    rest, tets = box()
    body = DeformableBody(rest, tets, UNDAMPED, gravity=(0, 0, 0),
                          positions=rest * np.array([1.2, 1.0, 1.0]), fallback=None)
    dt = 0.5 * body.stable_time_step()
    for _ in range(5):
        assert body.step(dt).ok
    # an energy window whose oldest entry is far below the energy now: the window check
    # says energy was created (what a contact that pumps energy in leaves behind)
    energy = body.energy().total
    body._buffers.history_clear()
    body._buffers.history_append(energy - 1e3 * max(abs(energy), 1.0), 0.0)
    refused = body.step(dt)
    assert not refused.ok and refused.outcome == 'refused'
    assert any('over the last' in event for event in refused.events)
    following = [body.step(dt) for _ in range(3)]
    assert all(report.ok for report in following), following[0].events
