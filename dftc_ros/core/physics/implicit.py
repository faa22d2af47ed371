"""The implicit integrator: backward Euler linearized once per substep (one Newton step).

See integrators.py for the interface and the ground treatment, implicit_system.py for the
one-pass assembly of the linear system and its block-Jacobi conjugate gradients.

Tolerance. CG stops at a residual of CG_TOLERANCE relative to the right-hand side or, when
that is smaller, to the impulse of the constant loads over the substep (gravity: near rest
the right-hand side nearly vanishes and a tolerance relative to it alone asks for far more
than the step's scale), started from the last substep's solution. A 1 ms step linearized
once is itself first-order accurate: its linearization error is far above 1e-4 of the
velocity change, so iterating further changes nothing the step's own error does not already
swamp (1e-13 cost 145-280 iterations a step; on the bunny 1e-3 and 1e-4 end 0.011 and 0.003
mm from a 1e-10 solve after 0.15 s). On the scene of ``dftc bench implicit-stiffness``
(bunny and dragon dropped on the ground, E 5e4-5e7 Pa) backward Euler at 1 ms ends 0.9-7.4
mm RMS (centroid) from RK4 at 0.1 of its stable step, shipped RK4 0.01-0.75 mm: the
bounces it damps, not the solve (block-Jacobi and factored runs: errors within 0.02 mm).
The momentum the truncated solve leaves out is put back as a uniform velocity change (free
bodies).

Jacobian reuse. Assembling the system costs ~15-20 force evaluations, so a substep reuses the
last assembled element matrix (``A = M - dt D~ - dt^2 K~`` at positions x~) while the state
is close to x~, with the right-hand side of the current state: the forces at (x, v) and
``dt^2 K~ v = M v - dt D~ v - A v`` (``D~ v`` the viscous force at x~, one force pass of the
viscous terms only, and one product with A). This is a linearly implicit step with an
approximate Jacobian (a W-method): the forces are exact, only the implicit correction uses
K~. It is reassembled after JACOBIAN_INTERVAL substeps, when dt changes, when a vertex
moved more than JACOBIAN_DRIFT of the median tet size away from x~ (relative to the mean
motion: a rotation counts), when min J fell by VOLUME_DRIFT or a tet inverted since, and
after a failed run. The ground springs are added to a copy every substep (current contacts).

Preconditioner. Block-Jacobi CG needs more iterations the stiffer the body (44-54 a solve at
E 5 MPa on bunny/dragon, 100-140 at 50 MPa, each a product with the whole system). Once its solves
take more than FACTOR_AFTER_ITERATIONS (running mean), the integrator preconditions CG by the
sparse factor of a recent system instead (implicit_system.factored_cg): one iteration on the
system it was factored from, a few on one assembled tens of steps later. The factor is
renewed at the next solve once the iterations past the first, summed since it was made,
exceed FACTOR_REFRESH_ITERATIONS (about what a factorization costs), or at once when a solve
with it does not converge. The preconditioner changes the cost only: every solve still
stops at the same relative residual, so the step is the same within CG_TOLERANCE.
"""

from typing import Optional
import warnings

from dftc_ros.core.physics.elements import accumulate_tet_forces
from dftc_ros.core.physics.ground import vertex_ground_correction
from dftc_ros.core.physics.implicit_system import (_block_matvec, assemble_implicit_system,
                                                   block_jacobi_cg, factor_system, factored_cg,
                                                   has_vertex_blocks, invert_vertex_blocks)
from dftc_ros.core.physics.integrators import (_driven_power, _first_forces, Bounds,
                                               check_state, finish_run, ForceModel, RunResult,
                                               STATUS_OK, STATUS_SOLVE_FAILED)
from dftc_ros.core.physics.tangent import TangentAssembler
import numpy as np
import scipy.sparse.linalg


