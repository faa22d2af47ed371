"""How the physics node takes contact forces in: answers checked, held per shard, applied.

Mixed into :class:`~dftc_ros.nodes.physics_node.PhysicsNode`. Each ``scene_forces`` answer is
checked (frame, per-vertex bound, stamp not in the future nor older than the one held from
its shard), held per collision shard, and the fresh ones (at most ``stale_force_steps`` steps
old) are summed for the next step; inside ``simulation`` the attached collision node is
called directly instead (:meth:`ForceIntake._answer_locally`). Holding an answer also notes
the state-to-forces latency and brings a lost collision node (or shard) back. A shard silent
while the others answer is lost alone (:meth:`ForceIntake._lose_silent_shards`); answers of
another shard layout replace every held answer, and a late one of another layout is refused.
An answer marked stalled (its query had no time left for its response: its forces are
unknown, not 0 N) does not release the contacts: the shard's forces held before it stay, if
they answer a state at most ``stale_force_steps`` steps before (``stalled_answers``,
``stalled_forces_held``).
"""

import math
import time
from typing import List, Optional

from dftc_ros.nodes import conversions as conv
from dftc_ros.nodes import input_limits as limits
from dftc_ros.nodes.fast_spin import RESEND_S
from dftc_ros.nodes.node_support import take_pending
from dftc_ros.nodes.scene_messages import MAX_SHARDS
import numpy as np


