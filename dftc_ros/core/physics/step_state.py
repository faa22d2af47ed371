"""One body's explicit step as a call with three arguments: its bound state, forces and dt.

explicit_step.explicit_step takes 19 arguments; numba unboxes each array argument at every
call (~0.1 us apiece, the call ~1.3-2 us in all), and the body then read its result out of
three arrays with ``tolist`` (~0.3 us each). :class:`ExplicitState` holds the 17 arrays of a
body's explicit step (ExplicitStepBuffers.arguments, in explicit_step's order) in one numba
structref, built once when the body binds its buffers, so :func:`step_explicit_state`
unboxes one reference, runs explicit_step and returns what the step report needs as two
tuples: :data:`RESULT_FIELDS` and the end-state energy terms (kinetic, elastic, gravity,
ground, total; J, the sums in the order of step_report.EnergyTerms).

:func:`bound_step_call` returns the compiled entry point of that call for one state (no type
dispatch at each call). A structref is not copied with its owner (copy.deepcopy, pickle):
the body drops it from its state and binds again (DeformableBody.__getstate__).
"""

import inspect
from time import perf_counter

from dftc_ros.core.physics.explicit_step import (explicit_step, OUT_ATTEMPTS, OUT_GROUND_FORCE,
                                                 OUT_GROWTH, OUT_HISTORY_LENGTH,
                                                 OUT_KERNEL_SECONDS, OUT_MONITOR_SECONDS,
                                                 OUT_OUTCOME,
                                                 OUT_STABLE_DT, OUT_SUBSTEPS,
                                                 OUTCOME_OK, OUTCOME_RECOVERED)
from dftc_ros.core.physics.step_report import ENERGY_NOTICE, EnergyTerms, StepReport
from numba import njit, typeof, types
from numba.experimental import structref

#: explicit_step's arguments held by the state: all but the last two (external, dt).
STATE_FIELDS = ('x', 'v', 'tets', 'inv_rest_edges', 'rest_volumes', 'gradient_norms',
                'driven_ids', 'vertex_rows', 'vector_rows', 'stats', 'vertex_stats',
                'saved_stats', 'settings', 'history', 'history_state', 'table', 'out')

#: What step_explicit_state returns first, in order (the kernel's ``out`` and the end state's
#: health; the first nine are explicit_step's OUT_* of the same names).
RESULT_FIELDS = ('outcome', 'attempts', 'substeps', 'stable_dt', 'energy_growth',
                 'ground_force', 'monitoring_seconds', 'history_length', 'kernel_seconds',
                 'min_volume_ratio', 'inverted_count', 'max_speed')

#: Index of the kernel's wall time in RESULT_FIELDS.
RESULT_KERNEL_SECONDS = RESULT_FIELDS.index('kernel_seconds')

#: Builds a NamedTuple from a tuple of its fields without the Python-level __new__ (the
#: report of an accepted kernel step: ~0.5 us less per step).
_new_report = tuple.__new__

_PARAMETERS = tuple(inspect.signature(explicit_step.py_func).parameters)
if _PARAMETERS != STATE_FIELDS + ('external', 'dt'):
    raise ImportError('step_state: explicit_step takes (' + ', '.join(_PARAMETERS) + '); '
                      'STATE_FIELDS expects (' + ', '.join(STATE_FIELDS) + ', external, dt)')


@structref.register
class ExplicitStateType(types.StructRef):
    """The numba type of an ExplicitState (its fields' types fixed when it is built)."""

    def preprocess_fields(self, fields):
        """Keep the fields' own (non-literal) types."""
        return tuple((name, types.unliteral(kind)) for name, kind in fields)


class ExplicitState(structref.StructRefProxy):
    """The bound arrays of one body's explicit step (STATE_FIELDS, explicit_step's order)."""

    def __new__(cls, *arguments):
        """Build from explicit_step's arguments before ``external, dt`` (17 arrays)."""
        return _new_state(*arguments)


structref.define_proxy(ExplicitState, ExplicitStateType, list(STATE_FIELDS))


@njit(cache=True)
def _new_state(x, v, tets, inv_rest_edges, rest_volumes, gradient_norms, driven_ids,
               vertex_rows, vector_rows, stats, vertex_stats, saved_stats, settings, history,
               history_state, table, out):
    return ExplicitState(x, v, tets, inv_rest_edges, rest_volumes, gradient_norms, driven_ids,
                         vertex_rows, vector_rows, stats, vertex_stats, saved_stats, settings,
                         history, history_state, table, out)


