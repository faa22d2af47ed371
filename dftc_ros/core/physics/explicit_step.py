"""One kernel call per explicit FEM step: plan, integrate, guard, retry and monitor.

:func:`explicit_step` does in one call what deformable.DeformableBody.step's general path
does in Python for the explicit integrators (rk4, symplectic), with the same rules:

1. plan: the stable substep from the end-state monitoring of the previous step (element
   bounds capped by the rest spectrum times the stiffening and by the top-mode estimate,
   step_limit.planned_omega_squared and tabulated_step_limit,
   the body's safety factor and, for symplectic, its accuracy factor); when that needs more
   than max_substeps the kernel returns OUTCOME_NEEDS_FALLBACK before touching the state;
2. the constant forces (gravity + external) and the blow-up bounds (speed, ball) of the
   step start (DeformableBody._bounds, same formulas);
3. attempts: the planned substeps, then 4x as many; each run stops at the first bad substep
   (integrators.rk4_run / symplectic_euler_run), then the energy balance of the step and of
   the window of recent steps is checked; a failed attempt restores the step-start state;
4. on success the history ring gets the end energy and the cumulative work; when both
   attempts failed it returns OUTCOME_EXPLICIT_FAILED and Python goes on with the fallback.

Everything is preallocated by :class:`ExplicitStepBuffers`; the kernel allocates nothing but
a 3-vector. It times itself: ``out[OUT_INTEGRATION_SECONDS]`` is the time of the integrator
runs without their monitoring (the blow-up checks after each substep and the end-state
monitoring, the latter credited at one plain force evaluation, the stage the next step
reuses), ``out[OUT_INPUT_SECONDS]`` the pass over the external forces (finite check and
constant forces), and ``out[OUT_MONITOR_SECONDS]`` the rest of the kernel's own wall time:
the plan (stable-step prediction), the blow-up bounds, the saved step start, the checks and
end-state monitoring beyond that credit, the energy balance, restores and retries.
A plain Python reference of the same step is test/reference/naive_step.py.
"""

import math
from typing import Optional

from dftc_ros.core.physics.clock import monotonic_seconds
from dftc_ros.core.physics.health import MODE_ROWS, VERTEX_FIELDS
from dftc_ros.core.physics.integrators import (Bounds, ForceModel, HEALTH_AGE, rk4_run,
                                               SPECTRUM_IDLE, SPECTRUM_OMEGA_SQ, STATS_SIZE,
                                               STATUS_OK,
                                               symplectic_euler_run)
from dftc_ros.core.physics.step_limit import (estimate_idle, INTEGRATOR_CODES,
                                              planned_omega_squared,
                                              rk4_limit_table, SYMPLECTIC_CODE,
                                              tabulated_step_limit)
from dftc_ros.core.physics.vertex_contact import (C_IMPULSE, C_NX, C_NZ, C_PUSH,
                                                  C_SAVED_PUSH, C_STIFFNESS,
                                                  clear_contact_springs, CLOCK_WORK,
                                                  contact_force_bound, CONTACT_ROWS,
                                                  load_contact_planes)
from numba import njit
import numpy as np

#: Steps over which the cumulative energy balance is checked (plus the step-start entry).
ENERGY_WINDOW = 50
HISTORY_SIZE = ENERGY_WINDOW + 1

# settings: what the kernel reads (ExplicitStepBuffers.write_settings), by index.
(SET_INTEGRATOR, SET_SAFETY, SET_PLAN_FACTOR, SET_MAX_SUBSTEPS, SET_ENERGY_TOLERANCE,
 SET_M_MIN, SET_ANY_FREE, SET_REST_OMEGA_SQ, SET_REST_RATE, SET_TOTAL_MASS, SET_G_NORM,
 SET_REST_RADIUS, SET_MAX_STRETCH, SET_ENERGY_FLOOR, SET_LAM, SET_MU, SET_PHI, SET_PSI,
 SET_KAPPA, SET_J_THRESHOLD, SET_DAMPED, SET_DENSITY, SET_HAS_GROUND, SET_GROUND_HEIGHT,
 SET_GRAVITY, _, _, SET_NORMAL, _, _, SET_CONTACT_CLOCK, _, SET_CONTACT_LOADED) = range(33)
