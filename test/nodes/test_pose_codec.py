"""The serialized PoseStamped decoder reads what rclpy serializes and refuses broken bytes."""

import math

from dftc_ros.nodes import conversions as conv
from dftc_ros.nodes.message_error import MessageError
from dftc_ros.nodes.pose_codec import decode_pose_stamped
import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
from builtin_interfaces.msg import Time  # noqa: E402, I100
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402


def _pose(frame, sec, nanosec, position, orientation):
    message = PoseStamped()
    message.header.frame_id = frame
    message.header.stamp = Time(sec=sec, nanosec=nanosec)
    p, o = message.pose.position, message.pose.orientation
    p.x, p.y, p.z = position
    o.x, o.y, o.z, o.w = orientation
    return message


@pytest.mark.parametrize('frame', ['', 'w', 'map', 'world', 'world_', 'wörld', 'f' * 61])
def test_every_frame_length_decodes_as_the_message_object_does(frame):
    # frame lengths 0..7 mod 8 move the padding before the doubles
    message = _pose(frame, 12, 345_678_901, (0.1, -2.5, 1e3), (0.0, 0.6, 0.0, 0.8))
    frame_id, stamp, position, orientation = decode_pose_stamped(serialize_message(message))
    assert frame_id == frame
    assert conv.time_to_nanoseconds(stamp) == conv.time_to_nanoseconds(message.header.stamp)
    expected = conv.pose_to_arrays(message)
    got = conv.checked_pose_arrays(position, orientation)
    np.testing.assert_array_equal(got[0], expected[0])
    np.testing.assert_array_equal(got[1], expected[1])


def test_values_are_returned_as_sent_for_the_callers_checks():
    message = _pose('world', 1, 0, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    _, _, position, orientation = decode_pose_stamped(serialize_message(message))
    assert math.isnan(position[0]) and not orientation.any()
    with pytest.raises(MessageError, match='not finite'):
        conv.checked_pose_arrays(position, orientation, '/tool/pose_command')
    position[0] = 0.0
    with pytest.raises(MessageError, match='quaternion is not unit-norm'):
        conv.checked_pose_arrays(position, orientation, '/tool/pose_command')


def test_broken_bytes_are_refused_naming_the_field():
    data = serialize_message(_pose('world', 1, 2, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))
    cases = [
        (data[:10], 'encapsulation'),
        (b'\x00\x00\x00\x00' + data[4:], 'encapsulation'),
        (data[:-8], 'wrong size'),
        (data + b'\x00' * 8, 'wrong size'),
        (data[:12] + (10 ** 6).to_bytes(4, 'little') + data[16:], 'wrong size'),
        (data[:12] + (0).to_bytes(4, 'little') + data[16:], 'string length out of range'),
        (data[:21] + b'!' + data[22:], 'NUL'),
        (data[:16] + b'\xff\xfe' + data[18:], 'UTF-8'),
    ]
    for broken, reason in cases:
        with pytest.raises(MessageError, match=reason) as error:
            decode_pose_stamped(broken, '/tool/pose_command')
        assert '/tool/pose_command' in str(error.value)
