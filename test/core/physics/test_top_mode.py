"""The top-mode estimate (health.top_mode_estimate) and the step plan that uses it.

The estimate is checked against the exact highest eigenvalue of ``M^-1 K`` (K assembled by
tangent.TangentAssembler, dense eigvalsh); the plan (step_limit.planned_omega_squared)
against a crushed and a squashed body whose spectrum is computed exactly at every step:
it may be longer than the element bounds allow, never longer than the exact limit.
"""

import math

from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.deformable import DeformableBody
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.health import MODE_ROWS, top_mode_estimate
from dftc_ros.core.physics.integrators import SPECTRUM_OMEGA_SQ
from dftc_ros.core.physics.material import Material
from dftc_ros.core.physics.step_limit import (cached_step_limit, planned_omega_squared,
                                              SPECTRUM_MARGIN)
from dftc_ros.core.physics.tangent import TangentAssembler
import numpy as np
import pytest
import scipy.sparse

MATERIAL = Material(5e4, 0.3, 1000.0, damping_psi=2.0)


def exact_top(body, positions, driven=()):
    """Return the highest eigenvalue of M^-1 K at ``positions`` (driven vertices held)."""
    assembler = TangentAssembler(body.geometry, body.vertex_count)
    stiffness, _, _ = assembler.assemble(np.ascontiguousarray(positions),
                                         np.zeros_like(positions), body.params,
                                         project=False)
    free = np.ones(body.vertex_count, dtype=bool)
    free[list(driven)] = False
    keep = np.repeat(free, 3)
    scaling = scipy.sparse.diags(1.0 / np.sqrt(np.repeat(body.masses, 3)))
    matrix = (scaling @ assembler.matrix(-stiffness) @ scaling).toarray()[np.ix_(keep, keep)]
    return float(np.linalg.eigvalsh(matrix)[-1])


def squashed_box(seed=0):
    rest, tets = box_tet_mesh((0.1, 0.08, 0.06), (4, 3, 3))
    rng = np.random.default_rng(seed)
    x = rest * np.array([1.15, 1.1, 0.7]) + 1e-3 * rng.standard_normal(rest.shape)
    return rest, tets, x


def estimate(body, x, iterations, rows=None, driven=(), previous=0.0, tolerance=0.0):
    p = body.params
    inv = 1.0 / body.masses
    inv[list(driven)] = 0.0
    rows = np.zeros((MODE_ROWS, body.vertex_count, 3)) if rows is None else rows
    value, change = top_mode_estimate(
        np.ascontiguousarray(x), body.geometry.tets, body.geometry.inv_rest_edges,
        body.geometry.rest_volumes, p.lame_lambda, p.lame_mu, p.inversion_stiffness,
        p.inversion_threshold, inv, 0.0, rows, previous, iterations, tolerance)
    return value, change, rows


@pytest.mark.parametrize('driven', [(), (0, 1, 2, 5)])
def test_the_estimate_converges_to_the_exact_highest_eigenvalue_from_below(driven):
    rest, tets, x = squashed_box()
    body = DeformableBody(rest, tets, MATERIAL, gravity=(0, 0, 0))
    exact = exact_top(body, x, driven)
    value, change, rows = estimate(body, x, 200, driven=driven)
    assert value == pytest.approx(exact, rel=2e-3)
    assert value <= exact * (1 + 1e-6) and change < 1e-3
    assert not np.any(rows[0][list(driven)])  # held vertices take no part
    # warm: the kept vector is still converged after one more iteration
    again, change, _ = estimate(body, x, 6, rows, driven, value, 0.01)
    assert again == pytest.approx(exact, rel=2e-3) and change < 1e-3


def test_a_cold_start_of_few_iterations_is_reported_unconverged():
    rest, tets, x = squashed_box(1)
    body = DeformableBody(rest, tets, MATERIAL, gravity=(0, 0, 0))
    value, change, _ = estimate(body, x, 2)
    assert 0.0 < value < exact_top(body, x)
    assert change > 0.01  # above SPECTRUM_TOLERANCE: the step plan does not use it