SETTINGS_SIZE = 33

# rows of vertex_rows (R, M) and vector_rows (R, M, 3).
# Rows ROW_CONTACT .. + CONTACT_ROWS are the contact planes (physics.vertex_contact): a
# vertex with a contact stiffness there takes its contact from them, not from ``external``.
# They are read only while settings[SET_CONTACT_LOADED] is set (a spring is loaded): a step
# without one passes zero-width rows to the integrators, so held contact costs no pass.
(ROW_MASS, ROW_INV_MASS, ROW_GROUND_STIFFNESS, ROW_GROUND_DAMPING, ROW_PUSH, ROW_IMPULSE,
 ROW_SAVED_PUSH, ROW_CONTACT) = range(8)
VERTEX_ROWS = ROW_CONTACT + CONTACT_ROWS
# Rows ROW_MODE .. + MODE_ROWS: the top-mode estimate's vector and scratch (health).
(ROW_CONSTANT, ROW_INTERNAL, ROW_GRAVITY_FORCE, ROW_SAVED_X, ROW_SAVED_V,
 ROW_SAVED_INTERNAL, ROW_SCRATCH) = range(7)
ROW_MODE = ROW_SCRATCH + 5
VECTOR_ROWS = ROW_MODE + MODE_ROWS

# out: what the kernel reports, by index.
(OUT_OUTCOME, OUT_ATTEMPTS, OUT_SUBSTEPS, OUT_PLANNED_SUBSTEPS, OUT_STABLE_DT, OUT_GROWTH,
 OUT_GROUND_FORCE, OUT_INTEGRATION_SECONDS, OUT_HISTORY_LENGTH, OUT_KERNEL_SECONDS,
 OUT_BAD_ROW, OUT_INPUT_SECONDS, OUT_MONITOR_SECONDS) = range(13)
#: Per failed attempt k (0, 1): OUT_ATTEMPT + k * ATTEMPT_FIELDS + (problem, substeps run,
#: substeps planned, growth, window growth).
OUT_ATTEMPT = 13
ATTEMPT_FIELDS = 5
OUT_SIZE = OUT_ATTEMPT + 2 * ATTEMPT_FIELDS

# outcomes
OUTCOME_OK = 0
OUTCOME_RECOVERED = 1
OUTCOME_NEEDS_FALLBACK = 2
OUTCOME_EXPLICIT_FAILED = 3
OUTCOME_BAD_EXTERNAL = 4

# problems of a failed attempt: 1-4 are integrators.STATUS_*, then the energy checks.
PROBLEM_ENERGY_NOT_FINITE = 5
PROBLEM_ENERGY_GREW = 6
PROBLEM_WINDOW_GREW = 7


@njit(cache=True, nogil=True)
def _plan(dt, settings, stats, table):
    """Return (stable substep s, substeps as a float) of the configured integrator."""
    if settings[SET_ANY_FREE] == 0.0:
        return np.inf, 1.0
    estimate = stats[SPECTRUM_OMEGA_SQ] if stats.shape[0] > SPECTRUM_OMEGA_SQ else 0.0
    omega_sq = planned_omega_squared(stats[3], stats[5], settings[SET_REST_OMEGA_SQ], estimate)
    rate = min(stats[4], settings[SET_REST_RATE] * stats[6])
    if stats.shape[0] > SPECTRUM_IDLE:
        stats[SPECTRUM_IDLE] = 1.0 if estimate_idle(
            int(settings[SET_INTEGRATOR]), dt, settings[SET_SAFETY] * settings[SET_PLAN_FACTOR],
            stats[3], stats[5], settings[SET_REST_OMEGA_SQ], rate, table) else 0.0
    limit = tabulated_step_limit(int(settings[SET_INTEGRATOR]), math.sqrt(omega_sq), rate,
                                 table) * settings[SET_PLAN_FACTOR]
    stable = settings[SET_SAFETY] * limit
    if not np.isfinite(stable):
        return stable, 1.0
    if not stable > 0.0:
        return stable, np.inf
    return stable, max(1.0, math.ceil(dt / stable - 1e-9))