@njit(cache=True, nogil=True)
def step_explicit_state(state, external, dt):
    """Run explicit_step on ``state`` with ``external`` ((M, 3) N) over ``dt`` s.

    Returns (RESULT_FIELDS, (kinetic, elastic, gravity, ground, total)). The second tuple
    and the health fields describe the end state only when the step was accepted (outcome
    OK or RECOVERED); otherwise read ``state``'s ``out`` (DeformableBody._explicit_outcome).
    """
    explicit_step(state.x, state.v, state.tets, state.inv_rest_edges, state.rest_volumes,
                  state.gradient_norms, state.driven_ids, state.vertex_rows, state.vector_rows,
                  state.stats, state.vertex_stats, state.saved_stats, state.settings,
                  state.history, state.history_state, state.table, state.out, external, dt)
    out = state.out
    stats = state.stats
    vertex = state.vertex_stats
    kinetic = vertex[0]
    elastic = stats[0]
    gravity = vertex[1]
    ground = vertex[2]
    return ((int(out[OUT_OUTCOME]), int(out[OUT_ATTEMPTS]), int(out[OUT_SUBSTEPS]),
             out[OUT_STABLE_DT], out[OUT_GROWTH], out[OUT_GROUND_FORCE],
             out[OUT_MONITOR_SECONDS], int(out[OUT_HISTORY_LENGTH]),
             out[OUT_KERNEL_SECONDS], stats[1], int(stats[2]), vertex[3]),
            (kinetic, elastic, gravity, ground, kinetic + elastic + gravity + ground))


def bound_step_call(state: ExplicitState, forces):
    """Return step_explicit_state compiled for ``state`` and forces of the type of ``forces``.

    The compiled entry point skips the dispatcher's type resolution of every call (~0.6 us
    for a structref). It takes no other argument types: the caller passes exactly ``state``,
    arrays typed as ``forces`` (float64, 2-d, C-contiguous, writeable, aligned) and a float.
    """
    return step_explicit_state.compile((typeof(state), typeof(forces), types.float64))


class ExplicitReporting:
    """Mixin of deformable.DeformableBody: the report of a step from the returned tuples."""

    def _explicit_result(self, began, dt, result, energy, external, has_external) -> StepReport:
        """Return the StepReport of an explicit step (result, energy: step_explicit_state's).

        An accepted step's report is built from the returned tuples; the others continue
        in _explicit_outcome.
        """
        (code, attempts, substeps, stable, growth, ground_force, monitoring, history_length,
         kernel_seconds, min_ratio, inverted, speed) = result
        if code > OUTCOME_RECOVERED:
            return self._explicit_outcome(began, dt, external, has_external)
        events = ()
        if attempts > 1 or growth > ENERGY_NOTICE:
            events = self._accepted_events(dt, attempts, growth, history_length)
        self.time += dt
        if self._batched_seconds is None:
            wall = perf_counter() - began
        else:
            # stepped concurrently with other bodies: this body's share is its own kernel
            # time plus its share of the Python before the kernels and its report (here)
            wall = kernel_seconds + self._batched_seconds + (perf_counter() - began)
            self._batched_seconds = None
        # the monitoring the kernel timed itself (explicit_step.OUT_MONITOR_SECONDS); the
        # Python around the kernel (the call, the report) is step time, not monitoring
        if monitoring > wall:
            monitoring = wall
        self.step_seconds += wall
        self.monitoring_seconds += monitoring
        return _new_report(StepReport, (
            True, 'ok' if code == OUTCOME_OK else 'recovered', dt, self.integrator_name,
            substeps, stable, _new_report(EnergyTerms, energy), growth, min_ratio, inverted,
            speed, attempts, events, ground_force, monitoring / wall if wall > 0.0 else 0.0))

    def _accepted_events(self, dt, attempts, growth, history_length):
        """Return the events of an accepted kernel step that was retried or gained energy."""
        events = []
        if attempts > 1:
            events.append(self._attempt_event(self._buffers.out, 0, dt, history_length))
        if growth > ENERGY_NOTICE:
            events.append(f'energy grew by {growth:.3g} of its scale (not dissipated; '
                          f'tolerance {self.energy_tolerance:.3g})')
        return tuple(events)
