"""Time integrators of the coarse FEM behind one interface, and their stable time steps.

Three integrators advance positions ``x`` and velocities ``v`` ((M, 3) float64, m and m/s)
by ``n`` substeps of ``dt`` seconds under the tet forces, a constant per-vertex force (gravity
plus external loads, N) and an optional penalty ground plane:

* ``'rk4'`` -- classical fourth-order Runge-Kutta on (x, v), the paper's choice.
* ``'symplectic'`` -- leapfrog (velocity Verlet, kick-drift-kick): ``v += dt/2 a; x += dt v;
  v += dt/2 a(x)``, the half kicks of consecutive substeps merged, so one force evaluation a
  substep plus one at the end of the run. Second order: first-order symplectic Euler
  (``v += dt a; x += dt v``) gained 71 % energy on an undamped five-split cube released from
  50 % compression at 0.4 of its stable step, leapfrog 7 % (0.7 % at 0.2). Same stable step.
* ``'implicit'`` -- backward Euler linearized once per substep (Baraff & Witkin):
  ``(M - dt D - dt^2 K) dv = dt (f + dt K v)``; ``K`` and ``D`` are the force Jacobians
  (filtered to be definite, assembled in one pass: implicit_system.py) plus the springs and
  dashpots of the ground contacts (an active set, see BackwardEuler.run), so the system is
  symmetric positive definite: block-Jacobi-preconditioned conjugate gradients (numba),
  warm-started from the previous substep's velocity change, to a relative residual of 1e-4
  (implicit.CG_TOLERANCE; the linearization error of a 1 ms step is far larger: 1e-13 cost
  145-280 iterations a step for no visible change); the assembled system is reused while the
  state stays close to where it was assembled (implicit.py); scipy's sparse LU when CG does
  not converge in 400 iterations.

Ground. The ground is per vertex (springs and dashpots scaled by each surface vertex's area,
with a mass-aware floor: ground.vertex_ground_parameters). The explicit integrators apply
the last substep's ground force of each vertex as a constant force (``ground_push``) and
the rest after each substep with ground.vertex_ground_correction (backward Euler per vertex
for the one-sided spring and dashpot from the substep's free state, the position moved by
``theta dt dv`` with the integrator's own theta: 1 for symplectic Euler, 1/2 for RK4, so it
only dissipates). A resting body is then in exact equilibrium at its static solution with
zero velocity, its kinetic energy decays, the ground force is measured (StepReport
.ground_force) and a vertex that would overshoot the plane lands on it. The implicit
integrator puts the springs of the vertices in contact during the substep into its linear
system (coupled with the elasticity: needed for stiff bodies; active
set) and gives the per-vertex correction to any vertex that still ends penetrating outside
that set. Either way the ground's stiffness and damping never limit the step and a vertex
never tunnels.

Monitoring. Every successful run ends with finish_run: one monitored tet-force evaluation
(elements.accumulate_tet_forces_monitored) whose forces the next run reuses as its first stage
(``reuse``), and one pass over the vertices (health.vertex_monitor); its wall time is measured
inside the kernel (clock.monotonic_seconds) and returned, with the time of the blow-up checks
after each substep (check_state), in RunResult.monitor_seconds. What the
blow-up checks need (energy, min J, inverted tets, finite state, speeds, extent) is recomputed
at the end of every run; the stable-step bounds (element frequency and damping bounds,
stiffness factor) only in a full pass: every HEALTH_INTERVAL runs, or at once when the state
moved since the last full pass (largest squared stretch up by STRETCH_TRIGGER, min J down by
VOLUME_TRIGGER, a tet more inverted), or when the caller asks (stats[HEALTH_AGE] < 0: after a
teleport, a failed attempt, or a health() query). Between full passes the plan uses bounds at
most STRETCH_TRIGGER in squared stretch behind the state, inside the 10 % margin of
deformable.DEFAULT_SAFETY. Some full passes also refresh the top-mode estimate
(refresh_spectrum, SPECTRUM_*: a warm-started power iteration on the stiffness of the state,
usually two force evaluations): the rest spectrum times the worst element's stiffening
overstates the highest frequency of a body whose worst tets are squeezed by a contact
(bunny and dragon resting on the ground: 2.5-2.9x in omega^2, while the exact value moved by
under 2 %), and the plan takes the settled estimate with a margin instead
(step_limit.planned_omega_squared): the bunny's 1 ms step needs one RK4 substep, not two.

Driven vertices (fixed or prescribed) have zero inverse mass: they keep their velocity and move
``x += dt v`` exactly. Each run stops at the first substep whose state is not finite, exceeds
the speed limit or leaves the allowed ball (see :class:`Bounds`) and reports a status code, so
a blow-up never runs on. The caller (deformable.DeformableBody) restores and retries.

Stable step of the explicit schemes for the linearized mode ``x'' + c x' + w^2 x = 0``
(:func:`explicit_step_limit`): symplectic Euler is stable for ``dt <= 4 / (c + sqrt(c^2 +
4 w^2))`` (``2 / w`` undamped); RK4 where ``|R(dt s)| <= 1`` for both roots ``s`` of
``s^2 + c s + w^2``, ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` (``2 sqrt(2) / w`` undamped),
found numerically.
"""