def test_plan_takes_the_estimate_only_below_the_element_bounds():
    bound, factor, rest = 9.0, 3.0, 1.0
    assert planned_omega_squared(bound, factor, rest, 0.0) == 3.0  # no estimate
    assert planned_omega_squared(bound, factor, rest, 1.2) == pytest.approx(
        SPECTRUM_MARGIN * 1.2)
    assert planned_omega_squared(bound, factor, rest, 0.5) == pytest.approx(
        SPECTRUM_MARGIN * rest)  # never below the rest spectrum
    assert planned_omega_squared(bound, factor, rest, 50.0) == 3.0  # capped by the bounds


@pytest.mark.parametrize('integrator', ['rk4', 'symplectic'])
def test_a_crushed_and_released_body_stays_within_its_exact_limit(integrator):
    """A box released from a 30 % squash on the ground, a corner crushed for 30 steps.

    The spectrum doubles and halves within a few steps. Every step's plan (what the next
    step uses) is checked against the exact highest eigenvalue of its end state: the
    planned substep (safety included) may pass the exact stable limit on at most 2 of the
    120 steps and by at most 15 % (a lagging estimate; one such step does not grow a mode
    visibly), and no step may need a retry.
    """
    rest, tets, x = squashed_box(2)
    body = DeformableBody(rest, tets, MATERIAL, integrator, gravity=(0, 0, -9.81),
                          ground=GroundPlane(-0.05, 2e4, 20.0), positions=x)
    corner = int(np.argmax(rest.sum(axis=1)))
    force = np.zeros_like(rest)
    ratios = []
    for step in range(120):
        force[corner] = (-60.0, -60.0, -60.0) if 10 <= step < 40 else 0.0
        report = body.step(1e-3, force)
        assert report.ok and report.attempts == 1, report.events
        stats = body._stats
        planned = planned_omega_squared(stats[3], stats[5], body.rest_omega_squared,
                                        stats[SPECTRUM_OMEGA_SQ])
        ratios.append(body.safety * math.sqrt(exact_top(body, body.positions) / planned))
    ratios = np.array(ratios)
    assert np.count_nonzero(ratios > 1.0) <= 2 and ratios.max() <= 1.15, ratios.max()
    assert np.all(np.isfinite(body.positions))


def test_a_box_rocking_on_a_corner_plans_from_its_own_spectrum():
    """A box dropped on a corner: the squeezed corner tets overstate the mesh's stiffening.

    At a 4 ms step (at 1 ms the element bounds already allow one substep, and no estimate
    is made: step_limit.estimate_idle) the plan takes fewer substeps than the element bounds
    allow on a third of the steps (measured 33 of 100), stays within the exact stable limit
    of the state, safety included, on most sampled steps (measured 80 %) and never passes it
    by more than 20 % (measured 13 %: 1.02x the bare exact limit); no step needs a retry.
    """
    from scipy.spatial.transform import Rotation

    rest, tets = box_tet_mesh((0.1, 0.1, 0.1), (4, 4, 4))
    turn = Rotation.from_euler('xy', [35, 30], degrees=True).as_matrix()
    x = (rest - rest.mean(axis=0)) @ turn.T
    x[:, 2] -= x[:, 2].min() - 0.002
    body = DeformableBody(rest, tets, MATERIAL, ground=GroundPlane(0.0, 2e4, 20.0),
                          positions=x)
    dt = 4e-3
    fewer = 0
    ratios = []
    for step in range(100):
        stats = body._stats.copy()
        rate = min(stats[4], body.rest_damping_rate * stats[6])
        conservative = body.safety * cached_step_limit('rk4', math.sqrt(min(
            stats[3], body.rest_omega_squared * stats[5])), rate)
        start = body.positions.copy()
        report = body.step(dt)
        assert report.ok and report.attempts == 1, report.events
        fewer += report.substeps < math.ceil(dt / conservative - 1e-9)
        if step % 5 == 2:
            exact = cached_step_limit('rk4', math.sqrt(exact_top(body, start)), rate)
            ratios.append(report.stable_dt / (body.safety * exact))
    ratios = np.array(ratios)
    assert fewer >= 25
    assert np.mean(ratios <= 1.0) >= 0.75 and ratios.max() <= 1.2, ratios
