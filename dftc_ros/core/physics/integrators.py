"""Time integrators of the coarse FEM behind one interface, and their stable time steps.

Three integrators advance positions ``x`` and velocities ``v`` ((M, 3) float64, m and m/s)
by ``n`` substeps of ``dt`` seconds under the tet forces, a constant per-vertex force (gravity
plus external loads, N) and an optional penalty ground plane:

* ``'rk4'`` -- classical fourth-order Runge-Kutta on (x, v), the paper's choice.
* ``'symplectic'`` -- symplectic (semi-implicit) Euler: ``v += dt a(x, v); x += dt v``.
* ``'implicit'`` -- backward Euler linearized once per substep (Baraff & Witkin):
  ``(M - dt D - dt^2 K) dv = dt (f + dt K v)``; ``K`` and ``D`` are the force Jacobians of
  fem.TangentAssembler (filtered to be definite) plus the springs and dashpots of the
  ground contacts (an active set, see BackwardEuler.run), so the system is symmetric
  positive definite: Jacobi-preconditioned conjugate gradients (numba), warm-started from
  the previous substep's velocity change, to a relative residual of 1e-5 (the linearization
  error of a 1 ms step is larger than that: 1e-13 cost 145-280 iterations a step for no
  visible change); scipy's sparse LU when CG does not converge in 400 iterations.

Ground. The explicit integrators leave the ground out of their forces and apply it after
each substep with ground.implicit_ground_correction (backward Euler per vertex for the
one-sided spring and dashpot, the end position moved with the velocity change). With
symplectic Euler that is exactly backward Euler for the ground springs; after RK4 it is a
first-order split during contact. The implicit integrator puts the springs of the vertices
in contact during the substep into its linear system (coupled with the elasticity: needed
for stiff bodies; active set) and gives the per-vertex correction to any vertex that still
ends penetrating outside that set. Either way the ground's stiffness and damping (large
against the lightest surface vertices) never limit the step and a vertex never tunnels.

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
import warnings

from dftc_ros.core.physics.clock import CLOCK, seconds
from dftc_ros.core.physics.elements import accumulate_tet_forces, accumulate_tet_forces_monitored
from dftc_ros.core.physics.ground import vertex_ground_correction
from dftc_ros.core.physics.health import vertex_monitor
from dftc_ros.core.physics.tangent import TangentAssembler
from numba import njit
import numpy as np
import scipy.sparse.linalg

INTEGRATORS = ('rk4', 'symplectic', 'implicit')
EXPLICIT_INTEGRATORS = ('rk4', 'symplectic')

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
    stats: (len(elements.MONITOR_FIELDS),) float64, the monitoring of the end state.
    ground_impulses: (M,) float64 N s, normal ground impulses, added to by every run.
    masses (M,) kg, gravity (3,) m/s^2, vertex_stats (len(health.VERTEX_FIELDS),): for the
    per-vertex monitoring of the end state (health.vertex_monitor).
    ground_push: (M,) float64 N, the ground force of the last explicit substep on each vertex,
    applied along the normal as a constant force by the explicit integrators (see
    ground.vertex_ground_correction).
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
    monitor_seconds: wall time of the end-state monitoring (finish_run) inside the run, s.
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
def monitor_end_state(x, v, model):
    """Write the tet forces at (x, v) into model.internal and their monitoring into stats."""
    model.internal[:] = 0.0
    accumulate_tet_forces_monitored(x, v, model.tets, model.inv_rest_edges, model.rest_volumes,
                                    model.gradient_norms, model.density, model.lam, model.mu,
                                    model.phi, model.psi, model.kappa, model.j_threshold,
                                    model.damped, model.internal, model.stats)


@njit(cache=True, nogil=True)
def finish_run(x, v, model, clock):
    """Monitor the end state (tets and vertices) into the model's buffers; return its seconds.

    clock: clock.CLOCK.
    """
    began = seconds(clock)
    monitor_end_state(x, v, model)
    vertex_monitor(x, v, model.masses, model.gravity, model.has_ground, model.ground_normal,
                   model.ground_height, model.ground_stiffness, model.vertex_stats)
    return seconds(clock) - began


@njit(cache=True, nogil=True)
def _ground_step(x, v, dt, model, theta, starts, consistent):
    if model.has_ground:
        vertex_ground_correction(x, v, model.inv_masses, dt, model.ground_normal,
                                 model.ground_height, model.ground_stiffness,
                                 model.ground_damping, theta, model.ground_impulses, starts,
                                 consistent, model.ground_push)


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
def symplectic_euler_run(x, v, dt, substeps, model, bounds, forces, reuse, clock):
    """Advance (x, v) in place by ``substeps`` symplectic Euler steps of ``dt`` seconds.

    forces: (M, 3) float64 scratch. reuse: model.internal holds the tet forces at (x, v).
    On success the end state is monitored (finish_run; clock: clock.CLOCK). Returns (status,
    substeps done, driven work J, monitoring seconds).
    """
    work = 0.0
    inv_m = model.inv_masses
    for step in range(substeps):
        _first_forces(x, v, model, forces, reuse and step == 0)
        work += dt * _driven_power(forces, v, model.driven_ids)
        for i in range(x.shape[0]):
            for d in range(3):
                v[i, d] += dt * inv_m[i] * forces[i, d]
                x[i, d] += dt * v[i, d]
        _ground_step(x, v, dt, model, 1.0, x, False)
        status = check_state(x, v, bounds)
        if status != STATUS_OK:
            return status, step + 1, work, 0.0
    return STATUS_OK, substeps, work, finish_run(x, v, model, clock)


@njit(cache=True, nogil=True)
def rk4_run(x, v, dt, substeps, model, bounds, scratch, reuse, clock):
    """Advance (x, v) in place by ``substeps`` classical RK4 steps of ``dt`` seconds.

    scratch: (5, M, 3) float64; reuse and clock as in symplectic_euler_run. Returns (status,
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
        status = check_state(x, v, bounds)
        if status != STATUS_OK:
            return status, step + 1, work, 0.0
    return STATUS_OK, substeps, work, finish_run(x, v, model, clock)


@njit(cache=True, nogil=True)
def _csr_matvec(indptr, indices, data, x, out):
    for row in range(indptr.shape[0] - 1):
        total = 0.0
        for k in range(indptr[row], indptr[row + 1]):
            total += data[k] * x[indices[k]]
        out[row] = total


@njit(cache=True, nogil=True)
def conjugate_gradient(indptr, indices, data, diagonal, rhs, x, tolerance, max_iterations):
    """Solve the SPD CSR system A x = rhs by Jacobi-preconditioned conjugate gradients.

    indptr, indices, data: CSR of A (n x n); diagonal: (n,) diagonal of A (> 0); rhs: (n,);
    x: (n,) start value, overwritten with the solution. Stops when |r| <= tolerance |rhs|.
    Returns (iterations, |r| / |rhs|); iterations == max_iterations means not converged.
    """
    n = rhs.shape[0]
    r = np.empty(n)
    z = np.empty(n)
    p = np.empty(n)
    q = np.empty(n)
    _csr_matvec(indptr, indices, data, x, q)
    norm_b = 0.0
    rz = 0.0
    for i in range(n):
        r[i] = rhs[i] - q[i]
        z[i] = r[i] / diagonal[i]
        p[i] = z[i]
        rz += r[i] * z[i]
        norm_b += rhs[i] * rhs[i]
    norm_b = np.sqrt(norm_b)
    if norm_b == 0.0:
        x[:] = 0.0
        return 0, 0.0
    for iteration in range(max_iterations):
        norm_r = 0.0
        for i in range(n):
            norm_r += r[i] * r[i]
        norm_r = np.sqrt(norm_r)
        if norm_r <= tolerance * norm_b:
            return iteration, norm_r / norm_b
        _csr_matvec(indptr, indices, data, p, q)
        pq = 0.0
        for i in range(n):
            pq += p[i] * q[i]
        if not (pq > 0.0):
            return max_iterations, norm_r / norm_b  # not positive definite here: give up
        alpha = rz / pq
        rz_new = 0.0
        for i in range(n):
            x[i] += alpha * p[i]
            r[i] -= alpha * q[i]
            z[i] = r[i] / diagonal[i]
            rz_new += r[i] * z[i]
        beta = rz_new / rz
        rz = rz_new
        for i in range(n):
            p[i] = z[i] + beta * p[i]
    norm_r = 0.0
    for i in range(n):
        norm_r += r[i] * r[i]
    return max_iterations, np.sqrt(norm_r) / norm_b


class SymplecticEuler:
    """Symplectic Euler; explicit, stable below :func:`explicit_step_limit`."""

    name = 'symplectic'
    explicit = True

    def __init__(self, vertex_count: int):
        self._forces = np.zeros((vertex_count, 3))

    def run(self, x, v, dt, substeps, model: ForceModel, bounds: Bounds, params=None,
            reuse=False):
        """Advance (x, v) in place; return a RunResult (see symplectic_euler_run)."""
        status, done, work, monitor = symplectic_euler_run(
            x, v, float(dt), int(substeps), model, bounds, self._forces, bool(reuse), CLOCK)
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
                                              self._scratch, bool(reuse), CLOCK)
        return RunResult(int(status), int(done), float(work), 0, float(monitor))