import math
from typing import NamedTuple

from dftc_ros.core.physics.clock import monotonic_seconds
from dftc_ros.core.physics.elements import (accumulate_tet_forces,
                                            accumulate_tet_forces_monitored, MONITOR_SIZE)
from dftc_ros.core.physics.ground import vertex_ground_correction
from dftc_ros.core.physics.health import MODE_ROWS, top_mode_estimate, vertex_monitor
from dftc_ros.core.physics.vertex_contact import (add_contact_push, CLOCK_ELAPSED, CLOCK_WORK,
                                                  CONTACT_ROWS, vertex_contact_correction)
from numba import njit
import numpy as np

INTEGRATORS = ('rk4', 'symplectic', 'implicit')
EXPLICIT_INTEGRATORS = ('rk4', 'symplectic')

#: Health memory kept after the MONITOR_FIELDS in a model's ``stats`` (STATS_SIZE in all):
#: light passes since the last full one (negative: the next pass is full), and the largest
#: squared stretch, min J and inverted count of that full pass.
HEALTH_AGE = MONITOR_SIZE
HEALTH_STRETCH = MONITOR_SIZE + 1
HEALTH_MIN_J = MONITOR_SIZE + 2
HEALTH_INVERTED = MONITOR_SIZE + 3
#: Then the top-mode estimate (health.top_mode_estimate): the settled omega^2 estimate the
#: plan uses (0: none, the plan uses the element bounds alone), the full passes since the
#: last refresh and that refresh's own estimate (0: it did not converge).
SPECTRUM_OMEGA_SQ = MONITOR_SIZE + 4
SPECTRUM_AGE = MONITOR_SIZE + 5
SPECTRUM_LAST = MONITOR_SIZE + 6
#: 1 when the last plan could not have used an estimate (step_limit.estimate_idle: the
#: element bounds already give the fewest substeps): refreshes are skipped then.
SPECTRUM_IDLE = MONITOR_SIZE + 7
STATS_SIZE = MONITOR_SIZE + 8
#: Most full passes between two refreshes of the top-mode estimate. A full pass refreshes it
#: at once when the caller asked for the pass (after a failed attempt, a teleport, a health()
#: query), when there is none, or when the pass was triggered (the state moved past
#: STRETCH_TRIGGER / VOLUME_TRIGGER / a tet more inverted) and the estimate is older than
#: the last full pass (a settling bunny triggers a full pass every ~4 steps as its worst tets
#: vibrate; a refresh at each cost 15 % of its step).
SPECTRUM_INTERVAL = 4
#: Most power iterations of a refresh from a converged estimate, and from none; a refresh
#: stops at the first iteration whose estimate is within SPECTRUM_TOLERANCE of the one
#: before (for the first iteration of a warm refresh: the estimate it refreshes), so a
#: refresh of a slowly changing state costs two force evaluations.
SPECTRUM_ITERATIONS = 6
SPECTRUM_COLD_ITERATIONS = 16
#: Largest relative change of the estimate over its last iteration for it to count as
#: converged (else it is dropped: 0, and the vector kept for the next refresh).
SPECTRUM_TOLERANCE = 0.01
#: Largest relative change between two refreshes' estimates for the plan to use them: the
#: estimate is a lower bound that lags a fast-changing spectrum (a box released from a 30 %
#: squash with a corner crushed: the spectrum doubles and halves within a few steps, and the
#: estimate planned up to 1.7x the exact stable step), so a body whose spectrum moves plans
#: from the element bounds until two refreshes agree again.
SPECTRUM_SETTLED = 0.02
#: Most end-of-run passes between two full recomputations of the stable-step bounds.
HEALTH_INTERVAL = 8
#: Relative rise of the largest squared stretch that makes a light pass a full one at once
#: (the tangent modulus, hence omega^2, grows about as fast: the planned substep is then at
#: most ~2.5 % too long, inside the 10 % margin of DEFAULT_SAFETY).
STRETCH_TRIGGER = 0.05
#: Fall of min J (volume ratio) that makes a light pass a full one at once.
VOLUME_TRIGGER = 0.02

