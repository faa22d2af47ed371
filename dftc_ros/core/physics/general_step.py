"""The general Python path of DeformableBody.step: implicit integrator, fallback, refusals.

deformable.DeformableBody inherits :class:`GeneralStepping`. The explicit integrators run
their planned attempts in one kernel call (explicit_step.explicit_step); this path plans and
runs everything else with the same rules (module docstring of deformable.py): the plan
(stable substep, max_substeps, the fallback), the blow-up bounds of the step start, the
sequence of attempts, the energy balance of each and the report. After a kernel call that
ended in OUTCOME_EXPLICIT_FAILED it continues with the fallback attempts.
"""

import math
import time

from dftc_ros.core.physics.explicit_step import (OUT_INTEGRATION_SECONDS,
                                                 OUTCOME_EXPLICIT_FAILED, SET_PLAN_FACTOR)
from dftc_ros.core.physics.integrators import (Bounds, HEALTH_AGE, SPECTRUM_IDLE, STATUS_OK,
                                               STATUS_TEXT)
from dftc_ros.core.physics.step_limit import estimate_idle, INTEGRATOR_CODES
from dftc_ros.core.physics.step_report import ENERGY_NOTICE, EnergyTerms, StepReport
import numpy as np


class GeneralStepping:
    """Mixin of DeformableBody: the Python step path (see the module docstring)."""

    def _bounds(self, dt, external_max, energy: EnergyTerms) -> Bounds:
        m_min = self._m_min
        speed = float(self._vertex_stats[3])
        force = external_max
        g = self._gravity_norm
        available = energy.kinetic + energy.elastic + energy.ground \
            + self.total_mass * g * (self.rest_radius + speed * dt + g * dt * dt) \
            + force * (speed * dt + force / m_min * dt * dt) + self._energy_floor
        speed_limit = 10.0 * (speed + g * dt + force / m_min * dt
                              + math.sqrt(2.0 * available / m_min))
        centre = self._vertex_stats[4:7].copy()
        radius = float(self._vertex_stats[7])
        radius_limit = self.max_stretch * max(self.rest_radius, radius) \
            + 2.0 * (speed * dt + 0.5 * g * dt * dt + force / m_min * dt * dt)
        return Bounds(speed_limit, centre, radius_limit)

    def _implicit_substeps(self, dt):
        """Return the substeps of the implicit integrator (from implicit_max_dt)."""
        if self.implicit_max_dt is None:
            return 1
        return max(1, math.ceil(dt / self.implicit_max_dt - 1e-9))

    def _plan(self, dt, health):
        """Return (integrator, substeps, stable_dt, events) for the first attempt."""
        name = self.integrator_name
        events = []
        if name == 'implicit':
            return name, self._implicit_substeps(dt), math.inf, events
        stable = self.safety * self._limit(name, health)
        if self._any_free:  # as the kernel's plan: is a top-mode estimate of use?
            self._stats[SPECTRUM_IDLE] = 1.0 if estimate_idle(
                INTEGRATOR_CODES[name], dt,
                self.safety * float(self._buffers.settings[SET_PLAN_FACTOR]),
                health.omega_squared_bound, health.stiffness_factor, self.rest_omega_squared,
                min(health.damping_rate_bound,
                    self.rest_damping_rate * health.stretch_factor),
                self._buffers.table) else 0.0
        substeps = max(1, math.ceil(dt / stable - 1e-9)) if math.isfinite(stable) else 1
        if substeps > self.max_substeps:
            events.append(f'{name} needs {substeps} substeps of {stable:.3g} s for '
                          f'dt={dt:.3g} s (max_substeps={self.max_substeps})')
            if self.fallback is None or self.fallback == name:
                return None, substeps, stable, events
            events.append(f'adapted: using {self.fallback} for this step')
            return self.fallback, self._fallback_substeps(dt, health), stable, events
        return name, substeps, stable, events

    def _fallback_substeps(self, dt, health):
        if self.fallback == 'implicit':
            return self._implicit_substeps(dt)
        stable = self.safety * self._limit(self.fallback, health)
        return max(1, math.ceil(dt / stable - 1e-9))

    def _general_step(self, began, dt, external, has_external, out) -> StepReport:
        """Step in Python: the implicit integrator, the fallback and refusals.

        out: None, or the ``out`` of an explicit_step call that did not accept the step
        (OUTCOME_NEEDS_FALLBACK: nothing was run; OUTCOME_EXPLICIT_FAILED: both explicit
        attempts failed and the state was restored: continue with the fallback).
        """
        model = self._force_model()
        history = self._buffers
        health = self._cached_health()
        start_energy = self._cached_energy()
        name, substeps, stable, events = self._plan(dt, health)
        if history.history_length() == 0:
            history.history_append(start_energy.total, 0.0)
        if name is None:
            return self._finish(began, 0.0, self._report(
                False, 'refused', dt, self.integrator_name, 0, stable, start_energy, 0.0,
                health, 0, events + ['refused: no fallback integrator'], 0.0))
        adapted = name != self.integrator_name
        attempts = 0
        run_seconds = 0.0
        skip = 0
        if out is not None and out[0] == OUTCOME_EXPLICIT_FAILED:
            attempts = skip = 2
            run_seconds = float(out[OUT_INTEGRATION_SECONDS])
            length = history.history_length()
            events += [self._attempt_event(out, k, dt, length) for k in range(2)]
        free = ~self._driven
        if not has_external:
            self._constant[:] = self._gravity_forces
            external_free = None
            external_max = 0.0
        else:
            np.add(external, self._gravity_forces, out=self._constant)
            external_free = np.where(free[:, None], external, 0.0)
            external_max = float(np.sqrt(np.max(np.einsum('ij,ij->i', external, external))))
        bounds = self._bounds(dt, external_max, start_energy)
        scale = max(start_energy.kinetic + start_energy.elastic + start_energy.ground
                    + self.total_mass * self._gravity_norm * self.rest_radius,
                    self._energy_floor)
        x0 = self._x.copy()
        v0 = self._v.copy()
        saved = (self._internal.copy(), self._stats.copy(), self._vertex_stats.copy(),
                 self._push.copy())
        work_total = history.history_work_total()
        for index, (attempt_name, attempt_substeps) in enumerate(
                self._attempts(name, substeps, dt, health)):
            if index < skip:
                continue
            attempts += 1
            integrator = self._integrator(attempt_name)
            sub_dt = dt / attempt_substeps
            self._impulses[:] = 0.0
            run_began = time.perf_counter()
            result = integrator.run(self._x, self._v, sub_dt, attempt_substeps, model, bounds,
                                    self.params, reuse=True)
            run_ended = time.perf_counter()
            run_seconds += run_ended - run_began
            label = f'attempt {attempts} ({attempt_name}, {attempt_substeps} x {sub_dt:.3g} s)'
            problem = None
            if result.status != STATUS_OK:
                problem = f'{STATUS_TEXT[result.status]} at substep {result.substeps}'
            else:
                # the end monitoring counts as monitoring beyond the plain force evaluation
                # it replaces in the next step (the reused first stage)
                monitor = result.monitor_seconds
                evaluations = attempt_substeps * (4 if attempt_name == 'rk4' else 1) - 1
                integration = run_ended - run_began - monitor
                run_seconds -= monitor - min(monitor, integration / max(evaluations, 1))
                end_energy = self._cached_energy()
                work = result.driven_work
                if external_free is not None:
                    work += float(np.sum(external_free * (self._x - x0)))
                growth = (end_energy.total - start_energy.total - work) / max(
                    scale, abs(work))
                window_energy, window_work = history.history_oldest()
                window_growth = (end_energy.total - window_energy
                                 - (work_total + work - window_work)) / max(
                                     scale, abs(work))
                if self._vertex_stats[8] == 0.0 or not math.isfinite(end_energy.total):
                    problem = 'energy became non-finite'
                elif growth > self.energy_tolerance:
                    problem = (f'energy grew by {growth:.3g} of its scale '
                               f'(tolerance {self.energy_tolerance:.3g})')
                elif window_growth > 4.0 * self.energy_tolerance:
                    problem = (f'energy grew by {window_growth:.3g} of its scale over the '
                               f'last {history.history_length()} steps')
            if problem is None:
                if growth > ENERGY_NOTICE:
                    events.append(f'energy grew by {growth:.3g} of its scale (not dissipated; '
                                  f'tolerance {self.energy_tolerance:.3g})')
                history.history_append(end_energy.total, work_total + work)
                self.time += dt
                outcome = 'recovered' if attempts > 1 else ('adapted' if adapted else 'ok')
                ground_force = float(self._impulses.sum()) / dt
                return self._finish(began, run_seconds, self._report(
                    True, outcome, dt, attempt_name, attempt_substeps, stable, end_energy,
                    growth, self._cached_health(), attempts, events, ground_force))
            events.append(f'{label}: {problem}; state restored')
            self._x[:] = x0
            self._v[:] = v0
            self._internal[:], self._stats[:], self._vertex_stats[:], self._push[:] = saved
            self._stats[HEALTH_AGE] = -1.0  # the retry ends with a full health pass
        events.append('refused: every attempt failed; state left at the step start')
        # the energy window restarts from this state: a window that grew too much would
        # otherwise refuse every later step of the unchanged state (the body frozen for good);
        # the next steps are judged on their own energy, and a real blow-up is caught again
        history.history_clear()
        return self._finish(began, run_seconds, self._report(
            False, 'refused', dt, name, 0, stable, start_energy, 0.0, health, attempts, events,
            0.0))

    def _finish(self, began, run_seconds, report: StepReport) -> StepReport:
        """Account the step's wall and monitoring time; return the report with its share."""
        wall = time.perf_counter() - began
        monitoring = max(wall - run_seconds, 0.0)
        self.step_seconds += wall
        self.monitoring_seconds += monitoring
        return StepReport(*report[:-1], monitoring / wall if wall > 0 else 0.0)

    def _attempts(self, name, substeps, dt, health):
        """Yield (integrator, substeps) of the first attempt and of the retries."""
        yield name, substeps
        if name != 'implicit':
            yield name, substeps * 4
        fallback = self.fallback
        if fallback is not None and fallback != name:
            base = self._fallback_substeps(dt, health)
            yield fallback, base
            yield fallback, base * 8
        elif name == 'implicit':
            yield name, substeps * 8
            yield name, substeps * 64

    def _report(self, ok, outcome, dt, integrator, substeps, stable, energy, growth, health,
                attempts, events, ground_force) -> StepReport:
        speed = float(self._vertex_stats[3])
        return StepReport(ok, outcome, dt, integrator, int(substeps), float(stable), energy,
                          float(growth), float(health.min_volume_ratio),
                          int(health.inverted_count), speed, int(attempts), tuple(events),
                          float(ground_force))
