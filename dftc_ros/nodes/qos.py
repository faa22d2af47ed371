"""Named QoS profiles of every dftc_ros topic, each chosen on purpose.

Two facts drive the choices:

* QoS matching is asymmetric. A RELIABLE publisher serves RELIABLE *and* BEST_EFFORT
  subscribers; a BEST_EFFORT publisher serves only BEST_EFFORT ones (RViz subscribes RELIABLE by
  default and would see nothing). So everything we publish for others is RELIABLE: it keeps
  every subscriber able to connect. The two streams between our own nodes (``scene_state``,
  ``scene_forces``, :func:`loop_qos`) are BEST_EFFORT instead: RELIABLE costs each message
  an acknowledgement (about three more thread wake-ups per message and process and a
  publish 3x as long, ``dftc bench ping-pong``), and lockstep repairs a lost sample itself
  by sending the state again (:data:`dftc_ros.nodes.fast_spin.RESEND_S`).
* Messages above ~64 KB are split into UDP fragments when they cross machines. With BEST_EFFORT
  one lost fragment drops the whole message, so a 100k-vertex cloud (1.2 MB, ~20 fragments)
  would arrive far less often than it is sent on a lossy link. RELIABLE with KEEP_LAST depth 1
  repairs lost fragments but never queues stale frames: a slow reader gets the newest sample.
  (On one host Fast DDS uses shared memory and no fragments at all.)

Every stream is KEEP_LAST with a small depth: the simulation always wants the newest state,
never a backlog. Only the mesh topology is latched (TRANSIENT_LOCAL), like tf2's static
broadcaster, because it is sent once and late subscribers must still get it.

Each profile is a fresh :class:`rclpy.qos.QoSProfile` returned by a function, so a caller that
adjusts one never changes it for the others. :data:`PROFILES` lists them with their reasons for
documentation (``doc/topics.md``) and tests.
"""

from typing import Callable, Dict, NamedTuple

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions


def topology_qos() -> QoSProfile:
    """Return the QoS of the dense-mesh topology (``shape_msgs/Mesh``): sent once, latched.

    RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 1, as tf2's static broadcaster: the topology never
    changes, building it costs ~100 ms, so it is sent once and every subscriber that joins later
    (RViz, a logger) receives the stored sample. A subscriber must ask for TRANSIENT_LOCAL too,
    or it only sees samples published after it joined.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def dense_cloud_qos() -> QoSProfile:
    """Return the QoS of dense vertex clouds (``sensor_msgs/PointCloud2``, up to MBs).

    RELIABLE, VOLATILE, KEEP_LAST 1. Big clouds are fragmented into ~64 KB UDP pieces between
    machines and a single lost fragment drops a BEST_EFFORT message; RELIABLE repairs it, and
    depth 1 lets the writer overwrite a sample a slow reader has not taken yet instead of
    queueing, so readers see the newest frame and the physics step never waits. BEST_EFFORT
    subscribers (``qos_profile_sensor_data``) still connect.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE)


def state_qos() -> QoSProfile:
    """Return the QoS of per-object states, contact forces, wrenches and poses (KBs each).

    RELIABLE, VOLATILE, KEEP_LAST 1: every subscriber (RELIABLE or BEST_EFFORT) connects and
    gets every sample; depth 1 because a listener wants the newest state, never a queue of old
    ones. (The loop's own streams between the nodes use :func:`loop_qos`.)
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE)


def loop_qos() -> QoSProfile:
    """Return the QoS of the loop's own streams, ``scene_state`` and ``scene_forces``.

    BEST_EFFORT, VOLATILE, KEEP_LAST 1: one sample in flight per direction, between our own
    two nodes (normally over shared memory). Without acknowledgements each message costs
    one wake-up of the receiving thread instead of about four (the ACKNACK to and fro), and
    publish() a third. A lost state or answer is repaired by the lockstep physics node,
    which sends the awaited state again after :data:`~dftc_ros.nodes.fast_spin.RESEND_S`
    without an answer (the collision node answers a repeated state with the answer it sent);
    free-running, the next state replaces a lost one. A subscriber of another program must
    subscribe BEST_EFFORT (``ros2 topic echo`` adapts by itself).
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE)


def command_qos() -> QoSProfile:
    """Return the QoS of commands we subscribe to (a kinematic tool's PoseStamped).

    RELIABLE, VOLATILE, KEEP_LAST 1. A command may be sent once ("move the tool there") and
    must then arrive; only the newest pose matters, so depth 1. Tools such as
    ``ros2 topic pub`` publish RELIABLE by default. A BEST_EFFORT publisher cannot connect to a
    RELIABLE subscriber: create the subscription with :func:`overridable` so a user can switch
    it with ``qos_overrides./TOPIC.subscription.reliability:=best_effort``.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE)


def clock_qos() -> QoSProfile:
    """Return the QoS of simulated time on ``/clock`` (``rosgraph_msgs/Clock``).

    RELIABLE, VOLATILE, KEEP_LAST 1. rclpy's and rclcpp's time sources subscribe BEST_EFFORT
    depth 1, recorders and bridges often RELIABLE; a RELIABLE publisher serves both. Only the
    newest time matters, so depth 1 (a backlog of clock ticks would make time jump backwards
    in readers' queues).
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE)