STATUS_OK = 0
STATUS_NOT_FINITE = 1
STATUS_TOO_FAST = 2
STATUS_ESCAPED = 3
STATUS_SOLVE_FAILED = 4
STATUS_TEXT = {
    STATUS_OK: 'ok',
    STATUS_NOT_FINITE: 'state became non-finite',
    STATUS_TOO_FAST: 'a vertex exceeded the speed bound',
    STATUS_ESCAPED: 'a vertex left the displacement bound',
    STATUS_SOLVE_FAILED: 'the implicit linear solve failed',
}


class ForceModel(NamedTuple):
    """Everything the force evaluation needs during one run (fixed over the run).

    tets (T, 4) int32, inv_rest_edges (T, 3, 3) float64, rest_volumes (T,) float64 m^3: the
    fem.TetGeometry arrays. lam, mu (Pa), phi, psi (Pa s), kappa (Pa), j_threshold, damped:
    fem.ElasticParameters. inv_masses: (M,) float64 1/kg, 0 for driven vertices.
    constant_forces: (M, 3) float64 N, gravity plus external loads. has_ground: bool;
    ground_normal (3,) float64, ground_height m, ground_stiffness (M,) N/m and ground_damping
    (M,) N s/m per vertex (ground.vertex_ground_parameters).
    driven_ids: (D,) int32 vertices with prescribed motion.
    gradient_norms: (T,) 1/m^2 and density kg/m^3, for the monitoring of the end state.
    internal: (M, 3) float64 N, the tet forces at the current state: read as the first
    stage when a run is told to reuse it, rewritten at the end of every successful run.
    stats: (STATS_SIZE,) float64, the monitoring of the end state and the health memory
    (HEALTH_AGE ...; a (len(elements.MONITOR_FIELDS),) array: every pass full).
    ground_impulses: (M,) float64 N s, normal ground impulses, added to by every run.
    masses (M,) kg, gravity (3,) m/s^2, vertex_stats (len(health.VERTEX_FIELDS),): for the
    per-vertex monitoring of the end state (health.vertex_monitor).
    ground_push: (M,) float64 N, the ground force of the last explicit substep on each vertex,
    applied along the normal as a constant force by the explicit integrators (see
    ground.vertex_ground_correction).
    contact_rows: (CONTACT_ROWS, M) float64, the contact planes of the collision answer
    re-evaluated in every explicit substep (physics.vertex_contact; M = 0: none);
    contact_clock: (2,) float64, the elapsed time of the step (s) and the contact work (J)
    the explicit runs add to.
    mode_rows: (health.MODE_ROWS, M, 3) float64, the top-mode estimate's vector and scratch
    (refreshed by the full passes of monitor_tets into stats[SPECTRUM_OMEGA_SQ]; an empty
    array: no estimate, e.g. for the implicit integrator, which needs no stable step).
    """

    tets: np.ndarray
    inv_rest_edges: np.ndarray
    rest_volumes: np.ndarray
    lam: float
    mu: float
    phi: float
    psi: float
    kappa: float
    j_threshold: float
    damped: bool
    inv_masses: np.ndarray
    constant_forces: np.ndarray
    has_ground: bool
    ground_normal: np.ndarray
    ground_height: float
    ground_stiffness: np.ndarray
    ground_damping: np.ndarray
    driven_ids: np.ndarray
    gradient_norms: np.ndarray
    density: float
    internal: np.ndarray
    stats: np.ndarray
    ground_impulses: np.ndarray
    masses: np.ndarray
    gravity: np.ndarray
    vertex_stats: np.ndarray
    ground_push: np.ndarray
    contact_rows: np.ndarray = np.zeros((CONTACT_ROWS, 0))
    contact_clock: np.ndarray = np.zeros(2)
    mode_rows: np.ndarray = np.zeros((0, 0, 3))


