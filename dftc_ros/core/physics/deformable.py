"""A deformable body: coarse tet FEM, one integrator, adaptive substeps, blow-up protection.

:class:`DeformableBody` is what the simulation loop uses. Every :meth:`DeformableBody.step`:

1. predicts the stable substep of the configured explicit integrator from the current
   deformation (fem.element_health: a bound on the highest element frequency and damping
   rate; the ground is applied implicitly per vertex and does not limit it, see
   integrators), and splits ``dt`` into enough substeps;
   if that needs more than ``max_substeps``, the step is *adapted*: it runs with the fallback
   integrator (implicit by default) or is *refused* when there is none;
2. runs the integrator; every substep checks that the state is finite, no vertex is faster
   than a speed bound derived from the energy available, and no vertex leaves a ball around
   the body (fem blow-ups stop at the first bad substep);
3. checks the energy balance: total mechanical energy (kinetic + elastic + gravity + ground)
   may not grow by more than ``energy_tolerance`` times the energy scale beyond the work of
   the external forces and the driven vertices, in this step or over the last
   ``ENERGY_WINDOW`` steps;
4. on a failed check restores the state of the step start and retries: the same integrator
   with 4x the substeps, then the fallback integrator. When every attempt fails the step is
   refused and the state is left as it was. Positions and velocities never become NaN/inf.

The :class:`StepReport` says what happened (outcome, substeps, predicted stable step, energy,
element health, ground force, the share of the step spent monitoring and the events in words;
an accepted step that gained more than ENERGY_NOTICE of the energy scale says so).

Cheap steps: with an explicit integrator, points 1-4 up to the fallback are one numba call
(explicit_step.explicit_step) on preallocated buffers, bound once into a structref and called
through its compiled entry point (step_state: three arguments, the report's figures returned
as tuples); the energy, health and stable-step
bounds of a step's start are those of the previous step's end, computed in the same pass as a
force evaluation the next step reuses (integrators.finish_run). The energy, min J, inverted
tets and the vertex bounds are recomputed every step; the stable-step bounds every
integrators.HEALTH_INTERVAL steps or at once when the stretch, min J or inverted count moved
past integrators.STRETCH_TRIGGER / VOLUME_TRIGGER (health() always recomputes them). Python
only checks the forces' type and builds the report from the returned tuples (~2.5 us a step
in all, against ~5 us with the 19-argument call and ``out`` read back); the fallback,
refusals and the implicit integrator take the general Python path
(:meth:`DeformableBody._general_step`), which applies the same rules.
``monitoring_seconds`` / ``step_seconds`` (and :attr:`DeformableBody.monitoring_fraction`)
accumulate the monitoring time the step kernel measures itself (explicit_step
.OUT_MONITOR_SECONDS; the general path: its wall time minus the integration) and the step's
wall time.
"""

import math
from time import perf_counter
from typing import Optional

from dftc_ros.core.errors import DftcError
from dftc_ros.core.physics.explicit_step import (  # noqa: F401 (ENERGY_WINDOW re-exported)
    ATTEMPT_FIELDS, ENERGY_WINDOW, ExplicitStepBuffers, OUT_ATTEMPT, OUT_BAD_ROW,
    OUTCOME_BAD_EXTERNAL, OUTCOME_RECOVERED,
    PROBLEM_ENERGY_GREW, PROBLEM_ENERGY_NOT_FINITE, PROBLEM_WINDOW_GREW, ROW_CONSTANT,
    ROW_GRAVITY_FORCE,
    ROW_GROUND_DAMPING, ROW_GROUND_STIFFNESS, ROW_IMPULSE, ROW_INTERNAL, ROW_INV_MASS, ROW_MASS,
    ROW_MODE, ROW_PUSH)
from dftc_ros.core.physics.fem import (elastic_parameters, ElementHealth, lumped_masses,
                                       prepare_tets, REAL_DTYPE, rest_spectrum)
