"""Decode a serialized ``geometry_msgs/PoseStamped`` (a ``raw=True`` take) with ``struct``.

The physics node takes ``<object>/pose_command`` as bytes: at 1 kHz the message object
(deserialization and the generated getters) cost ~80 us of the physics process per command,
the byte decoding here a few. The decoded values then go through the same checks as a
message object would (:func:`dftc_ros.nodes.conversions.checked_pose_arrays`,
:func:`~dftc_ros.nodes.conversions.time_to_nanoseconds`, the node's frame check), so a
refusal reads the same.

The CDR layout (XCDR1, little-endian, what ``rclpy.serialization.serialize_message`` gives; a
test compares with it): 4 bytes encapsulation ``00 01 00 00``; ``int32 sec, uint32 nanosec``;
``frame_id`` as ``uint32`` length (with the NUL) + bytes + NUL; padding to 8 bytes from the
end of the encapsulation; ``float64`` position x y z and orientation x y z w.
"""

from typing import NamedTuple, Tuple

from dftc_ros.nodes.codec import CDR_LE
from dftc_ros.nodes.message_error import MessageError
import numpy as np

_STAMP_AND_LENGTH = np.dtype([('sec', '<i4'), ('nanosec', '<u4'), ('frame_bytes', '<u4')])
_POSE_BYTES = 7 * 8


class Stamp(NamedTuple):
    """``builtin_interfaces/Time`` fields as read (checked by ``time_to_nanoseconds``)."""

    sec: int
    nanosec: int


def decode_pose_stamped(
        data: bytes, topic: str = '') -> Tuple[str, Stamp, np.ndarray, np.ndarray]:
    """Return (frame_id, stamp, position (3,), orientation (4,) x y z w) of serialized bytes.

    Only the layout is checked here (encapsulation, lengths, NUL, UTF-8); values are returned
    as sent, for the caller's checks.

    Raises:
        MessageError: naming the field, the value and what was expected.

    """
    size = len(data)
    if size < 16 or data[:4] != CDR_LE:
        raise MessageError(topic, 'encapsulation', 'not a little-endian CDR PoseStamped',
                           bytes(data[:4]), f'{CDR_LE!r} and at least 16 bytes, got {size}')
    sec, nanosec, frame_bytes = (int(v) for v in
                                 np.frombuffer(data, _STAMP_AND_LENGTH, 1, 4)[0].tolist())
    if frame_bytes < 1:  # its bound (max_frame_id_length) is the node's check, as before
        raise MessageError(topic, 'header.frame_id', 'string length out of range',
                           frame_bytes, 'at least 1 byte (the NUL)')
    end = 16 + frame_bytes
    pose_at = 4 + ((end - 4 + 7) & ~7)
    if size != pose_at + _POSE_BYTES:
        raise MessageError(topic, 'length', 'wrong size for a PoseStamped', size,
                           f'{pose_at + _POSE_BYTES} bytes for a {frame_bytes - 1}-byte '
                           'frame_id')
    if data[end - 1] != 0:
        raise MessageError(topic, 'header.frame_id', 'string not NUL-terminated',
                           data[end - 1], '0')
    try:
        frame_id = bytes(data[16:end - 1]).decode('utf-8')
    except UnicodeDecodeError as error:
        raise MessageError(topic, 'header.frame_id', 'not UTF-8', None, str(error)) from None
    values = np.frombuffer(data, '<f8', 7, pose_at)
    return frame_id, Stamp(sec, nanosec), values[:3].copy(), values[3:].copy()
