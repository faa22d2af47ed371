"""What the physics node sends to listeners, each at its own wall-clock rate.

``dense_points`` (``dense_rate``), ``pose`` (``pose_rate``) and ``surface_marker``
(``marker_rate``) are published by the node's timers from the newest state, at most once per
physics step and only while someone subscribes (``publish_dense: always`` sends dense points
regardless), so listeners never hold the physics up. Each function takes the
:class:`~dftc_ros.nodes.physics_node.PhysicsNode`.
"""

from dftc_ros.nodes import codec
from dftc_ros.nodes import conversions as conv


def _header(node):
    return conv.make_header(node.params['frame_id'], node._stamp_ns)


def publish_dense(node) -> None:
    """Steer and send each object's dense points that someone wants (newest state)."""
    policy = node.params['publish_dense']
    for o in node.objects:
        if o.sent['dense'] == node._stamp_ns or policy == 'never' or (
                policy == 'auto' and o.dense_pub.get_subscription_count() == 0):
            continue
        writer = o.dense_writer
        if writer is None or writer.frame_id != node.params['frame_id']:
            writer = o.dense_writer = codec.CloudWriter(
                codec.DENSE_LAYOUT, o.dense_buffer.shape[0], node.params['frame_id'],
                o.dense_pub.topic_name)
        vertices = node.world.dense_vertices(o.index, o.dense_buffer)
        writer.floats[:, :] = vertices
        try:
            o.dense_pub.publish(writer.serialize(node._stamp_ns))
        except conv.MessageError as error:
            node.counters['publish_errors'] += 1
            node.get_logger().error(f'not published: {error}', throttle_duration_sec=1.0)
            continue
        o.sent['dense'] = node._stamp_ns
        o.counts['dense_published'] += 1


def publish_poses(node) -> None:
    """Send the pose of each object someone listens to (newest state)."""
    for o in node.objects:
        if o.sent['pose'] == node._stamp_ns or o.pose_pub.get_subscription_count() == 0:
            continue
        position, orientation = node.world.object_pose(o.index)
        o.pose_pub.publish(conv.arrays_to_pose(position, orientation, _header(node),
                                               topic=o.pose_pub.topic_name))
        o.sent['pose'] = node._stamp_ns
        o.counts['poses_published'] += 1


def publish_markers(node) -> None:
    """Send the coarse surface marker of each object someone listens to (newest state)."""
    for o in node.objects:
        if o.sent['marker'] == node._stamp_ns or (
                o.marker_pub.get_subscription_count() == 0):
            continue
        o.marker_pub.publish(conv.surface_marker(
            _header(node), o.name, node.world.coarse_positions(o.index), o.surface_faces,
            conv.SURFACE_COLOURS[o.index % len(conv.SURFACE_COLOURS)],
            topic=o.marker_pub.topic_name))
        o.sent['marker'] = node._stamp_ns
        o.counts['markers_published'] += 1