from dftc_ros.core.physics.general_step import GeneralStepping
from dftc_ros.core.physics.ground import GroundPlane, vertex_ground_parameters
from dftc_ros.core.physics.health import VERTEX_FIELDS
from dftc_ros.core.physics.integrators import (EXPLICIT_INTEGRATORS, finish_run, ForceModel,
                                               HEALTH_AGE, INTEGRATORS, make_integrator,
                                               SPECTRUM_OMEGA_SQ, STATS_SIZE, STATUS_TEXT)
from dftc_ros.core.physics.material import Material
from dftc_ros.core.physics.step_limit import cached_step_limit, planned_omega_squared
from dftc_ros.core.physics.step_report import (  # noqa: F401 (OUTCOMES re-exported)
    ENERGY_NOTICE, EnergyTerms, finite_vectors, index_array, OUTCOMES, StepReport)
from dftc_ros.core.physics.step_state import (bound_step_call, ExplicitReporting,
                                              ExplicitState, RESULT_KERNEL_SECONDS,
                                              step_explicit_state)
import numpy as np

#: Largest fraction of its stable step the symplectic leapfrog plans with (DeformableBody._limit).
SYMPLECTIC_ACCURACY = 0.2

#: Default share of the predicted stable substep the explicit integrators use. The prediction
#: is tight, not conservative: the exact rest spectrum (lumped masses) times the stiffening
#: of the worst element, with the exact RK4 / leapfrog limit of the damped mode. RK4 at
#: 1.0 / 1.05 / 1.1 / 1.2 times it on the bunny-5000 and dragon-5000 coarse models: stable /
#: slow growth / growth / blow-up. 0.9 keeps a 10 % margin (it was 0.8: the dragon needed
#: 3 substeps per 1 ms step for 2.05 of them, now 2).
DEFAULT_SAFETY = 0.9

#: Poisson ratio from which a warning about volumetric locking of linear tets is given.
LOCKING_POISSON = 0.45


def _bound_flags(flags) -> bool:
    """Say whether an array with these flags has the layout of the bound call's forces."""
    return flags.c_contiguous and flags.writeable and flags.aligned


_PROBLEM_TEXT = dict(STATUS_TEXT)
_PROBLEM_TEXT[PROBLEM_ENERGY_NOT_FINITE] = 'energy became non-finite'


