"""Fewer executor rounds: the loop's own messages are waited for on a wait set of their own.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python from every entity of its
nodes for each callback it runs (about 0.1-0.3 ms a round on this machine, as much as a small
scene's physics step). The executables therefore spin with :func:`spin_with_fast_phases`:
between executor rounds the node runs a *fast phase* that waits for the loop's own message
(the collision node: ``scene_state``; the physics node in lockstep: ``scene_forces``) on a
:class:`SubscriptionWait` holding only that subscription (a few microseconds a wait) and
handles each message as it arrives. A fast phase ends when one of the node's timers is due or
after :data:`FAST_PHASE_S`, whichever comes first, so everything else (timers, parameter
services, graph events, pose-command callbacks) still gets an executor round at least that
often. It ends right after the node's own publication (the peer is busy answering it), not
while the peer's message is on its way: a wait that reaches the end goes on for up to
:data:`OVERRUN_S` more, so an executor round (0.3-2 ms) overlaps the peer's work instead of
delaying the loop. The round that follows a fast phase runs only what is ready, without
waiting. The one-process ``simulation`` has no loop messages; there the physics node's bursts
end at the next due timer of either node (:func:`seconds_to_next_timer`).
"""

import math
import time
from typing import Callable, Iterable

from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

#: Longest fast phase (wall seconds) before the executor gets a round. A round costs about
#: 0.5-2 ms here (rclpy walks every publisher's QoS event handlers, services and timers in
#: Python), so it should come rarely; parameter requests and graph events wait at most this.
FAST_PHASE_S = 0.1
#: How long (wall seconds) a fast phase that reached its end still waits for the peer's
#: message, so that it ends after the node's own next publication (see the module docstring).
OVERRUN_S = 0.05
#: Lockstep over the BEST_EFFORT loop streams (:func:`dftc_ros.nodes.qos.loop_qos`): wall
#: seconds without the awaited answer after which the physics node sends its state again (a
#: lost state or answer; the collision node answers a repeated state with the answer it
#: sent). Far above a cycle (0.2-5 ms), far below ``lockstep_timeout``.
RESEND_S = 0.05


class SubscriptionWait:
    """A wait set holding one subscription: wait for its next message without an executor."""

    def __init__(self, subscription, context):
        self._subscription = subscription
        self._wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` seconds; return whether a message is ready to take."""
        wait_set = self._wait_set
        with self._subscription.handle:
            wait_set.clear_entities()
            wait_set.add_subscription(self._subscription.handle)
            wait_set.wait(max(0, int(timeout_s * 1e9)))
            return bool(wait_set.get_ready_entities('subscription'))


def seconds_to_next_timer(nodes: Iterable, skip=()) -> float:
    """Return the seconds until the first running timer of ``nodes`` is due (inf: none).

    skip: timers left out (a node's own tick timer). A timer already due gives 0.
    """
    due = math.inf
    for node in nodes:
        for timer in node.timers:
            if any(timer is other for other in skip):
                continue
            nanoseconds = timer.time_until_next_call()
            if nanoseconds is not None:
                due = min(due, max(0.0, nanoseconds * 1e-9))
    return due


def spin_with_fast_phases(node, fast_phase: Callable[[float], bool]) -> None:
    """Spin ``node`` until shutdown: one executor round, then ``fast_phase(until)``, again.

    fast_phase: handles the loop's own messages until the monotonic time ``until`` (see
    :data:`OVERRUN_S`) and returns True, or returns False at once when the node waits for
    no loop message now (then the executor round waits for whatever comes next).
    """
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    fast = False
    try:
        while node.context.ok():
            executor.spin_once(timeout_sec=0.0 if fast else 0.1)
            now = time.monotonic()
            fast = fast_phase(now + min(FAST_PHASE_S, seconds_to_next_timer([node])))
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