@njit(cache=True, nogil=True)
def _history_push(history, state, energy, work):
    """Append (energy, cumulative work) to the ring (HISTORY_SIZE entries, oldest dropped)."""
    size = history.shape[0]
    if state[1] < size:
        slot = (state[0] + state[1]) % size
        state[1] += 1
    else:
        slot = state[0]
        state[0] = (state[0] + 1) % size
    history[slot, 0] = energy
    history[slot, 1] = work


@njit(cache=True, nogil=True)
def _end_energy(stats, vertex_stats):
    return vertex_stats[0] + stats[0] + vertex_stats[1] + vertex_stats[2]


@njit(cache=True, nogil=True)
def explicit_step(x, v, tets, inv_rest_edges, rest_volumes, gradient_norms, driven_ids,
                  vertex_rows, vector_rows, stats, vertex_stats, saved_stats, settings, history,
                  history_state, table, out, external, dt):
    """Advance (x, v) by ``dt`` seconds with the explicit integrator of ``settings``.

    x, v: (M, 3) float64 state, changed in place. external: (M, 3) float64 N (constant over
    the step). The geometry arrays are fem.TetGeometry's; driven_ids (D,) int32;
    vertex_rows, vector_rows, stats, vertex_stats, saved_stats (2, >= 11), settings, history
    (HISTORY_SIZE, 2), history_state (2,) int64 (oldest slot, length), table and out: see
    ExplicitStepBuffers and the OUT_* / OUTCOME_* constants. Writes ``out``, including
    its own wall time (OUT_KERNEL_SECONDS) and the monitoring share of it
    (OUT_MONITOR_SECONDS: everything but the integration and the input pass).
    """
    began = monotonic_seconds()
    out[:] = 0.0
    _explicit_step(x, v, tets, inv_rest_edges, rest_volumes, gradient_norms, driven_ids,
                   vertex_rows, vector_rows, stats, vertex_stats, saved_stats, settings,
                   history, history_state, table, out, external, dt)
    kernel = monotonic_seconds() - began
    out[OUT_KERNEL_SECONDS] = kernel
    out[OUT_MONITOR_SECONDS] = max(
        0.0, kernel - out[OUT_INTEGRATION_SECONDS] - out[OUT_INPUT_SECONDS])