class DeformableBody(GeneralStepping, ExplicitReporting):
    """A coarse tetrahedral FEM body (O'Brien & Hodgins elements) with one integrator.

    rest_positions: (M, 3) float64, metres. tets: (T, 4) vertex indices. material: Material.
    integrator: 'rk4' | 'symplectic' | 'implicit'. gravity: (3,) m/s^2.
    ground: None or a ground.GroundPlane (anything with height, stiffness, damping).
    fixed: vertex indices held at their initial positions with zero velocity.
    positions, velocities: initial state (M, 3), metres and m/s (default: rest, zero).
    safety: fraction of the predicted stable step used by the explicit integrators.
    max_substeps: most substeps the planned integrator may take per step before the step is
    adapted. fallback: integrator used when adapting or after failed attempts (None: refuse).
    implicit_max_dt: largest substep of the implicit integrator, s (default: the whole step).
    energy_tolerance: allowed energy growth per step, as a fraction of the energy scale.
    max_stretch: no vertex may get farther than this many body radii from the centre.
    inversion_stiffness, inversion_threshold: fem.elastic_parameters.
    name: used in messages.
    """

    def __init__(self, rest_positions, tets, material: Material, integrator: str = 'rk4',
                 gravity=(0.0, 0.0, -9.81), ground=None, fixed=None, positions=None,
                 velocities=None, safety: float = DEFAULT_SAFETY, max_substeps: int = 1000,
                 fallback: Optional[str] = 'implicit', implicit_max_dt: Optional[float] = None,
                 energy_tolerance: float = 0.25, max_stretch: float = 10.0,
                 inversion_stiffness: Optional[float] = None,
                 inversion_threshold: float = 0.6, name: str = 'deformable'):
        if integrator not in INTEGRATORS:
            raise DftcError(f'{name}: integrator {integrator!r}; expected one of '
                            f'{", ".join(INTEGRATORS)}')
        if fallback is not None and fallback not in INTEGRATORS:
            raise DftcError(f'{name}: fallback {fallback!r}; expected None or one of '
                            f'{", ".join(INTEGRATORS)}')
        if not (0.0 < safety <= 1.0):
            raise DftcError(f'{name}: safety {safety!r}; expected 0 < safety <= 1')
        if int(max_substeps) < 1:
            raise DftcError(f'{name}: max_substeps {max_substeps!r}; expected >= 1')
        if implicit_max_dt is not None and not (implicit_max_dt > 0.0):
            raise DftcError(f'{name}: implicit_max_dt {implicit_max_dt!r}; expected > 0 s')
        self.name = name
        self.material = material
        self.geometry = prepare_tets(rest_positions, tets, name)
        self.rest_positions = np.array(rest_positions, dtype=REAL_DTYPE)
        self.vertex_count = self.rest_positions.shape[0]
        self.params = elastic_parameters(material, inversion_stiffness, inversion_threshold)
        self._buffers = ExplicitStepBuffers(self.vertex_count)
        rows = self._buffers.vertex_rows
        vectors = self._buffers.vector_rows
        self.masses = rows[ROW_MASS]
        self.masses[:] = lumped_masses(self.geometry, material.density, self.vertex_count)
        self.total_mass = float(self.masses.sum())
        self.rest_omega_squared, self.rest_damping_rate = rest_spectrum(
            self.rest_positions, self.geometry, self.masses, self.params)
        self.gravity = finite_vectors(gravity, (3,), f'{name}: gravity')
        self._gravity_norm = float(np.linalg.norm(self.gravity))
        self.ground = GroundPlane.coerce(ground)
        self.warnings = []
        if material.poisson_ratio >= LOCKING_POISSON:
            self.warnings.append(
                f'{name}: poisson_ratio {material.poisson_ratio:g} >= {LOCKING_POISSON:g}: '
                'linear tetrahedra lock when nearly incompressible (a cantilever deflects '
                'only 0.02-0.3 of theory at 0.49-0.499); use nu <= 0.45 or expect a body '
                'much stiffer than the material')
        self._ground_stiffness = rows[ROW_GROUND_STIFFNESS]
        self._ground_damping = rows[ROW_GROUND_DAMPING]
        if self.ground is not None:
            self._ground_stiffness[:], self._ground_damping[:] = vertex_ground_parameters(
                self.ground, self.rest_positions, self.geometry.tets, self.masses,
                math.sqrt(self.rest_omega_squared))
        self.integrator_name = integrator
        self.fallback = fallback
        self.safety = float(safety)
        self.max_substeps = int(max_substeps)
        self.implicit_max_dt = implicit_max_dt
        self.energy_tolerance = float(energy_tolerance)
        self.max_stretch = float(max_stretch)
        self._integrators = {}
        centre = self.rest_positions.mean(axis=0)
        self.rest_radius = float(np.max(np.linalg.norm(self.rest_positions - centre, axis=1)))
        self._energy_floor = 0.5 * material.youngs_modulus * float(
            self.geometry.rest_volumes.sum()) * 1e-8
        count = self.vertex_count
        self._initial_positions = (self.rest_positions.copy() if positions is None else
                                   finite_vectors(positions, (count, 3),
                                                  f'{name}: positions').copy())
        self._initial_velocities = (np.zeros((count, 3)) if velocities is None else
                                    finite_vectors(velocities, (count, 3),
                                                   f'{name}: velocities').copy())
        self.fixed = (np.zeros(0, dtype=np.int64) if fixed is None else
                      np.unique(index_array(fixed, count, f'{name}: fixed')))
        self._no_forces = np.zeros((count, 3))
        self._real_dtype = self._no_forces.dtype
        self._internal = vectors[ROW_INTERNAL]
        self._stats = np.zeros(STATS_SIZE)
        self._vertex_stats = np.zeros(len(VERTEX_FIELDS))
        self._impulses = rows[ROW_IMPULSE]
        self._push = rows[ROW_PUSH]
        self._inv_masses = rows[ROW_INV_MASS]
        self._constant = vectors[ROW_CONSTANT]
        self._gravity_forces = vectors[ROW_GRAVITY_FORCE]
        self._gravity_forces[:] = self.masses[:, None] * self.gravity
        self._model = None
        #: The bound explicit step (prepare_step): step_state.ExplicitState, and
        #: step_explicit_state compiled for it and forces of the type of self._no_forces.
        self._state = None
        self._call = None
        self._vector_shape = self._no_forces.shape
        #: Total wall time of step() and the part of it spent monitoring, s.
        self.step_seconds = 0.0
        self.monitoring_seconds = 0.0
        self._batched_seconds = None
        self.reset()

    # --- state ---------------------------------------------------------------------------

    def reset(self) -> None:
        """Return to the initial positions and velocities; only ``fixed`` stays driven."""
        self._x = self._initial_positions.copy()
        self._v = self._initial_velocities.copy()
        self._driven = np.zeros(self.vertex_count, dtype=bool)
        self._driven[self.fixed] = True
        self._v[self.fixed] = 0.0
        self._buffers.history_clear()
        self.time = 0.0
        self._monitor_valid = False
        self._model = None
        self._state = None
        self._push[:] = 0.0

    @property
    def positions(self) -> np.ndarray:
        """(M, 3) float64 current vertex positions, metres (read-only view)."""
        view = self._x.view()
        view.flags.writeable = False
        return view

    @property
    def velocities(self) -> np.ndarray:
        """(M, 3) float64 current vertex velocities, m/s (read-only view)."""
        view = self._v.view()
        view.flags.writeable = False
        return view

    def state_copies(self):
        """Return copies of the positions and velocities ((M, 3) float64, m and m/s)."""
        return self._x.copy(), self._v.copy()

    @property
    def driven(self) -> np.ndarray:
        """(D,) int64 indices of the fixed and prescribed vertices."""
        return np.flatnonzero(self._driven)

    def set_state(self, positions=None, velocities=None) -> None:
        """Overwrite positions and/or velocities ((M, 3), metres, m/s), e.g. a teleport."""
        count = self.vertex_count
        if positions is not None:
            self._x = finite_vectors(positions, (count, 3), f'{self.name}: positions').copy()
        if velocities is not None:
            self._v = finite_vectors(velocities, (count, 3), f'{self.name}: velocities').copy()
        self._buffers.history_clear()
        self._monitor_valid = False
        self._model = None
        self._state = None
        self._push[:] = 0.0

    def set_prescribed(self, indices, positions, velocities=None) -> None:
        """Drive vertices: place them at ``positions`` ((k, 3) m) moving at ``velocities``.

        velocities: (k, 3) m/s, default zero. Driven vertices keep that velocity during the
        following steps (x += v dt) until set again or released.
        """
        ids = index_array(indices, self.vertex_count, f'{self.name}: prescribed indices')
        pos = finite_vectors(positions, (ids.size, 3), f'{self.name}: prescribed positions')
        vel = (np.zeros((ids.size, 3)) if velocities is None else
               finite_vectors(velocities, (ids.size, 3),
                              f'{self.name}: prescribed velocities'))
        self._x[ids] = pos
        self._v[ids] = vel
        self._driven[ids] = True
        self._buffers.history_clear()
        self._monitor_valid = False
        self._model = None
        self._state = None
        self._push[:] = 0.0

    def release_prescribed(self, indices=None) -> None:
        """Stop driving ``indices`` (default: every prescribed vertex except ``fixed``)."""
        if indices is None:
            self._driven[:] = False
            self._driven[self.fixed] = True
        else:
            self._driven[index_array(indices, self.vertex_count,
                                     f'{self.name}: released indices')] = False
        self._buffers.history_clear()
        self._model = None
        self._state = None

    # --- diagnostics ---------------------------------------------------------------------

    def _ensure_monitor(self) -> None:
        """Make the cached tet forces, energy and health describe the current state.

        They are written by the last successful step's end-of-run evaluation (fused into a
        force evaluation the next step reuses); only after set_state, set_prescribed or
        reset does this run an evaluation of its own.
        """
        if not self._monitor_valid:
            self._stats[HEALTH_AGE] = -1.0
            finish_run(self._x, self._v, self._force_model())
            self._monitor_valid = True

    def _ground_normal(self):
        return self.ground.normal_array() if self.ground is not None else \
            np.array([0.0, 0.0, 1.0])

    def _cached_energy(self) -> EnergyTerms:
        kinetic, gravity, ground = self._vertex_stats[:3].tolist()
        elastic = self._stats[0].item()
        return EnergyTerms(kinetic, elastic, gravity, ground,
                           kinetic + elastic + gravity + ground)

    def _cached_health(self) -> ElementHealth:
        st = self._stats.tolist()
        return ElementHealth(st[1], int(st[2]), st[3], st[4], st[5], st[6],
                             st[SPECTRUM_OMEGA_SQ])

    def energy(self) -> EnergyTerms:
        """Return the EnergyTerms (J) of the current state."""
        self._ensure_monitor()
        return self._cached_energy()

    def health(self) -> ElementHealth:
        """Return fem.ElementHealth of the current state (bounds recomputed if not fresh)."""
        self._ensure_monitor()
        if self._stats[HEALTH_AGE] != 0.0:
            self._stats[HEALTH_AGE] = -1.0
            finish_run(self._x, self._v, self._force_model())
        return self._cached_health()

    @property
    def ground_stiffness(self) -> np.ndarray:
        """(M,) float64 N/m: the ground spring of each vertex (ground.vertex_ground_parameters)."""
        return self._ground_stiffness.copy()

    @property
    def monitoring_fraction(self) -> float:
        """Share of the wall time of all steps so far spent monitoring (0 before a step)."""
        return self.monitoring_seconds / self.step_seconds if self.step_seconds > 0 else 0.0

    def stable_time_step(self, extra_stiffness: float = 0.0, extra_damping: float = 0.0,
                         integrator: Optional[str] = None) -> float:
        """Return the predicted stable step (s) of an explicit integrator at the current state.

        extra_stiffness: N/m, stiffest explicit penalty spring acting on one vertex (e.g. the
        inter-object contact stiffness: those forces come in constant over a step, so the
        caller's cycle must respect this limit). extra_damping: N s/m of that contact. The
        ground is implicit and not counted. integrator: default the configured one;
        'implicit' returns inf. Includes ``safety``.
        """
        name = integrator or self.integrator_name
        if name == 'implicit':
            return math.inf
        health = self.health()
        return self.safety * self._limit(name, health, extra_stiffness, extra_damping)

    def _limit(self, name, health, extra_stiffness=0.0, extra_damping=0.0) -> float:
        self._force_model()
        if not self._any_free:
            return math.inf
        m_min = self._m_min
        stiffness = float(extra_stiffness)
        damping = float(extra_damping)
        # Exact rest spectrum scaled by the worst element's stiffening, capped by the
        # rigorous (looser) element bound and the top-mode estimate (step_limit).
        omega_sq = planned_omega_squared(
            health.omega_squared_bound, health.stiffness_factor, self.rest_omega_squared,
            health.omega_squared_estimate) + stiffness / m_min
        rate = min(health.damping_rate_bound,
                   self.rest_damping_rate * health.stretch_factor) + damping / m_min
        limit = cached_step_limit(name, math.sqrt(omega_sq), rate)
        if name == 'symplectic':
            # stable is not enough: near its limit the symplectic scheme pumps energy into
            # a strongly deformed body (cube from 50 % compression, five split: leapfrog
            # +37 % at the limit, +7 % at 0.4, +0.7 % at 0.2; the former first-order
            # symplectic Euler +71 % at 0.4), so it plans on SYMPLECTIC_ACCURACY of it
            limit *= SYMPLECTIC_ACCURACY / max(self.safety, SYMPLECTIC_ACCURACY)
        return limit

    # --- stepping ------------------------------------------------------------------------

    def _integrator(self, name):
        if name not in self._integrators:
            self._integrators[name] = make_integrator(name, self.geometry, self.masses)
        return self._integrators[name]

    def _force_model(self) -> ForceModel:
        """Return the ForceModel; rebuilt only when the driven set changes.

        Its constant forces are self._constant, written in place by step().
        """
        if self._model is not None:
            return self._model
        inv_masses = self._inv_masses
        inv_masses[:] = np.where(self._driven, 0.0, 1.0 / self.masses)
        ground = self.ground
        p = self.params
        self._model = ForceModel(
            self.geometry.tets, self.geometry.inv_rest_edges, self.geometry.rest_volumes,
            p.lame_lambda, p.lame_mu, p.damping_phi, p.damping_psi, p.inversion_stiffness,
            p.inversion_threshold, p.damped, inv_masses, self._constant,
            ground is not None, self._ground_normal(),
            float(ground.height) if ground is not None else 0.0,
            self._ground_stiffness, self._ground_damping,
            np.flatnonzero(self._driven).astype(np.int32), self.geometry.gradient_norms,
            float(self.material.density), self._internal, self._stats, self._impulses,
            self.masses, self.gravity, self._vertex_stats, self._push,
            mode_rows=self._buffers.vector_rows[ROW_MODE:] if self.explicit
            else ForceModel._field_defaults['mode_rows'])
        free = ~self._driven
        self._any_free = bool(free.any())
        self._m_min = float(self.masses[free].min()) if free.any() else float(
            self.masses.min())
        if self.integrator_name in EXPLICIT_INTEGRATORS:
            symplectic = self.integrator_name == 'symplectic'
            self._buffers.write_settings(
                self.integrator_name, self.safety,
                SYMPLECTIC_ACCURACY / max(self.safety, SYMPLECTIC_ACCURACY) if symplectic
                else 1.0, self.max_substeps, self.energy_tolerance, self._m_min,
                self._any_free, self.rest_omega_squared, self.rest_damping_rate,
                self.total_mass, self.gravity, self.rest_radius, self.max_stretch,
                self._energy_floor, p, float(self.material.density), ground is not None,
                self._model.ground_height, self._model.ground_normal)
            self._buffers.bind(self._x, self._v, self.geometry, self._model.driven_ids,
                               self._stats, self._vertex_stats)
        return self._model

    def step(self, dt: float, external_forces: Optional[np.ndarray] = None) -> StepReport:
        """Advance the body by ``dt`` seconds and return a StepReport.

        external_forces: (M, 3) float64 N per coarse vertex, constant over the step (contact
        forces); ignored on driven vertices. A non-finite dt or force raises DftcError.

        Monitoring is fused: the energy, element health and stable-step bounds of the end
        state come from one monitored tet-force evaluation whose forces are the first stage
        of the next step, and one pass over the vertices. The step's monitoring time is its
        wall time minus the integrator runs, with the end evaluation credited at the cost of
        one plain force evaluation of the run (the stage it saves the next step); the
        kernel path times it inside the kernel (explicit_step.OUT_MONITOR_SECONDS), so the
        Python around the call is step time, not monitoring.
        """
        began = perf_counter()
        dt = float(dt)
        if not (0.0 < dt < math.inf):
            raise DftcError(f'{self.name}: step dt={dt!r}; expected a finite dt > 0 s')
        state = self._state
        if state is None:
            state = self.prepare_step()
            if state is None:
                external = self._external(external_forces)
                return self._general_step(began, dt, external, external_forces is not None,
                                          None)
        call = self._call
        if external_forces is None:
            external = self._no_forces
        else:
            external = external_forces
            if not (type(external) is np.ndarray and external.dtype is self._real_dtype
                    and external.shape == self._vector_shape and _bound_flags(external.flags)):
                # not the array type the bound call was compiled for: convert, dispatch
                external = self._external(external_forces)
                call = step_explicit_state
        result, energy = call(state, external, dt)
        return self._explicit_result(began, dt, result, energy, external,
                                     external_forces is not None)

    # --- stepping with other bodies (batch_step.step_bodies) ------------------------------

    @property
    def explicit(self) -> bool:
        """Say whether the configured integrator is rk4 or symplectic (one kernel call a step)."""
        return self.integrator_name in EXPLICIT_INTEGRATORS

    def prepare_step(self) -> Optional[ExplicitState]:
        """Make the step kernel's arguments and the start-state monitoring current.

        Returns the bound ExplicitState of the explicit step, or None when the step takes
        the general path (the implicit integrator).
        """
        if self._model is None:
            self._force_model()
        if not self._monitor_valid:
            self._ensure_monitor()
        if self._state is None:
            arguments = self._buffers.arguments
            if arguments is not None:
                self._state = ExplicitState(*arguments)
                self._call = bound_step_call(self._state, self._no_forces)
        return self._state

    def __getstate__(self):
        """Return the attributes to copy or pickle, without the bound numba state."""
        attributes = self.__dict__.copy()
        attributes['_state'] = None  # rebound from the copy's own buffers at its first step
        attributes['_call'] = None
        return attributes

    @property
    def kernel_arguments(self):
        """Return explicit_step's arguments before ``external, dt`` (after prepare_step)."""
        return self._buffers.arguments

    def batch_external(self, external_forces) -> np.ndarray:
        """Return the external forces copied into this body's own (M, 3) buffer."""
        buffer = self._buffers.external
        if external_forces is None:
            buffer[:] = 0.0
            return buffer
        array = np.asarray(external_forces, dtype=REAL_DTYPE)
        if array.shape != buffer.shape:
            raise DftcError(f'{self.name}: external_forces: shape {array.shape}; expected '
                            f'{buffer.shape}')
        np.copyto(buffer, array)
        return buffer

    def finish_batched_step(self, share, dt, external, has_external, returned) -> StepReport:
        """Return the report of a step run by batch_step.

        share: its Python seconds; returned: what step_explicit_state returned.
        """
        self._batched_seconds = share
        began = perf_counter()
        result, energy = returned
        if result[0] > OUTCOME_RECOVERED:  # the Python path times from its start
            began -= share + result[RESULT_KERNEL_SECONDS]
        try:
            return self._explicit_result(began, float(dt), result, energy, external,
                                         has_external)
        finally:
            self._batched_seconds = None

    def _external(self, external_forces) -> np.ndarray:
        """Return the external forces as a C-contiguous (M, 3) float64 array (zeros: None).

        Finite values are checked by the step kernel (explicit path) or here (the others).
        """
        if external_forces is None:
            return self._no_forces
        if (type(external_forces) is np.ndarray and external_forces.dtype is self._real_dtype
                and external_forces.shape == self._no_forces.shape
                and external_forces.flags.c_contiguous):
            if self._buffers.arguments is None and not np.isfinite(external_forces).all():
                finite_vectors(external_forces, external_forces.shape,
                               f'{self.name}: external_forces')
            return external_forces
        return finite_vectors(external_forces, (self.vertex_count, 3),
                              f'{self.name}: external_forces')

    def _explicit_outcome(self, began, dt, external, has_external) -> StepReport:
        """Continue a step the kernel did not accept: bad forces, or the fallback in Python."""
        out = self._buffers.out
        code = out[0]
        if code == OUTCOME_BAD_EXTERNAL:
            row = int(out[OUT_BAD_ROW])
            raise DftcError(f'{self.name}: external_forces: row {row} is not finite '
                            f'({external[row].tolist()})')
        return self._general_step(began, dt, external, has_external, out)

    def _attempt_event(self, out, attempt, dt, history_length) -> str:
        """Return the event text of the kernel's failed attempt ``attempt`` (0 or 1)."""
        base = OUT_ATTEMPT + attempt * ATTEMPT_FIELDS
        problem, done, substeps, growth, window_growth = out[base:base + 5].tolist()
        problem = int(problem)
        if problem == PROBLEM_ENERGY_GREW:
            text = (f'energy grew by {growth:.3g} of its scale '
                    f'(tolerance {self.energy_tolerance:.3g})')
        elif problem == PROBLEM_WINDOW_GREW:
            text = (f'energy grew by {window_growth:.3g} of its scale over the '
                    f'last {int(history_length)} steps')
        elif problem == PROBLEM_ENERGY_NOT_FINITE:
            text = _PROBLEM_TEXT[problem]
        else:
            text = f'{_PROBLEM_TEXT[problem]} at substep {int(done)}'
        return (f'attempt {attempt + 1} ({self.integrator_name}, {int(substeps)} x '
                f'{dt / substeps:.3g} s): {text}; state restored')