class Bounds(NamedTuple):
    """Blow-up bounds checked after every substep.

    speed_limit: m/s, no vertex may move faster. center: (3,) float64 m and radius_limit: m,
    every vertex must stay inside this ball.
    """

    speed_limit: float
    center: np.ndarray
    radius_limit: float


class RunResult(NamedTuple):
    """Outcome of one integrator run.

    status: STATUS_* code. substeps: substeps completed (including a failing one).
    driven_work: J, work done on the body by the driven vertices (estimate).
    filtered_tets: implicit only, tets whose stiffness was filtered to be definite, summed
    over the substeps (fem.tet_tangent_blocks).
    monitor_seconds: wall time of the monitoring inside the run (the blow-up checks after
    each substep and the end-state monitoring, finish_run), s.
    """

    status: int
    substeps: int
    driven_work: float
    filtered_tets: int = 0
    monitor_seconds: float = 0.0


@njit(cache=True, nogil=True)
def compute_forces(x, v, model, forces):
    """Write the total force (N) on every vertex into ``forces`` ((M, 3) float64).

    Tet forces plus the constant forces and the ground push (the rest of the ground is
    applied after the substep).
    """
    forces[:] = model.constant_forces
    _add_push(model, forces)
    accumulate_tet_forces(x, v, model.tets, model.inv_rest_edges, model.rest_volumes,
                          model.lam, model.mu, model.phi, model.psi, model.kappa,
                          model.j_threshold, model.damped, forces)


@njit(cache=True, nogil=True)
def _add_push(model, forces):
    if model.contact_rows.shape[1] > 0:
        add_contact_push(model.contact_rows, forces)
    if model.has_ground:
        n = model.ground_normal
        for i in range(forces.shape[0]):
            push = model.ground_push[i]
            if push != 0.0:
                forces[i, 0] += push * n[0]
                forces[i, 1] += push * n[1]
                forces[i, 2] += push * n[2]


@njit(cache=True, nogil=True)
def _first_forces(x, v, model, forces, reuse):
    """compute_forces, or the constant forces plus model.internal when ``reuse``."""
    if reuse:
        for i in range(x.shape[0]):
            for d in range(3):
                forces[i, d] = model.constant_forces[i, d] + model.internal[i, d]
        _add_push(model, forces)
    else:
        compute_forces(x, v, model, forces)


@njit(cache=True, nogil=True)
def monitor_end_state(x, v, model, full=True):
    """Write the tet forces at (x, v) into model.internal and their monitoring into stats.

    full: also the stable-step bounds (else elements.LIGHT_FIELDS only).
    """
    model.internal[:] = 0.0
    accumulate_tet_forces_monitored(x, v, model.tets, model.inv_rest_edges, model.rest_volumes,
                                    model.gradient_norms, model.density, model.lam, model.mu,
                                    model.phi, model.psi, model.kappa, model.j_threshold,
                                    model.damped, model.internal, model.stats, full)


@njit(cache=True, nogil=True)
def _health_moved(stats):
    """Say whether a light pass's state moved past the triggers since the last full pass."""
    return (stats[6] > stats[HEALTH_STRETCH] * (1.0 + STRETCH_TRIGGER)
            or stats[1] < stats[HEALTH_MIN_J] - VOLUME_TRIGGER
            or stats[2] > stats[HEALTH_INVERTED])