@njit(cache=True, nogil=True)
def _explicit_step(x, v, tets, inv_rest_edges, rest_volumes, gradient_norms, driven_ids,
                   vertex_rows, vector_rows, stats, vertex_stats, saved_stats, settings,
                   history, history_state, table, out, external, dt):
    count = x.shape[0]
    input_began = monotonic_seconds()
    # one pass over the external forces: finite check, constant forces, largest norm (the
    # constant row is scratch, rewritten every step: a refused input leaves the state as is;
    # a vertex with a contact stiffness takes its contact from its plane, vertex_contact,
    # so its external force is not part of its constant force)
    constant = vector_rows[ROW_CONSTANT]
    gravity_forces = vector_rows[ROW_GRAVITY_FORCE]
    contact = vertex_rows[ROW_CONTACT:]
    contact_clock = settings[SET_CONTACT_CLOCK:SET_CONTACT_CLOCK + 2]
    loaded = settings[SET_CONTACT_LOADED] != 0.0
    external_max_sq = 0.0
    for i in range(count):
        f_sq = 0.0
        for d in range(3):
            f_sq += external[i, d] * external[i, d]
        if not np.isfinite(f_sq):
            if not (np.isfinite(external[i, 0]) and np.isfinite(external[i, 1])
                    and np.isfinite(external[i, 2])):
                out[OUT_OUTCOME] = OUTCOME_BAD_EXTERNAL
                out[OUT_BAD_ROW] = i
                return
        if loaded and contact[C_STIFFNESS, i] > 0.0:
            for d in range(3):
                constant[i, d] = gravity_forces[i, d]
            f_sq = contact_force_bound(contact, x, v, i) ** 2
        else:
            for d in range(3):
                constant[i, d] = gravity_forces[i, d] + external[i, d]
        external_max_sq = max(external_max_sq, f_sq)
    external_max = math.sqrt(external_max_sq)
    out[OUT_INPUT_SECONDS] = monotonic_seconds() - input_began
    integrator = int(settings[SET_INTEGRATOR])
    stable, planned = _plan(dt, settings, stats, table)
    out[OUT_STABLE_DT] = stable
    out[OUT_PLANNED_SUBSTEPS] = planned
    start_energy = _end_energy(stats, vertex_stats)
    if history_state[1] == 0:
        _history_push(history, history_state, start_energy, 0.0)
    if planned > settings[SET_MAX_SUBSTEPS]:
        out[OUT_OUTCOME] = OUTCOME_NEEDS_FALLBACK
        out[OUT_HISTORY_LENGTH] = history_state[1]
        return
    substeps = int(planned)
    inv_masses = vertex_rows[ROW_INV_MASS]
    model = ForceModel(
        tets, inv_rest_edges, rest_volumes, settings[SET_LAM], settings[SET_MU],
        settings[SET_PHI], settings[SET_PSI], settings[SET_KAPPA], settings[SET_J_THRESHOLD],
        settings[SET_DAMPED] != 0.0, inv_masses, constant, settings[SET_HAS_GROUND] != 0.0,
        settings[SET_NORMAL:SET_NORMAL + 3], settings[SET_GROUND_HEIGHT],
        vertex_rows[ROW_GROUND_STIFFNESS], vertex_rows[ROW_GROUND_DAMPING], driven_ids,
        gradient_norms, settings[SET_DENSITY], vector_rows[ROW_INTERNAL], stats,
        vertex_rows[ROW_IMPULSE], vertex_rows[ROW_MASS], settings[SET_GRAVITY:SET_GRAVITY + 3],
        vertex_stats, vertex_rows[ROW_PUSH], contact[:, :count if loaded else 0],
        contact_clock, vector_rows[ROW_MODE:])
    # blow-up bounds of the step start (DeformableBody._bounds)
    m_min = settings[SET_M_MIN]
    speed = vertex_stats[3]
    g = settings[SET_G_NORM]
    total_mass = settings[SET_TOTAL_MASS]
    rest_radius = settings[SET_REST_RADIUS]
    kinetic_elastic_ground = vertex_stats[0] + stats[0] + vertex_stats[2]
    available = kinetic_elastic_ground \
        + total_mass * g * (rest_radius + speed * dt + g * dt * dt) \
        + external_max * (speed * dt + external_max / m_min * dt * dt) \
        + settings[SET_ENERGY_FLOOR]
    speed_limit = 10.0 * (speed + g * dt + external_max / m_min * dt
                          + math.sqrt(2.0 * available / m_min))
    radius_limit = settings[SET_MAX_STRETCH] * max(rest_radius, vertex_stats[7]) \
        + 2.0 * (speed * dt + 0.5 * g * dt * dt + external_max / m_min * dt * dt)
    bounds = Bounds(speed_limit, vertex_stats[4:7].copy(), radius_limit)
    scale = max(kinetic_elastic_ground + total_mass * g * rest_radius,
                settings[SET_ENERGY_FLOOR])
    tolerance = settings[SET_ENERGY_TOLERANCE]
    # the step start, restored after a failed attempt
    x0 = vector_rows[ROW_SAVED_X]
    v0 = vector_rows[ROW_SAVED_V]
    internal = vector_rows[ROW_INTERNAL]
    saved_internal = vector_rows[ROW_SAVED_INTERNAL]
    push = vertex_rows[ROW_PUSH]
    saved_push = vertex_rows[ROW_SAVED_PUSH]
    impulses = vertex_rows[ROW_IMPULSE]
    x0[:] = x
    v0[:] = v
    saved_internal[:] = internal
    saved_push[:] = push
    if loaded:
        contact[C_SAVED_PUSH] = contact[C_PUSH]
    saved_stats[0, :stats.shape[0]] = stats
    saved_stats[1, :vertex_stats.shape[0]] = vertex_stats
    oldest = history_state[0]
    window_energy = history[oldest, 0]
    window_work = history[oldest, 1]
    last = (history_state[0] + history_state[1] - 1) % history.shape[0]
    work_total = history[last, 1]
    scratch = vector_rows[ROW_SCRATCH:ROW_MODE]
    integration = 0.0
    for attempt in range(2):
        attempt_substeps = substeps * (1 if attempt == 0 else 4)
        sub_dt = dt / attempt_substeps
        impulses[:] = 0.0
        if loaded:
            contact[C_IMPULSE] = 0.0
            contact_clock[:] = 0.0
        run_began = monotonic_seconds()
        if integrator == SYMPLECTIC_CODE:
            status, done, work, monitor = symplectic_euler_run(
                x, v, sub_dt, attempt_substeps, model, bounds, scratch[4], True)
            evaluations = attempt_substeps - 1
        else:
            status, done, work, monitor = rk4_run(x, v, sub_dt, attempt_substeps, model,
                                                  bounds, scratch, True)
            evaluations = 4 * attempt_substeps - 1
        run_seconds = monotonic_seconds() - run_began
        integration += run_seconds
        problem = 0
        growth = 0.0
        window_growth = 0.0
        if status != STATUS_OK:
            problem = status
        else:
            plain = run_seconds - monitor
            integration -= monitor - min(monitor, plain / max(evaluations, 1))
            if loaded:
                work += contact_clock[CLOCK_WORK]
            for i in range(count):
                if inv_masses[i] > 0.0 and not (loaded and contact[C_STIFFNESS, i] > 0.0):
                    for d in range(3):
                        work += external[i, d] * (x[i, d] - x0[i, d])
            end_energy = _end_energy(stats, vertex_stats)
            denominator = max(scale, abs(work))
            growth = (end_energy - start_energy - work) / denominator
            window_growth = (end_energy - window_energy
                             - (work_total + work - window_work)) / denominator
            if vertex_stats[8] == 0.0 or not np.isfinite(end_energy):
                problem = PROBLEM_ENERGY_NOT_FINITE
            elif growth > tolerance:
                problem = PROBLEM_ENERGY_GREW
            elif window_growth > 4.0 * tolerance:
                problem = PROBLEM_WINDOW_GREW
        if problem == 0:
            _history_push(history, history_state, end_energy, work_total + work)
            out[OUT_OUTCOME] = OUTCOME_OK if attempt == 0 else OUTCOME_RECOVERED
            out[OUT_ATTEMPTS] = attempt + 1
            out[OUT_SUBSTEPS] = attempt_substeps
            out[OUT_GROWTH] = growth
            out[OUT_GROUND_FORCE] = impulses.sum() / dt
            out[OUT_INTEGRATION_SECONDS] = integration
            out[OUT_HISTORY_LENGTH] = history_state[1]
            return
        base = OUT_ATTEMPT + attempt * ATTEMPT_FIELDS
        out[base] = problem
        out[base + 1] = done
        out[base + 2] = attempt_substeps
        out[base + 3] = growth
        out[base + 4] = window_growth
        x[:] = x0
        v[:] = v0
        internal[:] = saved_internal
        push[:] = saved_push
        if loaded:
            contact[C_PUSH] = contact[C_SAVED_PUSH]
        stats[:] = saved_stats[0, :stats.shape[0]]
        vertex_stats[:] = saved_stats[1, :vertex_stats.shape[0]]
        if stats.shape[0] > HEALTH_AGE:
            stats[HEALTH_AGE] = -1.0  # the retry ends with a full health pass
    out[OUT_OUTCOME] = OUTCOME_EXPLICIT_FAILED
    out[OUT_ATTEMPTS] = 2
    out[OUT_INTEGRATION_SECONDS] = integration
    out[OUT_HISTORY_LENGTH] = history_state[1]