class ForceIntake:
    """Answers in, forces out for the next step (a mixin of the physics node)."""

    def _on_forces(self, data: bytes) -> None:
        # Answers are held in the order they came (the newest wins); a lockstep step starts
        # as soon as the one it needs is held, before a newer one (pipelined: the answer to
        # the next state) is taken, so each step applies the answer it waited for. After a
        # step the rest waits for the next wake-up (it is ready at once).
        while data is not None:
            if self._store_forces(data) is not None and self._waits_for_answers() and (
                    self._has_answer_for_step()):
                self._take_inputs(forces=False)
                self._advance()
                return
            data = take_pending(self.forces_sub)

    def _wait_resending(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for an answer; return whether one is ready to take.

        The loop streams are BEST_EFFORT (:func:`dftc_ros.nodes.qos.loop_qos`): after each
        silent ``_resend_interval_s()`` (lockstep: :data:`RESEND_S`; pipelined, where the
        awaited answer is of the state before the last, a few usual latencies:
        :mod:`~dftc_ros.nodes.lockstep_wait`) the state sent last goes out again
        (``states_resent``), so a lost state or answer costs one resend interval, not a
        ``lockstep_timeout``. A wait that returns "nothing ready" before its time is counted
        (``early_wakeups``) and ends the wait, as a timeout does.
        """
        counters = self.counters
        counters.setdefault('states_resent', 0)
        counters.setdefault('early_wakeups', 0)
        started = time.monotonic()
        end = started + timeout_s
        # the state went out when the wait for its answer began, or was last sent again
        sent = max(getattr(self, '_awaiting_since', started),
                   getattr(self, '_resent_at', -math.inf))
        while True:
            now = time.monotonic()
            if now >= end:
                return False
            wait_s = min(end - now, RESEND_S)
            if self._answer_wait.wait(wait_s):
                return True
            now = time.monotonic()
            # (stamp, bytes) of the last scene_state: only the current state goes again;
            # checked on early returns too, which can repeat for as long as the loss lasts
            stamp, state = getattr(self, '_state_bytes', (None, None))
            if (now - sent >= RESEND_S and now < end and stamp == self._stamp_ns
                    and self.context.ok() and now - sent >= self._resend_interval_s()):
                self.scene_state_pub.publish(state)
                counters['states_resent'] += 1
                self._count_resend(now - sent)
                sent = self._resent_at = now
            if now < end and now - started < 0.9 * wait_s:
                # rmw's wait returned "nothing ready" early: end the wait as before (the
                # executor round follows); waiting on here would spin while it does so
                counters['early_wakeups'] += 1
                return False
            started = now

    def _store_forces(self, data: bytes, arrived: Optional[float] = None) -> Optional[int]:
        """Check and keep one answer; return its stamp (ns), or None when dropped or parked.

        arrived: when it came (monotonic s; None: now), for the latency and liveness.
        """
        topic = self.forces_sub.topic_name
        try:
            stamp, frame, block, shard, shards = self._forces_reader.parse_block(data)
            limits.check_frame(frame, self.params['frame_id'], self.params, topic, 'forces')
            limits.check_scene_forces(block, self.rows, self.params, topic)
        except conv.MessageError as error:
            self.guard.drop(topic, str(error))
            return None
        if stamp > self._stamp_ns:
            self.guard.drop(topic, f'answers a state at {stamp * 1e-9:.6f} s, later than the '
                            f'current sim time {self._stamp_ns * 1e-9:.6f} s')
            return None
        held = self._shard_answers.get(shard)
        if held is not None and stamp < held[0] and shards == self._shard_count:
            self.guard.drop(topic, f'older ({stamp * 1e-9:.6f} s) than the forces already held '
                            f'({held[0] * 1e-9:.6f} s) from shard {shard} of {shards}')
            return None
        if shards != self._shard_count and self._shard_answers and stamp <= max(
                s for s, _ in self._shard_answers.values()):
            self.guard.drop(topic, f'shard {shard} of {shards} answers the state at '
                            f'{stamp * 1e-9:.6f} s, not later than the answers held from the '
                            f'current layout of {self._shard_count} shard(s): a late answer of '
                            'another layout')
            return None
        arrived = time.monotonic() if arrived is None else arrived
        if self._comes_early(stamp):
            self._parked.append((data, arrived))
            del self._parked[:-4 * MAX_SHARDS]  # (a few at most: one step's answers)
            return None
        by_index: List[Optional[np.ndarray]] = [None] * len(self.objects)
        for index, values in zip(self.rows.indices, self.rows.split(block)):
            by_index[index] = values
        self._keep_answer(stamp, by_index, shard, shards, arrived, self._forces_reader.stalled)
        self._keep_planes(stamp, shard, self._forces_reader.planes)
        return stamp

    def _comes_early(self, stamp: int) -> bool:
        """Pipelined lockstep: whether an answer must wait until the next step is taken.

        An answer to a state after the one the next step needs, while that one is held (or
        while no step needs one yet), would replace it: it is parked and held after the step
        (:meth:`_take_parked`), so every step applies the answer it waited for, however early
        the next one came (the pacing of a positive real_time_factor leaves time for it).
        """
        lag = self.params['lockstep_lag']
        if lag == 0 or self._local is not None or not self._waits_for_answers():
            return False
        required = self._required_stamp()
        return stamp > required and (required < 0 or self._answered(required))

    def _take_parked(self) -> None:
        """After a step: hold the parked answers now due (in the order they came)."""
        parked, self._parked = self._parked, []
        for data, arrived in parked:
            self._store_forces(data, arrived)

    def _keep_answer(self, stamp: int, forces: List[Optional[np.ndarray]], shard: int = 0,
                     shards: int = 1, arrived: Optional[float] = None,
                     stalled: bool = False) -> None:
        """Hold the forces of ``shard`` answering the state at ``stamp`` (ns).

        Notes the latency once every shard answered that state, and the liveness, at
        ``arrived`` (monotonic s; None: now). stalled: the answer says its query had no
        time for its response (:meth:`_over_stall`).
        """
        now = time.monotonic() if arrived is None else arrived
        if shards != self._shard_count:
            self._change_layout(shards, now)
        if stalled:
            forces = self._over_stall(shard, stamp, forces)
        else:
            self._forces_origin[shard] = stamp
        was_answered = self._answered(stamp)
        self._shard_answers[shard] = (stamp, forces)
        self._force_stamp_ns = min(s for s, _ in self._shard_answers.values())
        self._last_answer_wall = now
        self._shard_seen[shard] = now
        if shard in self._lost_shards:
            self._rejoin_shard(shard, now)
        elif shards > 1 and self.params['mode'] == 'free_running':
            self._lose_silent_shards(now)
        for o in self._awaited:
            o.counts['forces_received'] += 1
        if not was_answered and self._answered(stamp):
            published = self._published_at.get(stamp)
            if published is not None:
                self.latency.add(now - published)
        if self._lost:
            self._lost = False
            self.counters['collision_returned'] += 1
            resumes = ', lockstep resumes' if self.params['mode'] == 'lockstep' else ''
            self.get_logger().info(
                f'collision node answers again (after {now - self._lost_since:.2f} s without '
                f'answers); contact forces resume{resumes}')
            self._set_timer_modes()
        if self.params['mode'] == 'free_running' and self._local is None:
            self._watchdog.reset()

    def _over_stall(self, shard: int, stamp: int, forces: List[Optional[np.ndarray]]):
        """Return the forces to hold for a stalled answer of ``shard`` to the state at ``stamp``.

        Its forces are unknown, not 0 N: the shard's forces held before it stay when they
        answer a state at most ``stale_force_steps`` steps before ``stamp`` (counted in
        ``stalled_forces_held``); otherwise the stalled answer's own forces. Every stalled
        answer counts in ``stalled_answers``; the first is logged.
        """
        counters = self.counters
        counters['stalled_answers'] += 1
        if counters['stalled_answers'] == 1:
            self.get_logger().warning(
                f'collision shard {shard}: the query of the state at {stamp * 1e-9:.6f} s had '
                'no time left for its response (a stall near its deadline, or a deadline '
                'below the query floor): the forces held before it stay for that step '
                '(stalled_answers, stalled_forces_held in /diagnostics)')
        held = self._shard_answers.get(shard)
        origin = self._forces_origin.get(shard)
        if held is None or origin is None or (
                (stamp - origin) // self._dt_ns > self.params['stale_force_steps']):
            return forces
        counters['stalled_forces_held'] += 1
        return held[1]

    def _answered(self, stamp_ns: int) -> bool:
        """Whether every live collision shard has answered the state at ``stamp_ns`` or later.

        (Answers to states after the current one are refused, so for the current state this
        is "answered exactly it".)
        """
        if not self._awaited:
            return True
        lost = self._lost_shards
        held = [stamp for shard, (stamp, _) in self._shard_answers.items() if shard not in lost]
        return len(held) == self._shard_count - len(lost) > 0 and all(
            stamp >= stamp_ns for stamp in held)

    def _forces_for_step(self) -> List[Optional[np.ndarray]]:
        """Sum the fresh answers of every shard (each at most stale_force_steps old)."""
        forces: List[Optional[np.ndarray]] = [None] * len(self.objects)
        if not self._awaited:
            return forces
        if not self._shard_answers:
            self.counters['steps_without_answer'] += 1
            return forces
        limit = self.params['stale_force_steps']
        fresh, stale_stamp = [], None
        for stamp, answer in self._shard_answers.values():
            if (self._stamp_ns - stamp) // self._dt_ns <= limit:
                fresh.append(answer)
            else:
                stale_stamp = stamp if stale_stamp is None else min(stale_stamp, stamp)
        if stale_stamp is not None:
            self.counters['steps_with_stale_forces'] += 1
            for o in self._awaited:
                o.counts['stale_forces'] += 1
            age = (self._stamp_ns - stale_stamp) // self._dt_ns
            self.get_logger().warning(
                f'contact forces answer the state at {stale_stamp * 1e-9:.6f} s, {age} steps '
                f'before the current one (limit stale_force_steps {limit}): not applied',
                throttle_duration_sec=2.0)
        if not fresh:
            return forces
        if len(fresh) == self._shard_count - len(self._lost_shards):
            self.counters['steps_with_forces'] += 1
        for o in self._awaited:
            parts = [answer[o.index] for answer in fresh if answer[o.index] is not None]
            if not parts:
                continue
            o.counts['forces_applied'] += 1
            forces[o.index] = parts[0] if len(parts) == 1 else np.sum(parts, axis=0)
        return forces

    def _answer_locally(self) -> Optional[List[Optional[np.ndarray]]]:
        """Run the attached collision node's query on the current state (no serialization).

        Returns the forces of the next step, or None when no answer came (then the held
        ones apply as :meth:`_forces_for_step` says). Direct calls have one shard that is
        never lost and answers the current state (0 steps old): the bookkeeping of
        :meth:`_keep_answer` and :meth:`_forces_for_step` for that case, without their
        searches over shards (the same counters and latency).
        """
        bodies = self.world.bodies
        stamp = self._stamp_ns
        asked = time.monotonic()
        self._published_at[stamp] = asked  # latency: the query itself
        answer = self._local.answer_state(stamp, [b.positions for b in bodies],
                                          [b.velocities for b in bodies])
        if answer is None:
            return None
        stalled = self._local.last_answer.stalled
        if self._shard_count != 1 or self._lost_shards or self._lost or stalled:
            self._keep_answer(stamp, list(answer), stalled=stalled)
            return None
        now = time.monotonic()
        forces: List[Optional[np.ndarray]] = [None] * len(self.objects)
        for o in self._awaited:
            forces[o.index] = answer[o.index]
            o.counts['forces_received'] += 1
            if answer[o.index] is not None:
                o.counts['forces_applied'] += 1
        self._shard_answers[0] = (stamp, forces)
        self._forces_origin[0] = stamp
        self._force_stamp_ns = stamp
        self._last_answer_wall = self._shard_seen[0] = now
        self.latency.add(now - asked)
        self.counters['steps_with_forces'] += 1
        return forces

    def _change_layout(self, shards: int, now: float) -> None:
        """Answers now come from ``shards`` shards: forget every answer of the old layout.

        Logged as a warning at most every 2 s (two layouts answering at once would flip it
        at every answer), counted in ``shard_layout_changes``.
        """
        self.counters['shard_layout_changes'] += 1
        self.get_logger().warning(
            f'contact forces now come from {shards} collision node shard(s) (was '
            f'{self._shard_count}); the answers held from the old layout are dropped '
            f"({self.counters['shard_layout_changes']} layout changes so far: collision "
            'nodes with different shard parameters on one scene?)', throttle_duration_sec=2.0)
        self._shard_count = shards
        self._shard_answers = {}
        self._force_stamp_ns = None
        self._lost_shards = set()
        self._shard_seen = {}
        self._layout_since = now

    def _lose_silent_shards(self, now: float) -> bool:
        """Count and log (once) the shards that stopped answering while others still answer.

        Lockstep: the shards without an answer for the current state; free-running: those
        silent for ``lockstep_timeout``. Their held answers are dropped and steps go on with
        the live shards. Returns whether some shard is still live (else the whole collision
        node is lost, see ``_lose``).
        """
        live = [k for k in range(self._shard_count) if k not in self._lost_shards]
        if self.params['mode'] == 'lockstep':
            required = self._stamp_ns - self.params['lockstep_lag'] * self._dt_ns
            silent = [k for k in live if self._shard_answers.get(k, (-1,))[0] < required]
        else:
            timeout = 0.999 * self.params['lockstep_timeout']
            silent = [k for k in live
                      if now - self._shard_seen.get(k, self._layout_since) >= timeout]
        if not silent or len(silent) == len(live):
            return False
        for k in silent:
            self._lost_shards.add(k)
            self._shard_answers.pop(k, None)
            self.counters['collision_shards_lost'] += 1
            since = self._shard_seen.get(k)
            last = 'never answered' if since is None else f'silent for {now - since:.2f} s'
            self.get_logger().warning(
                f'collision shard {k} of {self._shard_count} lost ({last}, lockstep_timeout '
                f"{self.params['lockstep_timeout']:g} s); contact forces come from the other "
                'shard(s) until it answers again')
        self._force_stamp_ns = min((s for s, _ in self._shard_answers.values()), default=None)
        return True

    def _rejoin_shard(self, shard: int, now: float) -> None:
        """Take back a lost shard that answers again: its forces count (and are awaited) again."""
        self._lost_shards.discard(shard)
        self.counters['collision_shards_returned'] += 1
        self.get_logger().info(f'collision shard {shard} of {self._shard_count} answers again; '
                               'its contact forces resume')