def diagnostics_qos() -> QoSProfile:
    """Return the QoS of statistics on ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``).

    RELIABLE, VOLATILE, KEEP_LAST 10: the ROS convention (diagnostic_updater publishes with the
    default profile, depth 10, and diagnostic_aggregator subscribes the same way). Depth 10 lets
    an aggregator absorb a burst when several objects report in one cycle.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE)


def markers_qos() -> QoSProfile:
    """Return the QoS of the RViz markers (sphere-tree MarkerArrays, surface Markers).

    RELIABLE, VOLATILE, KEEP_LAST 1. RViz's marker display subscribes RELIABLE by default. Each
    MarkerArray we send starts with a DELETEALL for its namespace and is complete on its own,
    and a surface Marker replaces the previous one (same namespace and id), so dropping an
    older one in favour of the newest (depth 1) loses nothing.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE)


def overridable() -> QoSOverridingOptions:
    """Let users override history, depth and reliability of one endpoint by parameters.

    Pass as ``qos_overriding_options=overridable()`` to ``create_publisher`` or
    ``create_subscription``; rclpy then declares read-only parameters
    ``qos_overrides./TOPIC.publisher.reliability`` (etc.) settable from a params file.
    """
    return QoSOverridingOptions.with_default_policies()


def stale_after(seconds: float) -> Duration:
    """Return a QoS lifespan/deadline duration of ``seconds`` (float, s, finite, >= 0).

    Raises:
        ValueError: if ``seconds`` is negative or not finite.

    """
    seconds = float(seconds)
    if not (seconds >= 0.0 and seconds < float('inf')):
        raise ValueError(f'QoS duration must be finite and >= 0 s, got {seconds!r}')
    return Duration(nanoseconds=int(round(seconds * 1e9)))


class ProfileInfo(NamedTuple):
    """One named profile: factory, what uses it (proposed topic names), rate and the reason."""

    factory: Callable[[], QoSProfile]
    topics: str
    message_type: str
    rate: str
    reason: str


#: Every named profile, in the order of ``doc/topics.md``. Topic names are relative to the
#: object's namespace (``/bunny/dense_points``) unless absolute.
PROFILES: Dict[str, ProfileInfo] = {
    'topology': ProfileInfo(
        topology_qos, 'mesh', 'shape_msgs/Mesh', 'once per object, latched',
        "sent once (~100 ms to build); late subscribers get the stored sample, like tf2's "
        '/tf_static'),
    'dense_cloud': ProfileInfo(
        dense_cloud_qos, 'dense_points', 'sensor_msgs/PointCloud2 (x y z)',
        'every physics step, only while subscribed',
        'MB-sized, fragmented between hosts: RELIABLE repairs a lost fragment, depth 1 never '
        'queues stale frames; BEST_EFFORT readers still connect'),
    'state': ProfileInfo(
        state_qos, 'coarse_state, contact_forces, wrench, pose',
        'sensor_msgs/PointCloud2, geometry_msgs/WrenchStamped, geometry_msgs/PoseStamped',
        'every physics / collision cycle, only while subscribed',
        'every subscriber can connect and gets every sample; depth 1: the newest state'),
    'loop': ProfileInfo(
        loop_qos, '/scene_state, /scene_forces', 'sensor_msgs/PointCloud2',
        'every physics / collision cycle',
        'between our own nodes: no acknowledgement per message (a third of the cost); '
        'lockstep sends a state again when its answer is lost; depth 1: the newest state'),
    'command': ProfileInfo(
        command_qos, 'pose_command (subscribed)', 'geometry_msgs/PoseStamped',
        'as the driver sends',
        'a one-shot command must arrive; newest pose wins; reliability overridable by '
        'parameter for BEST_EFFORT drivers'),
    'clock': ProfileInfo(
        clock_qos, '/clock', 'rosgraph_msgs/Clock', 'every physics step',
        'rclpy/rclcpp time sources subscribe BEST_EFFORT, recorders RELIABLE: RELIABLE '
        'serves both; only the newest time matters'),
    'diagnostics': ProfileInfo(
        diagnostics_qos, '/diagnostics', 'diagnostic_msgs/DiagnosticArray',
        'every collision cycle (throttled by the node)',
        'the diagnostic_updater/aggregator convention (depth 10) absorbs bursts'),
    'markers': ProfileInfo(
        markers_qos, 'spheres, surface_marker',
        'visualization_msgs/MarkerArray, visualization_msgs/Marker',
        'at marker_rate (each node its own), only while subscribed',
        'RViz subscribes RELIABLE; each array starts with DELETEALL and stands alone, and the '
        'surface marker replaces itself (same id), so depth 1 loses nothing'),
}


def describe(profile: QoSProfile) -> str:
    """Return a short human-readable summary such as ``RELIABLE, VOLATILE, KEEP_LAST 1``."""
    history = profile.history.name
    if profile.history == HistoryPolicy.KEEP_LAST:
        history += f' {profile.depth}'
    return f'{profile.reliability.name}, {profile.durability.name}, {history}'


def markdown_table() -> str:
    """Return the QoS table of ``doc/topics.md`` (one row per named profile)."""
    rows = ['| profile | QoS | topics (proposed names) | type | rate | why |',
            '|---|---|---|---|---|---|']
    for name, info in PROFILES.items():
        rows.append(f'| `{name}` | {describe(info.factory())} | {info.topics} | '
                    f'{info.message_type} | {info.rate} | {info.reason} |')
    return '\n'.join(rows) + '\n'