class ExplicitStepBuffers:
    """The preallocated arrays of one body's explicit_step calls, and the call itself.

    vertex_count: M; the body keeps views of the rows (masses, ground springs, push,
    impulses, constant and internal forces) as its own arrays, so its Python paths (the
    implicit integrator, the monitoring after set_state) work on the same memory.
    """

    def __init__(self, vertex_count: int):
        self.vertex_rows = np.zeros((VERTEX_ROWS, vertex_count))
        self.vector_rows = np.zeros((VECTOR_ROWS, vertex_count, 3))
        self.settings = np.zeros(SETTINGS_SIZE)
        self.saved_stats = np.zeros((2, max(STATS_SIZE, len(VERTEX_FIELDS))))
        self.history = np.zeros((HISTORY_SIZE, 2))
        self.history_state = np.zeros(2, dtype=np.int64)
        self.out = np.zeros(OUT_SIZE)
        #: (M, 3) float64 N: the external forces of a step run with other bodies.
        self.external = np.zeros((vertex_count, 3))
        self.table = rk4_limit_table()
        self._arguments = None
        self._contact_loaded = False

    def write_settings(self, integrator, safety, plan_factor, max_substeps, energy_tolerance,
                       m_min, any_free, rest_omega_sq, rest_rate, total_mass, gravity,
                       rest_radius, max_stretch, energy_floor, params, density, has_ground,
                       ground_height, normal):
        """Fill ``settings`` (see the SET_* indices); params: fem.ElasticParameters."""
        s = self.settings
        s[SET_INTEGRATOR] = INTEGRATOR_CODES[integrator]
        s[SET_SAFETY] = safety
        s[SET_PLAN_FACTOR] = plan_factor
        s[SET_MAX_SUBSTEPS] = max_substeps
        s[SET_ENERGY_TOLERANCE] = energy_tolerance
        s[SET_M_MIN] = m_min
        s[SET_ANY_FREE] = 1.0 if any_free else 0.0
        s[SET_REST_OMEGA_SQ] = rest_omega_sq
        s[SET_REST_RATE] = rest_rate
        s[SET_TOTAL_MASS] = total_mass
        s[SET_G_NORM] = float(np.linalg.norm(gravity))
        s[SET_REST_RADIUS] = rest_radius
        s[SET_MAX_STRETCH] = max_stretch
        s[SET_ENERGY_FLOOR] = energy_floor
        s[SET_LAM] = params.lame_lambda
        s[SET_MU] = params.lame_mu
        s[SET_PHI] = params.damping_phi
        s[SET_PSI] = params.damping_psi
        s[SET_KAPPA] = params.inversion_stiffness
        s[SET_J_THRESHOLD] = params.inversion_threshold
        s[SET_DAMPED] = 1.0 if params.damped else 0.0
        s[SET_DENSITY] = density
        s[SET_HAS_GROUND] = 1.0 if has_ground else 0.0
        s[SET_GROUND_HEIGHT] = ground_height
        s[SET_GRAVITY:SET_GRAVITY + 3] = gravity
        s[SET_NORMAL:SET_NORMAL + 3] = normal

    def bind(self, x, v, geometry, driven_ids, stats, vertex_stats) -> None:
        """Fix the arrays of the following calls (again after the state or driven set change)."""
        self._arguments = (x, v, geometry.tets, geometry.inv_rest_edges, geometry.rest_volumes,
                           geometry.gradient_norms, driven_ids, self.vertex_rows,
                           self.vector_rows, stats, vertex_stats, self.saved_stats,
                           self.settings, self.history, self.history_state, self.table,
                           self.out)

    def load_contact_planes(self, planes, elapsed: float = 0.0) -> int:
        """Load one object's contact planes (``(vertex_ids, planes)`` or None: no contact).

        vertex_ids: (S,) int32; planes: (S, PLANE_FIELDS) float64 (physics.vertex_contact);
        elapsed: s from the query state to the step start. The next explicit steps
        re-evaluate those contacts in every substep instead of holding their forces; returns
        the vertices with a plane (0 before the buffers are bound: the held forces act then).
        """
        contact = self.vertex_rows[ROW_CONTACT:]
        if planes is None or self._arguments is None or len(planes[0]) == 0:
            if self._contact_loaded:
                clear_contact_springs(contact)
                self._contact_loaded = False
                self.settings[SET_CONTACT_LOADED] = 0.0
            return 0
        vertex_ids, rows = planes
        loaded = load_contact_planes(contact, vertex_ids, rows, float(elapsed),
                                     self.vertex_rows[ROW_INV_MASS])
        self._contact_loaded = loaded > 0
        self.settings[SET_CONTACT_LOADED] = 1.0 if loaded > 0 else 0.0
        return loaded

    @property
    def contact_loaded(self) -> bool:
        """Return whether the contact planes act (a spring was loaded for the next steps)."""
        return self._contact_loaded

    def acting_forces(self, dt: float, held: Optional[np.ndarray]) -> np.ndarray:
        """Return the (M, 3) contact forces (N) that acted over the last explicit step.

        A vertex with a plane took its mean plane force (its impulse over the substeps over
        ``dt``), the others the held force ``held`` ((M, 3) or None: none). Call after a
        step the kernel accepted with the planes loaded (contact_loaded).
        """
        contact = self.vertex_rows[ROW_CONTACT:]
        out = np.zeros((contact.shape[1], 3)) if held is None else np.array(held, dtype=float)
        planed = contact[C_STIFFNESS] > 0.0
        out[planed] = (contact[C_NX:C_NZ + 1, planed] * (contact[C_IMPULSE, planed] / dt)).T
        return out

    def contact_force(self, dt: float) -> np.ndarray:
        """Return the mean force (3,) N of the contact planes on the body over the last step."""
        if not self._contact_loaded:
            return np.zeros(3)
        contact = self.vertex_rows[ROW_CONTACT:]
        return contact[C_NX:C_NZ + 1] @ contact[C_IMPULSE] / dt

    @property
    def arguments(self):
        """Return the bound arguments of explicit_step before ``external, dt``, or None."""
        return self._arguments

    # --- history ring (shared with the general path of DeformableBody.step) -------------

    def history_length(self) -> int:
        """Entries in the energy history."""
        return int(self.history_state[1])

    def history_clear(self) -> None:
        """Empty the energy history (after a teleport or a change of the driven set)."""
        self.history_state[:] = 0

    def history_oldest(self):
        """Return (energy J, cumulative work J) of the oldest entry."""
        slot = int(self.history_state[0])
        return float(self.history[slot, 0]), float(self.history[slot, 1])

    def history_work_total(self) -> float:
        """Cumulative work (J) of the newest entry, 0 when empty."""
        start, length = (int(k) for k in self.history_state)
        if length == 0:
            return 0.0
        return float(self.history[(start + length - 1) % HISTORY_SIZE, 1])

    def history_append(self, energy: float, work_total: float) -> None:
        """Append an entry (dropping the oldest when full)."""
        _history_push(self.history, self.history_state, float(energy), float(work_total))