class BackwardEuler:
    """Linearized backward Euler with a sparse direct solve; unconditionally stable (linear).

    masses: (M,) float64 kg. project: make indefinite element stiffness blocks definite.
    """

    name = 'implicit'
    explicit = False
    ACTIVE_SET_ROUNDS = 3

    def __init__(self, geometry, masses: np.ndarray, project: bool = True,
                 cg_tolerance: float = 1e-5, cg_max_iterations: int = 400):
        self.assembler = TangentAssembler(geometry, masses.shape[0])
        self.project = project
        self.cg_tolerance = cg_tolerance
        self.cg_max_iterations = cg_max_iterations
        self.cg_iterations = 0
        self._warm = np.zeros(3 * masses.shape[0])
        self._dof_masses = np.repeat(np.asarray(masses, dtype=np.float64), 3)
        self._forces = np.zeros((masses.shape[0], 3))
        counts = np.diff(self.assembler.indptr)
        self._slot_rows = np.repeat(np.arange(counts.size), counts)
        self._driven_key = None
        self._driven_mask = None
        self._driven_dofs = None

    def _driven_slots(self, driven_ids: np.ndarray):
        key = driven_ids.tobytes()
        if key != self._driven_key:
            dof = np.zeros(self._dof_masses.size, dtype=bool)
            dofs = (3 * driven_ids[:, None].astype(np.int64) + np.arange(3)).ravel()
            dof[dofs] = True
            self._driven_mask = dof[self._slot_rows] | dof[self.assembler.indices]
            self._driven_dofs = dofs
            self._driven_key = key
        return self._driven_mask, self._driven_dofs

    def run(self, x, v, dt, substeps, model: ForceModel, bounds: Bounds, params, reuse=False):
        """Advance (x, v) in place; return a RunResult. ``params``: fem.ElasticParameters.

        Ground contact uses an active set per substep: the springs of the vertices touching
        or able to touch within the substep enter the linear system as linear springs
        ``k (d - dt v'_n) - c v'_n`` (d the penetration at the start, possibly negative);
        vertices whose solution ends off the plane or pulled are dropped and the system is
        solved again (at most ACTIVE_SET_ROUNDS times); vertices that still end penetrating
        without being in the set get the per-vertex correction.
        """
        assembler = self.assembler
        work = 0.0
        filtered_total = 0
        mask, driven_dofs = self._driven_slots(model.driven_ids)
        normal = model.ground_normal
        outer = np.outer(normal, normal).ravel()
        blocks = assembler.vertex_block_slots.ravel()
        free = model.inv_masses > 0.0
        model.ground_push[:] = 0.0  # the ground is in the linear system here
        for step in range(int(substeps)):
            _first_forces(x, v, model, self._forces, bool(reuse) and step == 0)
            stiffness, damping, filtered = assembler.assemble(x, v, params, self.project)
            filtered_total += filtered
            active = np.zeros(x.shape[0], dtype=bool)
            if model.has_ground:
                depth = model.ground_height - x @ normal
                speed = v @ normal
                active = free & (depth + dt * np.maximum(-speed, 0.0) > 0.0)
            x0 = x.copy()
            v0 = v.copy()
            for _ in range(self.ACTIVE_SET_ROUNDS):
                forces = self._forces
                k_data, d_data = stiffness, damping
                if active.any():
                    forces = self._forces.copy()
                    forces[active] += ((model.ground_stiffness[active] * depth[active]
                                        - model.ground_damping[active] * speed[active])[:, None]
                                       * normal)
                    spring = np.where(active, model.ground_stiffness, 0.0)
                    dashpot = np.where(active, model.ground_damping, 0.0)
                    k_data = stiffness.copy()
                    d_data = damping.copy()
                    np.add.at(k_data, blocks, (-spring[:, None] * outer).ravel())
                    np.add.at(d_data, blocks, (-dashpot[:, None] * outer).ravel())
                rhs = dt * (forces.ravel() + dt * (assembler.matrix(k_data) @ v0.ravel()))
                system = -dt * d_data - dt * dt * k_data
                system[assembler.diagonal_slots] += self._dof_masses
                if driven_dofs.size:
                    system[mask] = 0.0
                    system[assembler.diagonal_slots[driven_dofs]] = 1.0
                    rhs[driven_dofs] = 0.0
                dv = self._solve(system, rhs)
                if dv is None or not np.all(np.isfinite(dv)):
                    return RunResult(STATUS_SOLVE_FAILED, step + 1, work, filtered_total)
                v[:] = v0 + dv.reshape(-1, 3)
                x[:] = x0 + dt * v
                if not active.any():
                    break
                end_depth = model.ground_height - x @ normal
                push = model.ground_stiffness * end_depth - model.ground_damping * (v @ normal)
                released = active & ((end_depth <= 0.0) | (push <= 0.0))
                if not released.any():
                    break
                active &= ~released
            work += dt * _driven_power(forces, v0, model.driven_ids)
            if model.has_ground:
                if active.any():
                    spring = model.ground_stiffness * (model.ground_height - x @ normal) \
                        - model.ground_damping * (v @ normal)
                    model.ground_impulses[active] += dt * np.maximum(spring[active], 0.0)
                vertex_ground_correction(x, v, np.where(active, 0.0, model.inv_masses), dt,
                                         normal, model.ground_height, model.ground_stiffness,
                                         model.ground_damping, 1.0, model.ground_impulses, x,
                                         False, np.zeros(x.shape[0]))
            status = check_state(x, v, bounds)
            if status != STATUS_OK:
                return RunResult(int(status), step + 1, work, filtered_total)
        monitor = finish_run(x, v, model, CLOCK)
        return RunResult(STATUS_OK, int(substeps), work, filtered_total, float(monitor))

    def _solve(self, system, rhs):
        """Solve the step's SPD system: Jacobi-CG first, sparse LU if CG does not converge."""
        assembler = self.assembler
        dv = self._warm.copy()  # warm start: the last substep's velocity change
        diagonal = system[assembler.diagonal_slots]
        if np.all(diagonal > 0.0) and self.project:
            iterations, _ = conjugate_gradient(assembler.indptr, assembler.indices, system,
                                               diagonal, rhs, dv, self.cg_tolerance,
                                               self.cg_max_iterations)
            self.cg_iterations = int(iterations)
            if iterations < self.cg_max_iterations:
                self._warm[:] = dv
                return dv
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            try:
                return scipy.sparse.linalg.spsolve(assembler.matrix(system).tocsc(), rhs,
                                                   permc_spec='MMD_AT_PLUS_A')
            except (RuntimeError, ValueError):
                return None


def make_integrator(name: str, geometry, masses: np.ndarray):
    """Return the integrator called ``name`` (one of INTEGRATORS) for this mesh."""
    if name == 'rk4':
        return RungeKutta4(masses.shape[0])
    if name == 'symplectic':
        return SymplecticEuler(masses.shape[0])
    if name == 'implicit':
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