#: Relative residual at which the CG of a substep stops (see the module docstring).
CG_TOLERANCE = 1e-4
#: Most CG iterations before the sparse LU takes over.
CG_MAX_ITERATIONS = 400
#: Most substeps one assembled system serves (1: a fresh Jacobian every substep).
JACOBIAN_INTERVAL = 8
#: Largest move of a vertex (relative to the body's mean move) since the assembly, as a
#: share of the median tet size (cube root of the median rest volume), before reassembly.
JACOBIAN_DRIFT = 0.05
#: Fall of min J since the assembly that forces a reassembly.
VOLUME_DRIFT = 0.02
#: Block-Jacobi CG iterations a solve (running mean) beyond which the factored preconditioner
#: is used from then on: a Jacobi iteration costs ~0.05 ms on bunny/dragon, a factored solve
#: ~0.7 ms plus ~0.4 ms of factorizations a step, even at ~24 Jacobi iterations.
FACTOR_AFTER_ITERATIONS = 24
#: Weight of the last solve in that running mean (a few slow solves of a contact do not
#: switch a soft body).
JACOBI_MEAN_WEIGHT = 0.25
#: Iterations past the first of each solve, summed since the factor was made, after which it
#: is renewed (a factorization costs about 40-60 factored iterations on bunny and dragon).
FACTOR_REFRESH_ITERATIONS = 50


