"""The stable-step bounds are recomputed only every HEALTH_INTERVAL steps or when triggered.

Between two full health passes a step's end monitoring is a light pass (energy, min J,
inverted tets, largest stretch); these tests inject a sudden event (a contact force that
crushes a corner, a jolt that stretches the body) between two full passes and fail if the
step that sees it plans the next step from bounds that are not those of its own end state.
They also check the figures of a light pass against a fresh full evaluation.
"""

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.fem import element_health, volume_ratios
from dftc_ros.core.physics.integrators import (HEALTH_AGE, HEALTH_INTERVAL, HEALTH_MIN_J,
                                               HEALTH_STRETCH, STRETCH_TRIGGER, VOLUME_TRIGGER)
from dftc_ros.core.physics.material import Material
import numpy as np
import pytest
from reference import naive_fem

MATERIAL = Material(5e4, 0.3, 1000.0, damping_psi=2.0)


def quiet_body(integrator):
    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (3, 3, 3))
    rng = np.random.default_rng(3)
    body = DeformableBody(rest, tets, MATERIAL, integrator, gravity=(0, 0, 0),
                          positions=rest + 2e-4 * rng.standard_normal(rest.shape))
    return body, rest


def fresh_health(body):
    return element_health(body.positions, body.geometry, body.params, body.material.density)


def stored_bounds(body):
    return body._stats[3:7].copy()


def advance_to_light_passes(body, dt):
    """Step until the last end pass was a light one (the bounds are then behind)."""
    for _ in range(HEALTH_INTERVAL + 2):
        report = body.step(dt)
        assert report.ok and report.attempts == 1
        if body._stats[HEALTH_AGE] >= 2:
            return
    raise AssertionError('no light pass happened')


def assert_plan_bounds_are_current(body):
    """Check that the next step plans with the bounds of the current state (a full pass)."""
    fresh = fresh_health(body)
    assert body._stats[HEALTH_AGE] == 0.0
    np.testing.assert_allclose(stored_bounds(body), [
        fresh.omega_squared_bound, fresh.damping_rate_bound, fresh.stiffness_factor,
        fresh.stretch_factor], rtol=1e-9)


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_a_crushed_corner_between_full_passes_is_seen_the_same_step(integrator):
    body, rest = quiet_body(integrator)
    dt = 1e-3
    advance_to_light_passes(body, dt)
    corner = int(np.argmin(np.linalg.norm(rest - 0.1, axis=1)))
    force = np.zeros_like(rest)
    force[corner] = -2e3  # a sudden contact driving the corner into the cube
    seen = False
    for _ in range(4):
        report = body.step(dt, force)
        assert report.ok
        inverted = int(np.count_nonzero(volume_ratios(body.positions, body.geometry) <= 0))
        assert report.inverted_count == inverted  # counted every step, light or full
        if inverted:
            assert_plan_bounds_are_current(body)
            seen = True
            break
    assert seen, 'the push never inverted a tet'


def test_a_sudden_stretch_between_full_passes_refreshes_the_bounds():
    body, rest = quiet_body('rk4')
    dt = 1e-3
    advance_to_light_passes(body, dt)
    before = body._stats[6]
    jolt = np.zeros_like(rest)
    top = rest[:, 2] > 0.099
    jolt[top, 2] = 40.0  # pulls the top face up: a few % of stretch in one step
    report = body.step(dt, jolt)
    assert report.ok and report.attempts == 1
    assert fresh_health(body).stretch_factor > before * (1.0 + STRETCH_TRIGGER)
    assert_plan_bounds_are_current(body)


def test_between_full_passes_the_bounds_stay_within_the_triggers_of_the_state():
    body, rest = quiet_body('rk4')
    dt = 1e-3
    force = np.zeros_like(rest)
    top = rest[:, 2] > 0.099
    ages = []
    for step in range(60):
        force[top, 2] = 3.0 * np.sin(step / 6.0)  # a slow squeeze and pull of the top face
        report = body.step(dt, force)
        assert report.ok
        ages.append(body._stats[HEALTH_AGE])
        fresh = fresh_health(body)
        # what the light pass writes every step is that of the state
        assert report.min_volume_ratio == pytest.approx(fresh.min_volume_ratio, rel=1e-9)
        assert body._stats[6] == pytest.approx(fresh.stretch_factor, rel=1e-9)
        p = body.params
        elastic = naive_fem.mesh_energy(body.rest_positions, body.geometry.tets,
                                        body.positions, p.lame_lambda, p.lame_mu,
                                        p.inversion_stiffness, p.inversion_threshold)
        assert report.energy.elastic == pytest.approx(elastic, rel=1e-9, abs=1e-15)
        # what the plan uses lags the state by less than the triggers
        lag_stretch, lag_volume = body._stats[HEALTH_STRETCH], body._stats[HEALTH_MIN_J]
        assert fresh.stretch_factor <= lag_stretch * (1.0 + STRETCH_TRIGGER) + 1e-12
        assert fresh.min_volume_ratio >= lag_volume - VOLUME_TRIGGER - 1e-12
    assert max(ages) == HEALTH_INTERVAL - 1  # light passes happened, full ones came back
    assert ages.count(0.0) >= 60 // HEALTH_INTERVAL
    # a health() query always answers with fresh bounds
    np.testing.assert_allclose(body.health()[:6], fresh_health(body)[:6], rtol=1e-12)
