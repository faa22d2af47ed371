"""The implicit integrator (linearized backward Euler) and its conjugate-gradient solver.

See integrators.py for the interface and the ground treatment. Split from it by topic.
"""

import warnings

from dftc_ros.core.physics.ground import vertex_ground_correction
from dftc_ros.core.physics.integrators import (_driven_power, _first_forces, Bounds,
                                               check_state, finish_run, ForceModel, RunResult,
                                               STATUS_OK, STATUS_SOLVE_FAILED)
from dftc_ros.core.physics.tangent import TangentAssembler
from numba import njit
import numpy as np
import scipy.sparse.linalg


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
                if not active.any() and driven_dofs.size == 0:
                    # the exact solution changes the momentum by exactly sum(rhs) (the
                    # tangents annihilate translations); put back what the truncated CG
                    # left out, as a uniform velocity change
                    masses = self._dof_masses.reshape(-1, 3)
                    lost = rhs.reshape(-1, 3).sum(axis=0) - (masses * dv.reshape(-1, 3)).sum(
                        axis=0)
                    dv = (dv.reshape(-1, 3) + lost / masses[:, 0].sum()).ravel()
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
                                         model.ground_damping, 1.0, model.ground_impulses,
                                         np.zeros(x.shape[0]))
            status = check_state(x, v, bounds)
            if status != STATUS_OK:
                return RunResult(int(status), step + 1, work, filtered_total)
        monitor = finish_run(x, v, model)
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
