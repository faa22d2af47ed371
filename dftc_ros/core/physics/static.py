"""Static equilibrium of a tet body: the reference the dynamics must settle to.

:func:`static_equilibrium` minimizes the body's potential energy (elastic + gravity + the
per-vertex penalty ground springs - work of constant loads) over the free vertices by Newton's
method on the exact tangent (tangent.TangentAssembler, unprojected; the projected tangent
where the exact one is not a descent direction), with a backtracking line search on the
energy. Used by the validation report (cantilever, axial bar, Hertz contact) and by tests
that check the dynamics come to rest at the model's own static solution.
"""

from typing import Optional

from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.fem import elastic_energy, tet_forces
from dftc_ros.core.physics.tangent import TangentAssembler
import numpy as np
import scipy.sparse
import scipy.sparse.linalg


class StaticProblem:
    """Energy, residual and tangent of a body under constant loads and a ground.

    geometry: fem.TetGeometry; params: fem.ElasticParameters; loads: (M, 3) N constant
    forces (gravity m g plus external); fixed: indices held where they are; ground: None or
    (normal (3,), height m, stiffness (M,) N/m) of one-sided springs k d^2 / 2.
    """

    def __init__(self, geometry, params, loads, fixed=(), ground=None):
        self.geometry = geometry
        self.params = params._replace(damping_phi=0.0, damping_psi=0.0)
        self.loads = np.asarray(loads, dtype=np.float64)
        count = self.loads.shape[0]
        self.assembler = TangentAssembler(geometry, count)
        free = np.ones(count, dtype=bool)
        free[np.asarray(fixed, dtype=np.int64)] = False
        self.free_dofs = np.flatnonzero(np.repeat(free, 3))
        self.ground = ground
        self._zero = np.zeros((count, 3))

    def _depth(self, x):
        normal, height, _ = self.ground
        return height - x @ normal

    def energy(self, x) -> float:
        """Return the potential energy at positions x, J."""
        value = elastic_energy(x, self.geometry, self.params) - float(np.sum(self.loads * x))
        if self.ground is not None:
            depth = np.maximum(self._depth(x), 0.0)
            value += 0.5 * float(np.sum(self.ground[2] * depth * depth))
        return value

    def residual(self, x) -> np.ndarray:
        """Return the net force (M, 3) N at x (zero at equilibrium)."""
        force = tet_forces(x, self._zero, self.geometry, self.params) + self.loads
        if self.ground is not None:
            normal, _, stiffness = self.ground
            force += (stiffness * np.maximum(self._depth(x), 0.0))[:, None] * normal
        return force

    def tangent(self, x, project: bool) -> scipy.sparse.csr_matrix:
        """Return -d residual / dx (3M, 3M) CSR, N/m (positive definite when stable)."""
        stiffness, _, _ = self.assembler.assemble(x, self._zero, self.params, project)
        matrix = self.assembler.matrix(-stiffness)
        if self.ground is not None:
            normal, _, k = self.ground
            touching = np.where(self._depth(x) > 0.0, k, 0.0)
            blocks = scipy.sparse.kron(scipy.sparse.diags(touching), np.outer(normal, normal))
            matrix = matrix + blocks.tocsr()
        return matrix


def static_equilibrium(problem: StaticProblem, start: np.ndarray, tolerance: float = 1e-9,
                       max_iterations: int = 100, load_steps: int = 1,
                       source: str = 'static equilibrium') -> np.ndarray:
    """Return the equilibrium positions (M, 3) m reached by Newton from ``start``.

    tolerance: on the RMS residual relative to the largest load; Newton also stops once its
    update is below 1e-13 of the body's extent (round-off). load_steps: the loads are
    ramped in this many increments (large deformation).
    Raises DftcError naming ``source`` if Newton does not converge.
    """
    x = np.array(start, dtype=np.float64)
    free = problem.free_dofs
    full_loads = problem.loads.copy()
    scale = max(float(np.abs(full_loads).max()), 1e-30)
    extent = float(np.ptp(x, axis=0).max())
    for stage in range(1, int(load_steps) + 1):
        problem.loads = full_loads * (stage / load_steps)
        for _ in range(max_iterations):
            r = problem.residual(x).ravel()[free]
            if np.linalg.norm(r) <= tolerance * scale * np.sqrt(r.size):
                break
            direction = None
            for project in (False, True):
                k = problem.tangent(x, project)[free][:, free]
                # a tiny shift makes the rigid modes the supports leave free (a frictionless
                # ground) solvable without moving the solution measurably
                k = (k + scipy.sparse.identity(k.shape[0]) * 1e-9 * float(
                    np.abs(k.diagonal()).max())).tocsc()
                try:
                    step = scipy.sparse.linalg.spsolve(k, r)
                except RuntimeError:
                    continue
                if np.all(np.isfinite(step)) and float(step @ r) > 0.0:
                    direction = step
                    break
            if direction is None:
                raise DftcError(f'{source}: no descent direction (tangent singular)')
            e0 = problem.energy(x)
            slope = -float(direction @ r)
            alpha = 1.0
            while True:
                trial = x.copy()
                trial.reshape(-1)[free] += alpha * direction
                if problem.energy(trial) <= e0 + 1e-4 * alpha * slope or alpha < 1e-6:
                    break
                alpha *= 0.5
            x = trial
            if alpha * float(np.abs(direction).max()) <= 1e-13 * extent:
                break  # converged to round-off: the update no longer moves anything
        else:
            raise DftcError(f'{source}: Newton did not converge in {max_iterations} '
                            f'iterations (load step {stage} of {load_steps})')
    problem.loads = full_loads
    return x


def body_static_equilibrium(body, start: Optional[np.ndarray] = None,
                            external: Optional[np.ndarray] = None, **options) -> np.ndarray:
    """Return the static solution of a deformable.DeformableBody's own model, (M, 3) m.

    Gravity, optional external loads (M, 3) N, the body's per-vertex ground springs and its
    driven vertices held fixed; from ``start`` (default: the current positions).
    """
    loads = body.masses[:, None] * body.gravity
    if external is not None:
        loads = loads + np.asarray(external, dtype=np.float64)
    ground = None
    if body.ground is not None:
        ground = (body.ground.normal_array(), float(body.ground.height),
                  body.ground_stiffness)
    problem = StaticProblem(body.geometry, body.params, loads, body.driven, ground)
    return static_equilibrium(problem, body.positions if start is None else start,
                              source=body.name, **options)