@njit(cache=True, nogil=True)
def monitor_tets(x, v, model):
    """Monitor the tets of the end state: a light pass, or a full one when due or triggered.

    Without the health memory (stats shorter than STATS_SIZE) every pass is full.
    """
    stats = model.stats
    if stats.shape[0] < STATS_SIZE:
        monitor_end_state(x, v, model, True)
        return
    age = stats[HEALTH_AGE]
    full = age < 0.0 or age + 1.0 >= HEALTH_INTERVAL
    if not full:
        monitor_end_state(x, v, model, False)
        full = _health_moved(stats)
    if full:
        monitor_end_state(x, v, model, True)
        stats[HEALTH_AGE] = 0.0
        stats[HEALTH_STRETCH] = stats[6]
        stats[HEALTH_MIN_J] = stats[1]
        stats[HEALTH_INVERTED] = stats[2]
        refresh_spectrum(x, model, age < 0.0, age + 1.0 < HEALTH_INTERVAL)
    else:
        stats[HEALTH_AGE] = age + 1.0


@njit(cache=True, nogil=True)
def refresh_spectrum(x, model, asked, triggered):
    """Refresh the top-mode estimate in stats at a full pass when due; see SPECTRUM_*.

    asked: the caller asked for the full pass; triggered: the state moved past a trigger.
    """
    stats = model.stats
    if model.mode_rows.shape[0] < MODE_ROWS or stats.shape[0] < STATS_SIZE:
        return
    if stats[SPECTRUM_IDLE] != 0.0:
        stats[SPECTRUM_OMEGA_SQ] = 0.0  # stale by the time a plan needs one
        return
    last = stats[SPECTRUM_LAST]
    age = stats[SPECTRUM_AGE]
    if not (asked or stats[SPECTRUM_OMEGA_SQ] <= 0.0 or age + 1.0 >= SPECTRUM_INTERVAL
            or (triggered and age >= 1.0)):
        stats[SPECTRUM_AGE] = age + 1.0
        return
    value, change = top_mode_estimate(
        x, model.tets, model.inv_rest_edges, model.rest_volumes, model.lam, model.mu,
        model.kappa, model.j_threshold, model.inv_masses, model.vertex_stats[7],
        model.mode_rows, last,
        SPECTRUM_ITERATIONS if last > 0.0 else SPECTRUM_COLD_ITERATIONS, SPECTRUM_TOLERANCE)
    value = value if value > 0.0 and change <= SPECTRUM_TOLERANCE else 0.0
    settled = value > 0.0 and abs(value - last) <= SPECTRUM_SETTLED * value
    stats[SPECTRUM_OMEGA_SQ] = value if settled else 0.0
    stats[SPECTRUM_LAST] = value
    stats[SPECTRUM_AGE] = 0.0


@njit(cache=True, nogil=True)
def finish_run(x, v, model):
    """Monitor the end state (tets and vertices) into the model's buffers; return its seconds."""
    began = monotonic_seconds()
    monitor_tets(x, v, model)
    vertex_monitor(x, v, model.masses, model.gravity, model.has_ground, model.ground_normal,
                   model.ground_height, model.ground_stiffness, model.vertex_stats)
    return monotonic_seconds() - began


@njit(cache=True, nogil=True)
def _ground_step(x, v, dt, model, theta, starts, consistent):
    if model.contact_rows.shape[1] > 0:
        clock = model.contact_clock
        clock[CLOCK_ELAPSED] += dt
        clock[CLOCK_WORK] += vertex_contact_correction(
            x, v, model.inv_masses, dt, clock[CLOCK_ELAPSED], model.contact_rows, theta,
            starts, consistent)
    if model.has_ground:
        vertex_ground_correction(x, v, model.inv_masses, dt, model.ground_normal,
                                 model.ground_height, model.ground_stiffness,
                                 model.ground_damping, theta, model.ground_impulses,
                                 model.ground_push)


@njit(cache=True, nogil=True)
def check_state(x, v, bounds):
    """Return STATUS_OK or the first bound that (x, v) violates."""
    speed_sq = bounds.speed_limit * bounds.speed_limit
    radius_sq = bounds.radius_limit * bounds.radius_limit
    worst = STATUS_OK
    for i in range(x.shape[0]):
        s = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        dx = x[i, 0] - bounds.center[0]
        dy = x[i, 1] - bounds.center[1]
        dz = x[i, 2] - bounds.center[2]
        r = dx * dx + dy * dy + dz * dz
        if not (np.isfinite(s) and np.isfinite(r)):
            return STATUS_NOT_FINITE
        if s > speed_sq:
            worst = STATUS_TOO_FAST
        elif r > radius_sq and worst == STATUS_OK:
            worst = STATUS_ESCAPED
    return worst