class BackwardEuler:
    """Linearized backward Euler, solved by preconditioned CG; unconditionally stable (linear).

    masses: (M,) float64 kg. The element stiffness is made definite (tangent.py), so the
    system is symmetric positive definite; sparse LU when CG does not converge.
    factor_after_iterations: block-Jacobi iterations a solve (running mean) beyond which CG
    is preconditioned by a sparse factor (module docstring); None: block-Jacobi always.
    """

    name = 'implicit'
    explicit = False
    ACTIVE_SET_ROUNDS = 3

    def __init__(self, geometry, masses: np.ndarray, cg_tolerance: float = CG_TOLERANCE,
                 cg_max_iterations: int = CG_MAX_ITERATIONS,
                 jacobian_interval: int = JACOBIAN_INTERVAL,
                 factor_after_iterations: Optional[int] = FACTOR_AFTER_ITERATIONS):
        self.assembler = TangentAssembler(geometry, masses.shape[0])
        self.geometry = geometry
        self.cg_tolerance = cg_tolerance
        self.cg_max_iterations = cg_max_iterations
        #: CG iterations of the last solve, and summed over all solves (with their count).
        self.cg_iterations = 0
        self.cg_iterations_total = 0
        self.solves = 0
        self.lu_solves = 0
        #: Factorizations made for the factored preconditioner (0: block-Jacobi only so far).
        self.factorizations = 0
        self.factor_after_iterations = factor_after_iterations
        self._factored = False
        self._factor = None
        self._factor_excess = 0
        self._jacobi_mean = 0.0
        #: Substeps so far, and those that assembled the system.
        self.substeps_total = 0
        self.assemblies = 0
        self.jacobian_interval = int(jacobian_interval)
        self._jacobian_age = -1  # < 0: assemble at the next substep
        self._jacobian_dt = 0.0
        self._jacobian_min_j = 1.0
        self._jacobian_inverted = 0.0
        self._drift_limit = JACOBIAN_DRIFT * float(np.median(geometry.rest_volumes)) ** (1 / 3)
        self._jacobian_x = np.zeros((masses.shape[0], 3))
        self._viscous = np.zeros((masses.shape[0], 3))
        self._product = np.zeros(3 * masses.shape[0])
        count = masses.shape[0]
        self._warm = np.zeros(3 * count)
        self._dof_masses = np.repeat(np.asarray(masses, dtype=np.float64), 3)
        self._forces = np.zeros((count, 3))
        self._stiffness_velocity = np.zeros((count, 3))
        self._base = np.zeros(self.assembler.nnz)
        self._inverse_blocks = np.zeros((count, 3, 3))
        self._block_slots = self.assembler.block_slots
        if not has_vertex_blocks(self.assembler.indptr, self.assembler.indices):
            raise ValueError('implicit: the tangent pattern is not made of 3 x 3 vertex blocks')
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
        outer = np.outer(normal, normal)
        block_slots = assembler.vertex_block_slots
        free = model.inv_masses > 0.0
        dt = float(dt)
        model.ground_push[:] = 0.0  # the ground is in the linear system here
        load_impulse = dt * float(np.linalg.norm(model.constant_forces))
        for step in range(int(substeps)):
            _first_forces(x, v, model, self._forces, bool(reuse) and step == 0)
            filtered_total += self._system(x, v, dt, model, params)
            active = np.zeros(x.shape[0], dtype=bool)
            if model.has_ground:
                depth = model.ground_height - x @ normal
                speed = v @ normal
                active = free & (depth + dt * np.maximum(-speed, 0.0) > 0.0)
            x0 = x.copy()
            v0 = v.copy()
            for _ in range(self.ACTIVE_SET_ROUNDS):
                forces = self._forces
                kv = self._stiffness_velocity
                system = self._base
                if active.any() or driven_dofs.size:
                    system = self._base.copy()
                if active.any():
                    ids = np.flatnonzero(active)
                    spring = model.ground_stiffness[ids]
                    dashpot = model.ground_damping[ids]
                    forces = self._forces.copy()
                    forces[ids] += (spring * depth[ids] - dashpot * speed[ids])[:, None] * normal
                    kv = kv.copy()
                    kv[ids] -= (spring * speed[ids])[:, None] * normal
                    system[block_slots[ids]] += (dt * dashpot + dt * dt * spring)[:, None, None] \
                        * outer
                rhs = dt * (forces + dt * kv).ravel()
                if driven_dofs.size:
                    system[mask] = 0.0
                    system[assembler.diagonal_slots[driven_dofs]] = 1.0
                    rhs[driven_dofs] = 0.0
                dv = self._solve(system, rhs, load_impulse)
                if dv is None or not np.all(np.isfinite(dv)):
                    self._jacobian_age = -1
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
                self._jacobian_age = -1
                return RunResult(int(status), step + 1, work, filtered_total)
        monitor = finish_run(x, v, model)
        return RunResult(STATUS_OK, int(substeps), work, filtered_total, float(monitor))

    def _jacobian_due(self, x, dt, model) -> bool:
        """Say whether the substep must assemble the system (see the module docstring)."""
        if self._jacobian_age < 0 or self._jacobian_age + 1 >= self.jacobian_interval \
                or dt != self._jacobian_dt:
            return True
        stats = model.stats
        if stats[1] < self._jacobian_min_j - VOLUME_DRIFT or stats[2] > self._jacobian_inverted:
            return True
        moved = x - self._jacobian_x
        moved -= moved.mean(axis=0)
        return bool(np.einsum('ij,ij->i', moved, moved).max() > self._drift_limit ** 2)

    def _system(self, x, v, dt, model, params) -> int:
        """Assemble the system into _base and K v, or reuse _base; return the filtered tets."""
        geometry = self.geometry
        self.substeps_total += 1
        if self._jacobian_due(x, dt, model):
            filtered = assemble_implicit_system(
                x, v, geometry.tets, geometry.inv_rest_edges, geometry.rest_volumes,
                params.lame_lambda, params.lame_mu, params.damping_phi, params.damping_psi,
                params.inversion_stiffness, params.inversion_threshold, dt, self._dof_masses,
                self._block_slots, self.assembler.diagonal_slots, self._base,
                self._stiffness_velocity)
            self.assemblies += 1
            self._jacobian_age = 0
            self._jacobian_dt = dt
            self._jacobian_x[:] = x
            self._jacobian_min_j = float(model.stats[1])
            self._jacobian_inverted = float(model.stats[2])
            return int(filtered)
        self._jacobian_age += 1
        # dt^2 K~ v = M v - dt D~ v - A v, D~ v the viscous force at the assembly positions
        self._viscous[:] = 0.0
        if params.damped:
            accumulate_tet_forces(self._jacobian_x, v, geometry.tets, geometry.inv_rest_edges,
                                  geometry.rest_volumes, 0.0, 0.0, params.damping_phi,
                                  params.damping_psi, 0.0, params.inversion_threshold, True,
                                  self._viscous)
        flat = v.reshape(-1)
        _block_matvec(self.assembler.indptr, self.assembler.indices, self._base, flat,
                      self._product)
        self._stiffness_velocity[:] = ((self._dof_masses * flat - self._product).reshape(-1, 3)
                                       - dt * self._viscous) / (dt * dt)
        return 0

    def _solve(self, system, rhs, load_impulse=0.0):
        """Solve the step's SPD system by preconditioned CG, sparse LU if CG does not converge.

        CG stops at a residual of cg_tolerance times the larger of |rhs| and
        ``load_impulse`` (dt times the norm of the constant loads): near an equilibrium the
        right-hand side is small and relative to it alone the tolerance would ask for far
        more than the step's own scale.
        """
        assembler = self.assembler
        dv = self._warm.copy()  # warm start: the last substep's velocity change
        norm = float(np.linalg.norm(rhs))
        tolerance = self.cg_tolerance * max(1.0, load_impulse / norm) if norm > 0.0 \
            else self.cg_tolerance
        iterations = self._factored_solve(system, rhs, dv, tolerance) if self._factored \
            else None
        if iterations is None:
            dv[:] = self._warm
            invert_vertex_blocks(system, assembler.vertex_block_slots, self._inverse_blocks)
            iterations, _ = block_jacobi_cg(assembler.indptr, assembler.indices, system,
                                            self._inverse_blocks, rhs, dv, tolerance,
                                            self.cg_max_iterations)
            self._jacobi_mean += JACOBI_MEAN_WEIGHT * (iterations - self._jacobi_mean)
            if self.factor_after_iterations is not None \
                    and self._jacobi_mean > self.factor_after_iterations:
                self._factored = True  # from the next solve on
        self.cg_iterations = int(iterations)
        self.cg_iterations_total += int(iterations)
        self.solves += 1
        if iterations < self.cg_max_iterations:
            self._warm[:] = dv
            return dv
        self.lu_solves += 1
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            try:
                return scipy.sparse.linalg.spsolve(assembler.matrix(system).tocsc(), rhs,
                                                   permc_spec='MMD_AT_PLUS_A')
            except (RuntimeError, ValueError):
                return None

    def _refactor(self, system) -> bool:
        """Factor ``system`` for the preconditioner; say whether that worked."""
        self._factor = factor_system(self.assembler.matrix(system))
        self._factor_excess = 0
        self.factorizations += 1
        return self._factor is not None

    def _factored_solve(self, system, rhs, dv, tolerance) -> Optional[int]:
        """Run CG preconditioned by the factor into ``dv``; return the iterations.

        Renews the factor when due or when CG does not converge with it. None (and back to
        block-Jacobi until a Jacobi solve is slow again) when the system cannot be factored.
        """
        assembler = self.assembler
        fresh = False
        if self._factor is None or self._factor_excess > FACTOR_REFRESH_ITERATIONS:
            if not self._refactor(system):
                self._factored = False
                return None
            fresh = True
        while True:
            iterations, _ = factored_cg(assembler.indptr, assembler.indices, system,
                                        *self._factor, rhs, dv, tolerance,
                                        self.cg_max_iterations)
            if iterations < self.cg_max_iterations or fresh:
                break
            dv[:] = self._warm
            if not self._refactor(system):
                self._factored = False
                return None
            fresh = True
        self._factor_excess += max(int(iterations) - 1, 0)
        return iterations
