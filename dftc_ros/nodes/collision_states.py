"""How the collision node takes states in: newest only, or every one in order.

Mixed into :class:`~dftc_ros.nodes.collision_node.CollisionNode`. ``scene_state`` arrives as
raw CDR bytes (:mod:`dftc_ros.nodes.scene_messages`), checked and split per object before the
query. By default the node answers only the newest state: one that arrived while it was busy
supersedes the one waiting (``states_superseded``), which keeps a free-running loop's answers
fresh. Both streams are BEST_EFFORT (:func:`dftc_ros.nodes.qos.loop_qos`): a state that comes
again (the lockstep physics node heard no answer for
:data:`~dftc_ros.nodes.fast_spin.RESEND_S`) gets the answer already sent once more
(``answers_resent``). With ``answer_every_state`` (read-only) its subscription keeps two
states and it answers each in the order sent, one per wake-up: a pipelined physics node
(``lockstep_lag: 1``) publishes state k+1 while this node may not yet have taken state k
(during an executor round), and waits for the answer to k. Inside ``simulation`` the physics
node hands states over directly (:meth:`StateIntake.answer_state`). A state that comes
before the sender's ``scene_forces`` subscription matched this node's publisher waits for
the match (at most :data:`FORCES_MATCH_WAIT_S`), so its answer is not lost.
"""

import time
from typing import List, Optional

from dftc_ros.nodes import conversions as conv
from dftc_ros.nodes import input_limits as limits
from dftc_ros.nodes import qos
from dftc_ros.nodes import topics
from dftc_ros.nodes.fast_spin import OVERRUN_S, SubscriptionWait
from dftc_ros.nodes.node_support import take_pending
from dftc_ros.nodes.parameters import ParameterSpec
from dftc_ros.nodes.scene_messages import SceneStateReader
import numpy as np
from sensor_msgs.msg import PointCloud2

#: Longest wait (s) for the physics node's scene_forces subscription to match this node's
#: publisher once a state came and it has not matched yet (discovery matches the two sides
#: of a topic at different moments: an answer published before would be lost, and a
#: lockstep physics node would wait for it until lockstep_timeout, a pipelined one would
#: take the next answer in its place). Spent once until a subscriber is seen.
FORCES_MATCH_WAIT_S = 0.5

#: States the subscription keeps with ``answer_every_state`` (the one being answered may be
#: followed by one more from a pipelined physics node).
EVERY_STATE_DEPTH = 2

ANSWER_EVERY_STATE = ParameterSpec(
    'answer_every_state', False,
    'Answer every scene_state in the order sent (subscription KEEP_LAST 2) instead of only '
    'the newest; for a pipelined physics node (lockstep_lag 1), whose next state may come '
    'before this node took the current one', read_only=True)


class StateIntake:
    """States in, one query per state answered (a mixin of the collision node)."""

    def _subscribe_states(self) -> None:
        """Subscribe to ``scene_state`` (the node answers from here on) and its wait set."""
        profile = qos.loop_qos()
        if self.params['answer_every_state']:
            profile.depth = EVERY_STATE_DEPTH
        self.state_sub = self.create_subscription(
            PointCloud2, topics.SCENE_STATE, lambda data: self._guarded(self._on_state, data),
            profile, raw=True)
        self._state_reader = SceneStateReader(self.rows, self.state_sub.topic_name)
        self._state_wait = SubscriptionWait(self.state_sub, self.context)
        #: the bounded wait for a scene_forces subscriber ran out (see FORCES_MATCH_WAIT_S)
        self._match_wait_spent = False

    def _on_state(self, data: bytes) -> None:
        received = time.monotonic()
        if not self.params['answer_every_state']:
            # Answer only the newest state: one that arrived meanwhile supersedes this one.
            while True:
                pending = take_pending(self.state_sub)
                if pending is None:
                    break
                self.counters['states_superseded'] += 1
                data = pending
        state = self._parse_state(data)
        if state is None:
            return
        stamp, positions, velocities, joined = state
        if stamp == self._last_stamp_ns:
            # answered already: the physics node sent it again, so the answer may be lost
            if self._answer_bytes is not None and self._forces_listeners.wanted()[0]:
                self.forces_pub.publish(self._answer_bytes)
                self.counters['answers_resent'] += 1
            return
        self._await_forces_match()
        self._answer(stamp, received, positions, velocities, joined)

    def _await_forces_match(self) -> None:
        """Wait (bounded) until scene_forces has a subscriber: a state says one is coming."""
        if self._forces_listeners.wanted()[0]:
            self._match_wait_spent = False
            return
        if self._match_wait_spent:
            return
        end = time.monotonic() + FORCES_MATCH_WAIT_S
        while self.forces_pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.001)
        self._match_wait_spent = self.forces_pub.get_subscription_count() == 0

    def fast_phase(self, until: float) -> bool:
        """Answer each state as it arrives, until the monotonic time ``until``.

        Waits on the states' own wait set, no executor round (see
        :mod:`dftc_ros.nodes.fast_spin`), and returns True after the first answer published
        past ``until`` (or once no state came for ``OVERRUN_S`` more); returns False at once
        without a state subscription.
        """
        if self._state_wait is None:
            return False
        while self.context.ok():
            remaining = until - time.monotonic()
            if remaining <= 0.0 or not self._state_wait.wait(remaining + OVERRUN_S):
                return True
            data = take_pending(self.state_sub)
            if data is not None:
                self._guarded(self._on_state, data)
        return True

    def _parse_state(self, data: bytes):
        """Check one scene_state; return (stamp, positions, velocities, joined) or None.

        None: the state was dropped. positions / velocities: per scene object; joined: the
        message's (rows, 3) positions and velocities as they are when its rows are every
        scene object in scene order (the query takes them without a join), else None.
        """
        topic = self.state_sub.topic_name
        try:
            stamp, frame, all_positions, all_velocities = self._state_reader.parse_blocks(data)
            limits.check_frame(frame, self.params['frame_id'], self.params, topic, 'state')
            limits.check_scene_state(all_positions, all_velocities, self.rows, self.params,
                                     topic)
        except conv.MessageError as error:
            self.guard.drop(topic, str(error))
            return None
        positions = list(self._rest)
        velocities = list(self._zero)
        for o, p, v in zip(self.objects, self.rows.split(all_positions),
                           self.rows.split(all_velocities)):
            positions[o.index] = p
            velocities[o.index] = v
            o.counts['states_received'] += 1
        joined = (all_positions, all_velocities) if self._rows_cover_scene else None
        return stamp, positions, velocities, joined

    def answer_state(self, stamp: int, positions, velocities) -> Optional[List[np.ndarray]]:
        """Answer a state handed over directly (one process, no serialization).

        stamp: sim time of the state (int, ns). positions / velocities: per scene object
        (M, 3) float64 arrays. Returns the per-object forces (N), or None if no answer could
        be published. Every external topic is published as for a state received on
        ``scene_state``.
        """
        received = time.monotonic()
        for o in self.objects:
            o.counts['states_received'] += 1
        return self._answer(stamp, received, positions, velocities)