@njit(cache=True, nogil=True)
def _driven_power(forces, v, driven_ids):
    """Return the power (W) the drivers put in: -sum over driven vertices of f . v."""
    power = 0.0
    for k in range(driven_ids.shape[0]):
        i = driven_ids[k]
        power -= forces[i, 0] * v[i, 0] + forces[i, 1] * v[i, 1] + forces[i, 2] * v[i, 2]
    return power


@njit(cache=True, nogil=True)
def symplectic_euler_run(x, v, dt, substeps, model, bounds, forces, reuse):
    """Advance (x, v) in place by ``substeps`` leapfrog steps of ``dt`` seconds.

    forces: (M, 3) float64 scratch. reuse: model.internal holds the tet forces at (x, v).
    On success the end state is monitored (finish_run). Returns (status,
    substeps done, driven work J, monitoring seconds: the blow-up checks after the substeps
    and finish_run, 0 on failure).
    """
    work = 0.0
    checks = 0.0
    inv_m = model.inv_masses
    _first_forces(x, v, model, forces, reuse)
    kick = 0.5 * dt
    for step in range(substeps):
        work += dt * _driven_power(forces, v, model.driven_ids)
        for i in range(x.shape[0]):
            for d in range(3):
                v[i, d] += kick * inv_m[i] * forces[i, d]
                x[i, d] += dt * v[i, d]
        _ground_step(x, v, dt, model, 1.0, x, False)
        compute_forces(x, v, model, forces)
        kick = dt if step + 1 < substeps else 0.5 * dt
        if step + 1 == substeps:
            for i in range(x.shape[0]):
                for d in range(3):
                    v[i, d] += kick * inv_m[i] * forces[i, d]
        checked = monotonic_seconds()
        status = check_state(x, v, bounds)
        checks += monotonic_seconds() - checked
        if status != STATUS_OK:
            return status, step + 1, work, 0.0
    return STATUS_OK, substeps, work, checks + finish_run(x, v, model)


@njit(cache=True, nogil=True)
def rk4_run(x, v, dt, substeps, model, bounds, scratch, reuse):
    """Advance (x, v) in place by ``substeps`` classical RK4 steps of ``dt`` seconds.

    scratch: (5, M, 3) float64; reuse as in symplectic_euler_run. Returns (status,
    substeps done, driven work J, monitoring seconds).
    """
    stage_x = scratch[0]
    stage_v = scratch[1]
    sum_x = scratch[2]
    sum_v = scratch[3]
    forces = scratch[4]
    inv_m = model.inv_masses
    count = x.shape[0]
    work = 0.0
    checks = 0.0
    half = 0.5 * dt
    for step in range(substeps):
        # Stage 1 at (x, v).
        _first_forces(x, v, model, forces, reuse and step == 0)
        work += dt / 6.0 * _driven_power(forces, v, model.driven_ids)
        for i in range(count):
            for d in range(3):
                a = inv_m[i] * forces[i, d]
                sum_x[i, d] = v[i, d]
                sum_v[i, d] = a
                stage_x[i, d] = x[i, d] + half * v[i, d]
                stage_v[i, d] = v[i, d] + half * a
        # Stages 2 and 3 at the half step.
        for stage in range(2):
            compute_forces(stage_x, stage_v, model, forces)
            work += dt / 3.0 * _driven_power(forces, stage_v, model.driven_ids)
            step_size = half if stage == 0 else dt
            for i in range(count):
                for d in range(3):
                    a = inv_m[i] * forces[i, d]
                    kx = stage_v[i, d]
                    sum_x[i, d] += 2.0 * kx
                    sum_v[i, d] += 2.0 * a
                    stage_x[i, d] = x[i, d] + step_size * kx
                    stage_v[i, d] = v[i, d] + step_size * a
        # Stage 4 at the full step.
        compute_forces(stage_x, stage_v, model, forces)
        work += dt / 6.0 * _driven_power(forces, stage_v, model.driven_ids)
        for i in range(count):
            for d in range(3):
                stage_x[i, d] = x[i, d]  # the substep start, for the ground correction
                x[i, d] += dt / 6.0 * (sum_x[i, d] + stage_v[i, d])
                v[i, d] += dt / 6.0 * (sum_v[i, d] + inv_m[i] * forces[i, d])
        _ground_step(x, v, dt, model, 0.5, stage_x, True)
        checked = monotonic_seconds()
        status = check_state(x, v, bounds)
        checks += monotonic_seconds() - checked
        if status != STATUS_OK:
            return status, step + 1, work, 0.0
    return STATUS_OK, substeps, work, checks + finish_run(x, v, model)


