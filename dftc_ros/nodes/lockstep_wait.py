"""How the physics node waits for its answers in lockstep: fast phases, resends, timeouts.

Mixed into :class:`~dftc_ros.nodes.physics_node.PhysicsNode`. In lockstep each step starts
from the answer it needs (``lockstep_lag`` 0: to the current state; 1, pipelined: to the
state before), taken from the answers' own wait set in fast phases
(:mod:`dftc_ros.nodes.fast_spin`). The loop streams are BEST_EFFORT: a state or an answer
can be lost, and in both modes the newest state goes out again after a silent
:meth:`LockstepWait._resend_interval_s` (the collision node answers a repeated state with
the answer it sent). A pipelined run's first step waits for the answer to the first state,
as lockstep does: before, it stepped at once and sent its second state too, both could go
out before the collision node's reader had matched (lost), and nothing was ever sent
again until ``lockstep_timeout`` ran out. A collision node silent for
``lockstep_timeout`` counts as lost (:meth:`LockstepWait._on_watchdog`).
"""

import time

from dftc_ros.nodes.fast_spin import OVERRUN_S, RESEND_S
from dftc_ros.nodes.node_support import take_pending


class LockstepWait:
    """Waiting for answers in lockstep (a mixin of the physics node)."""

    def _required_stamp(self) -> int:
        """Return the stamp (ns) of the state whose answer the next lockstep step needs.

        Lockstep over topics: the state ``lockstep_lag`` steps before the current one (a
        newer answer does too); direct calls (simulation) answer the current state. A
        pipelined run's first step waits for the answer to its first state as lockstep
        does (applied like any answer): only then do both directions of the loop stream
        carry messages, so no later state is sent while the collision node's reader may
        not have matched yet (lost, never answered). Negative: no answer needed.
        """
        lag = self.params['lockstep_lag'] if self._local is None else 0
        required = self._stamp_ns - lag * self._dt_ns
        if required < 0 and lag and self._stamp_ns == 0:
            return 0
        return required

    def _has_answer_for_step(self) -> bool:
        """Whether the answers the next lockstep step needs are held (_required_stamp)."""
        required = self._required_stamp()
        return required < 0 or self._answered(required)

    def _waits_for_answers(self) -> bool:
        """Whether steps start from collision answers (lockstep over topics, nothing lost)."""
        return (self.params['mode'] == 'lockstep' and bool(self._awaited)
                and self._local is None and not self._lost)

    def _on_connection_changed(self) -> None:
        """Send the first lockstep state once a collision node is there (it came or went)."""
        if self._waits_for_answers() and not self._state_out:
            self._advance()

    def _on_watchdog(self) -> None:
        """Notice a silent collision node (lockstep: the current state; else any answer)."""
        now = time.monotonic()
        timeout = self.params['lockstep_timeout']
        if self._local is not None or not self._awaited:
            self._watchdog.cancel()
            return
        if self.params['mode'] == 'lockstep' and not self._lost:
            if not self._state_out:
                self._advance()  # not connected yet: check again
                return
            if self._has_answer_for_step() or now - self._awaiting_since < 0.999 * timeout:
                return
            self.counters['lockstep_timeouts'] += 1
            if self._lose_silent_shards(now):
                self._advance()  # the live shards answered: step on without the silent ones
                return
            self._lose(f'no answer for the state at {self._stamp_ns * 1e-9:.6f} s within '
                       f'lockstep_timeout {timeout:g} s')
            self._advance()
        elif not self._lost and now - self._last_answer_wall >= 0.999 * timeout:
            self._lose(f'no answer for {now - self._last_answer_wall:.2f} s (lockstep_timeout '
                       f'{timeout:g} s)')

    def _lose(self, reason: str) -> None:
        """Count and log (once) a collision node that stopped answering; step on without it."""
        self._lost = True
        self._lost_since = time.monotonic()
        self.counters['collision_lost'] += 1
        self.get_logger().warning(f'collision node lost: {reason}; stepping on without '
                                  'contact forces until it answers again')
        self._set_timer_modes()

    def fast_phase(self, until: float) -> bool:
        """Lockstep over topics: take each answer as it arrives and step, until ``until``.

        Waits on the answers' own wait set (no executor round, see
        :mod:`dftc_ros.nodes.fast_spin`) and returns True after the first step that ends
        past the monotonic time ``until`` (or once no answer came for ``OVERRUN_S`` more);
        returns False at once when the node does not wait for answers (free-running, lost,
        direct, no state out yet).
        """
        if self._answer_wait is None:
            return False
        if self._paced_in_fast_phases():
            return self._paced_phase(until)
        waited = False
        while self._waits_for_answers() and self._state_out and self.context.ok() and (
                self.step_limit is None or self.world.step_index < self.step_limit):
            waited = True
            remaining = until - time.monotonic()
            if remaining <= 0.0:
                return True
            if self._has_answer_for_step():  # pipelined: what it needs may be held already
                self._take_inputs(forces=False)
                if not self._guarded(self._advance):
                    return True
                continue
            if not self._wait_resending(remaining + OVERRUN_S):
                return True
            data = take_pending(self.forces_sub)
            if data is not None:
                self._guarded(self._on_forces, data)
        return waited

    def _paced_phase(self, until: float) -> bool:
        """At a real_time_factor > 0: step when a step is due, take answers in between.

        One wait on the answers' own wait set until the next step is due (or an answer
        comes), no executor round per step; in lockstep a due step also waits for its
        answer. Returns True at the monotonic time ``until``.
        """
        rate = self.params['real_time_factor']
        while self.context.ok() and self._paced_in_fast_phases() and (
                self.step_limit is None or self.world.step_index < self.step_limit):
            now = time.monotonic()
            if now >= until:
                break
            due_in = (self.world.time - self._pace_sim) / rate - (now - self._pace_wall)
            if due_in <= 0.0:
                # behind real time the steps follow each other without a wait: take the
                # commands and every answer that arrived meanwhile before each one
                self._take_inputs(forces=False)
                data = take_pending(self.forces_sub)
                if data is not None:
                    self._guarded(self._on_forces, data)
                if self._guarded(self._advance):
                    continue
                due_in = until - now  # not now (lockstep: its answer is awaited)
            waiting = min(due_in, until - now)
            if self._waits_for_answers() and self._state_out and not (
                    self._has_answer_for_step()):
                ready = self._wait_resending(waiting)   # (a lost state goes again)
            else:
                ready = self._answer_wait.wait(waiting)
            if ready:
                data = take_pending(self.forces_sub)
                if data is not None:
                    self._guarded(self._on_forces, data)
        return True

    def _resend_interval_s(self) -> float:
        """Return the wall seconds without the awaited answer before the newest state goes again.

        :data:`~dftc_ros.nodes.fast_spin.RESEND_S` while the answer awaited is of the newest
        state (lockstep; a pipelined run's first step, whose first state may have been lost
        while DDS matched the two nodes). Otherwise (pipelined, ``lockstep_lag`` 1) the
        answer awaited is of the state before the newest, and a resend of the newest could
        push that one out of a slow collision node's queue (a different answer applied):
        half of ``lockstep_timeout``, at least RESEND_S (a lost state is answered by the
        next one anyway; this repairs two losses in a row, or a lost answer).
        """
        if self._required_stamp() == self._stamp_ns:
            return RESEND_S
        return max(RESEND_S, 0.5 * self.params['lockstep_timeout'])

    def _count_resend(self, silent_s: float) -> None:
        """Count a pipelined resend (``pipelined_resends``) and log the first one."""
        if self.params['lockstep_lag'] == 0:
            return
        counters = self.counters
        counters['pipelined_resends'] += 1
        if counters['pipelined_resends'] == 1:
            self.get_logger().warning(
                f'pipelined lockstep: no answer for {silent_s * 1e3:.0f} ms to the state at '
                f'{self._required_stamp() * 1e-9:.6f} s (lost on the BEST_EFFORT loop stream, '
                'as a first state can be while DDS matches the nodes?); the newest state goes '
                'out again (pipelined_resends in /diagnostics; logged once)')

    def _arm_watchdog(self) -> None:
        if self._watchdog is not None and self._local is None and self._awaited and (
                not self._lost):
            self._watchdog.reset()
