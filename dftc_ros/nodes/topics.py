"""Names of every dftc_ros topic, who publishes it, and the topic table of the docs.

Per-object topics are *relative* names under the object's name (``blob_left/coarse_state``):
with the nodes in the root namespace they resolve to ``/blob_left/coarse_state``, and a user
who starts both nodes under ``__ns:=/sim`` gets ``/sim/blob_left/coarse_state`` without any
remapping. ``/clock`` and ``/diagnostics`` are absolute (the ROS conventions).
"""

from typing import NamedTuple, Tuple

#: Leaf names of the per-object topics.
COARSE_STATE = 'coarse_state'
DENSE_POINTS = 'dense_points'
MESH = 'mesh'
CONTACT_FORCES = 'contact_forces'
WRENCH = 'wrench'
SPHERES = 'spheres'
SURFACE_MARKER = 'surface_marker'
POSE = 'pose'
POSE_COMMAND = 'pose_command'

#: The loop between our own nodes: every object's state in one message, forces back
#: (relative names, resolved in the nodes' namespace; see dftc_ros.nodes.scene_messages).
SCENE_STATE = 'scene_state'
SCENE_FORCES = 'scene_forces'

#: Absolute topics.
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'


def object_topic(object_name: str, leaf: str) -> str:
    """Return the relative topic ``<object_name>/<leaf>`` (resolved in the node namespace)."""
    return f'{object_name}/{leaf}'


class TopicInfo(NamedTuple):
    """One row of the topic table: name, type, QoS profile name, rate, publisher, readers."""

    name: str
    message_type: str
    profile: str
    rate: str
    publisher: str
    subscribers: str


#: Every topic, in the order of ``doc/topics.md``. ``<object>`` is the object's name.
TOPICS: Tuple[TopicInfo, ...] = (
    TopicInfo('scene_state', 'sensor_msgs/PointCloud2 (x y z vx vy vz FLOAT64, object '
              'UINT32; m, m/s), serialized', 'loop',
              'every physics step while subscribed; every object with a sphere tree, scene '
              'order; stamp = sim time of the state', 'physics_node', 'collision_node'),
    TopicInfo('scene_forces', 'sensor_msgs/PointCloud2 (fx fy fz FLOAT64, object shard '
              'shards UINT32; N), serialized', 'loop',
              'every collision query while subscribed; stamp echoes the state answered',
              'collision_node', 'physics_node'),
    TopicInfo('<object>/coarse_state', 'sensor_msgs/PointCloud2 (x y z vx vy vz; m, m/s)',
              'state', 'every physics step, only while subscribed; stamp = sim time of the '
              'state', 'physics_node', 'robot stacks, loggers'),
    TopicInfo('<object>/contact_forces', 'sensor_msgs/PointCloud2 (x y z fx fy fz; m, N)',
              'state', 'every collision query, only while subscribed; stamp echoes the state '
              'answered', 'collision_node', 'robot stacks, loggers'),
    TopicInfo('<object>/wrench', 'geometry_msgs/WrenchStamped (N, N m)', 'state',
              'every collision query, only while subscribed; net force and torque about the '
              'centre of mass', 'collision_node', 'robot stacks'),
    TopicInfo('<object>/dense_points', 'sensor_msgs/PointCloud2 (x y z; m)', 'dense_cloud',
              'at `dense_rate` (wall clock) from the newest state, only while subscribed '
              '(`publish_dense`)', 'physics_node', 'RViz, robot stacks'),
    TopicInfo('<object>/mesh', 'shape_msgs/Mesh (object frame)', 'topology',
              'once at start-up, latched', 'physics_node', 'RViz, robot stacks'),
    TopicInfo('<object>/pose', 'geometry_msgs/PoseStamped', 'state',
              'at `pose_rate` (wall clock) from the newest state, only while subscribed',
              'physics_node', 'robot stacks'),
    TopicInfo('<object>/pose_command', 'geometry_msgs/PoseStamped', 'command',
              'as the driver sends (kinematic objects only)', 'robot stacks', 'physics_node'),
    TopicInfo('<object>/spheres', 'visualization_msgs/MarkerArray', 'markers',
              "at most at the collision node's marker_rate (wall clock), from the newest "
              'answer, only while subscribed', 'collision_node', 'RViz'),
    TopicInfo('<object>/surface_marker', 'visualization_msgs/Marker (TRIANGLE_LIST)',
              'markers', 'at `marker_rate` (wall clock), only while subscribed; the coarse '
              'surface as the FEM moves it', 'physics_node', 'RViz'),
    TopicInfo('/clock', 'rosgraph_msgs/Clock', 'clock', 'every physics step', 'physics_node',
              'nodes with use_sim_time'),
    TopicInfo('/diagnostics', 'diagnostic_msgs/DiagnosticArray', 'diagnostics',
              'every `diagnostics_period` (wall clock)', 'physics_node, collision_node',
              'rqt_runtime_monitor, tests'),
)


def markdown_table() -> str:
    """Return the topic table of ``doc/topics.md`` (one row per topic)."""
    from dftc_ros.nodes.qos import describe, PROFILES

    rows = ['| topic | type | QoS | rate | publisher | subscribers |',
            '|---|---|---|---|---|---|']
    for topic in TOPICS:
        qos = describe(PROFILES[topic.profile].factory())
        rows.append(f'| `{topic.name}` | {topic.message_type} | `{topic.profile}`: {qos} | '
                    f'{topic.rate} | {topic.publisher} | {topic.subscribers} |')
    return '\n'.join(rows) + '\n'