class SymplecticEuler:
    """Leapfrog (symplectic, second order); explicit, stable below :func:`explicit_step_limit`."""

    name = 'symplectic'
    explicit = True

    def __init__(self, vertex_count: int):
        self._forces = np.zeros((vertex_count, 3))

    def run(self, x, v, dt, substeps, model: ForceModel, bounds: Bounds, params=None,
            reuse=False):
        """Advance (x, v) in place; return a RunResult (see symplectic_euler_run)."""
        status, done, work, monitor = symplectic_euler_run(
            x, v, float(dt), int(substeps), model, bounds, self._forces, bool(reuse))
        return RunResult(int(status), int(done), float(work), 0, float(monitor))


class RungeKutta4:
    """Classical fourth-order Runge-Kutta; explicit, stable below explicit_step_limit."""

    name = 'rk4'
    explicit = True

    def __init__(self, vertex_count: int):
        self._scratch = np.zeros((5, vertex_count, 3))

    def run(self, x, v, dt, substeps, model: ForceModel, bounds: Bounds, params=None,
            reuse=False):
        """Advance (x, v) in place; return a RunResult (see rk4_run)."""
        status, done, work, monitor = rk4_run(x, v, float(dt), int(substeps), model, bounds,
                                              self._scratch, bool(reuse))
        return RunResult(int(status), int(done), float(work), 0, float(monitor))


def make_integrator(name: str, geometry, masses: np.ndarray):
    """Return the integrator called ``name`` (one of INTEGRATORS) for this mesh."""
    if name == 'rk4':
        return RungeKutta4(masses.shape[0])
    if name == 'symplectic':
        return SymplecticEuler(masses.shape[0])
    if name == 'implicit':
        from dftc_ros.core.physics.implicit import BackwardEuler

        return BackwardEuler(geometry, masses)
    raise ValueError(f'integrator {name!r}: expected one of {", ".join(INTEGRATORS)}')


@njit(cache=True)
def _rk4_unstable(h, root_a, root_b):
    for root in (root_a, root_b):
        z = h * root
        if abs(1.0 + z + z * z / 2.0 + z * z * z / 6.0 + z * z * z * z / 24.0) > 1.0 + 1e-12:
            return True
    return False


@njit(cache=True)
def _rk4_step_limit(omega, c):
    """Largest h with |R(h s)| <= 1 for both roots s of s^2 + c s + omega^2 (scan + bisect)."""
    disc = np.sqrt(complex(c * c - 4.0 * omega * omega))
    root_a = (-c + disc) / 2.0
    root_b = (-c - disc) / 2.0
    scale = max(abs(root_a), abs(root_b))
    step = 3.5 / scale / 700.0
    low = 0.0
    high = -1.0
    for k in range(1, 701):
        if _rk4_unstable(k * step, root_a, root_b):
            high = k * step
            break
        low = k * step
    if high < 0.0:
        return low
    for _ in range(60):
        middle = 0.5 * (low + high)
        if _rk4_unstable(middle, root_a, root_b):
            high = middle
        else:
            low = middle
    return low


def explicit_step_limit(integrator: str, omega: float, damping_rate: float = 0.0) -> float:
    """Return the largest stable step (s) of ``integrator`` for ``x'' + c x' + w^2 x = 0``.

    omega: w, rad/s (>= 0); damping_rate: c, 1/s (>= 0). ``inf`` for the implicit
    integrator or a system with neither stiffness nor damping.
    """
    omega = float(omega)
    c = float(damping_rate)
    if integrator == 'implicit' or (omega <= 0.0 and c <= 0.0):
        return math.inf
    if integrator == 'symplectic':
        return 4.0 / (c + math.sqrt(c * c + 4.0 * omega * omega))
    if integrator != 'rk4':
        raise ValueError(f'integrator {integrator!r}: expected one of {INTEGRATORS}')
    return float(_rk4_step_limit(omega, c))
