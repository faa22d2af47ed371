"""The numpy CDR codec against rclpy's own serialization, and the scene messages."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import codec  # noqa: E402, I100
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneForcesReader, SceneForcesWriter  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneRows, SceneStateReader  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneStateWriter  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = pytest.mark.ros


def _fields(message):
    return [(f.name, f.offset, f.datatype, f.count) for f in message.fields]


@pytest.mark.parametrize('frame', ['world', 'w', 'abc', 'map_frame_long/x'])
@pytest.mark.parametrize('count', [0, 1, 7])
def test_written_state_equals_rclpy_serializing_the_message(frame, count):
    rng = np.random.default_rng(count)
    positions, velocities = rng.normal(size=(count, 3)), rng.normal(size=(count, 3))
    writer = codec.CloudWriter(codec.STATE_LAYOUT, count, frame)
    writer.floats[:, 0:3] = positions
    writer.floats[:, 3:6] = velocities
    data = writer.serialize(3_000_000_123)
    reference = conv.state_to_cloud(positions, velocities, conv.make_header(frame, 3_000_000_123))
    expected = serialize_message(reference)
    assert len(data) == len(expected)
    decoded = deserialize_message(data, PointCloud2)
    assert decoded.header == reference.header and _fields(decoded) == _fields(reference)
    assert (decoded.width, decoded.height, decoded.point_step, decoded.row_step) == (
        reference.width, reference.height, reference.point_step, reference.row_step)
    assert bytes(decoded.data) == bytes(reference.data) and decoded.is_dense
    # and the reader takes what rclpy serialized
    stamp, got_frame, floats, index = codec.CloudReader(codec.STATE_LAYOUT, count).parse(
        expected)
    assert stamp == 3_000_000_123 and got_frame == frame and index is None
    np.testing.assert_array_equal(floats, np.hstack((positions, velocities)))


def test_dense_float32_round_trip_and_no_nan_is_ever_written():
    points = np.random.default_rng(2).random((1000, 3))
    writer = codec.CloudWriter(codec.DENSE_LAYOUT, 1000, 'world', topic='/ring/dense_points')
    writer.floats[:] = points
    data = writer.serialize(5)
    reference = conv.points_to_cloud(points, conv.make_header('world', 5))
    decoded = deserialize_message(data, PointCloud2)
    assert _fields(decoded) == _fields(reference) and decoded.header == reference.header
    assert bytes(decoded.data) == bytes(reference.data)
    _, _, floats, _ = codec.CloudReader(codec.DENSE_LAYOUT).parse(data)
    np.testing.assert_array_equal(floats, points.astype(np.float32))
    writer.floats[10, 1] = np.nan
    with pytest.raises(conv.MessageError, match=r'/ring/dense_points: points\[10\]\.y'):
        writer.serialize(6)


def _bad(message):
    return serialize_message(message)


BAD_MESSAGES = [
    (b'\x00\x01', 'message too short'),
    (b'\x01\x00\x00\x00' + bytes(40), 'not little-endian CDR'),
    (_bad(conv.points_to_cloud(np.zeros((4, 3)), conv.make_header('world', 0))),
     "missing field(s) ['vx']"),
    (_bad(conv.state_to_cloud(np.zeros((3, 3)), np.zeros((3, 3)), conv.make_header('w', 0))),
     'wrong number of points'),
    (_bad(conv.state_to_cloud(np.zeros((4, 3)), np.zeros((4, 3)), conv.make_header('w', 0),
                              dtype=np.float32)), "fields['x'].datatype"),
    (_bad(conv.arrays_to_cloud(conv.make_header('w', 0), ('x', 'y', 'z', 'vx', 'vy', 'vz', 'q'),
                               np.zeros((4, 7)), dtype=np.float64)), "unexpected field(s) ['q']"),
    (_bad(conv.arrays_to_cloud(conv.make_header('w', 0), ('y', 'x', 'z', 'vx', 'vy', 'vz'),
                               np.zeros((4, 6)), dtype=np.float64)), "fields['x'].offset"),
]


@pytest.mark.parametrize('data, reason', BAD_MESSAGES)
def test_reader_names_what_is_wrong(data, reason):
    with pytest.raises(conv.MessageError) as error:
        codec.CloudReader(codec.STATE_LAYOUT, 4, topic='/left/coarse_state').parse(data)
    assert reason in str(error.value) and '/left/coarse_state' in str(error.value)


@pytest.mark.parametrize('frame', ['w', 'world'])
def test_a_reader_that_took_good_messages_still_names_what_is_wrong_in_the_next(frame):
    # The reader skips the layout checks for a message whose layout bytes equal those of the
    # last good one; every defect of the cases above must still be found after good ones.
    reader = codec.CloudReader(codec.STATE_LAYOUT, 4, topic='/left/coarse_state')
    good = codec.CloudWriter(codec.STATE_LAYOUT, 4, frame)
    good.floats[:] = 0.5
    for stamp in (1, 2):
        assert reader.parse(good.serialize(stamp))[:2] == (stamp, frame)
    for data, reason in BAD_MESSAGES:
        with pytest.raises(conv.MessageError) as error:
            reader.parse(data)
        assert reason in str(error.value)
        assert reader.parse(good.serialize(3))[0] == 3  # and the stream goes on
    # same length, one layout byte changed (point_step): refused, not taken as known
    data = bytearray(good.serialize(4))
    offset = len(data) - 1 - 4 * 48 - 12  # point_step, row_step, data length, points
    assert data[offset:offset + 4] == (48).to_bytes(4, 'little')
    data[offset:offset + 4] = (40).to_bytes(4, 'little')
    with pytest.raises(conv.MessageError, match='point_step'):
        reader.parse(bytes(data))
    # a message of another frame (same length when the frame has the same size)
    other = codec.CloudWriter(codec.STATE_LAYOUT, 4, frame[::-1].upper())
    assert reader.parse(other.serialize(5))[1] == frame[::-1].upper()
    # non-finite points are refused on the known-layout path too
    raw = bytearray(other.serialize(7))
    start = len(raw) - 1 - 4 * 48
    raw[start + 48 * 2 + 8 * 4:start + 48 * 2 + 8 * 5] = np.array([np.inf]).tobytes()
    with pytest.raises(conv.MessageError, match=r'data\[2\]\.vy: value is not finite'):
        reader.parse(bytes(raw))


def test_reader_refuses_truncated_non_finite_and_bad_stamps():
    writer = codec.CloudWriter(codec.STATE_LAYOUT, 4, 'world')
    good = writer.serialize(1)
    reader = codec.CloudReader(codec.STATE_LAYOUT, 4)
    reader.parse(good)
    with pytest.raises(conv.MessageError, match='data length'):
        reader.parse(good[:-9])
    broken = bytearray(good)
    start = len(good) - 1 - 4 * 48
    broken[start + 8 * 9:start + 8 * 10] = np.array([np.nan]).tobytes()
    with pytest.raises(conv.MessageError, match=r'data\[1\]\.vx: value is not finite'):
        reader.parse(bytes(broken))
    late = bytearray(good)
    late[8:12] = (2_000_000_000).to_bytes(4, 'little')
    with pytest.raises(conv.MessageError, match='nanosec'):
        reader.parse(bytes(late))


def test_scene_messages_carry_every_object_and_refuse_another_scene():
    rows = SceneRows([0, 2], [3, 5])
    positions = [np.full((3, 3), 1.0), None, np.full((5, 3), 2.0)]
    velocities = [np.full((3, 3), -1.0), None, np.full((5, 3), -2.0)]
    data = SceneStateWriter(rows, 'world').serialize(7, positions, velocities)
    message = deserialize_message(data, PointCloud2)
    assert [f.name for f in message.fields][-1] == 'object' and message.width == 8
    stamp, frame, got_p, got_v = SceneStateReader(rows).parse(data)
    assert (stamp, frame) == (7, 'world')
    np.testing.assert_array_equal(got_p[1], positions[2])
    np.testing.assert_array_equal(got_v[0], velocities[0])
    with pytest.raises(conv.MessageError, match="differ from this node's scene"):
        SceneStateReader(SceneRows([0, 2], [4, 4])).parse(data)
    forces = [np.arange(9.0).reshape(3, 3), None, np.ones((5, 3))]
    data = SceneForcesWriter(rows, 'world', shard=1, shards=3).serialize(9, forces)
    stamp, _, got, shard, shards = SceneForcesReader(rows).parse(data)
    assert (stamp, shard, shards) == (9, 1, 3)
    np.testing.assert_array_equal(got[0], forces[0])
    np.testing.assert_array_equal(got[1], forces[2])
    assert len(data) < len(SceneStateWriter(rows, 'world').serialize(7, positions, velocities))


def test_forces_with_inconsistent_shard_columns_are_refused():
    rows = SceneRows([0], [4])
    writer = SceneForcesWriter(rows, 'world', shard=0, shards=2)
    data = bytearray(writer.serialize(1, [np.zeros((4, 3))]))
    start = len(data) - 1 - 40 * 4
    data[start + 40 + 28:start + 40 + 32] = (1).to_bytes(4, 'little')  # row 1: shard 1
    with pytest.raises(conv.MessageError, match='malformed shard columns'):
        SceneForcesReader(rows).parse(bytes(data))
    bad = SceneForcesWriter(rows, 'world', shard=2, shards=2).serialize(1, [np.zeros((4, 3))])
    with pytest.raises(conv.MessageError, match='data.shard'):
        SceneForcesReader(rows).parse(bad)


def test_frames_up_to_the_largest_max_frame_id_length_are_read_longer_ones_refused():
    from dftc_ros.nodes.input_limits import MAX_FRAME_ID_LENGTH

    assert codec.MAX_FRAME_BYTES == MAX_FRAME_ID_LENGTH.maximum + 1  # the NUL
    reader = codec.CloudReader(codec.STATE_LAYOUT, 2)
    longest = 'f' * MAX_FRAME_ID_LENGTH.maximum
    _, frame, _, _ = reader.parse(codec.CloudWriter(codec.STATE_LAYOUT, 2, longest).serialize(0))
    assert frame == longest  # the node's max_frame_id_length decides about it
    data = codec.CloudWriter(codec.STATE_LAYOUT, 2, longest + 'f').serialize(0)
    with pytest.raises(conv.MessageError, match='frame_id too long') as error:
        reader.parse(data)
    assert 'max_frame_id_length' in str(error.value) and len(str(error.value)) < 200


@pytest.mark.parametrize('stamp', [0, 1, 999_999_999, 1_000_000_000, 123_456_789_012,
                                   conv.MAX_STAMP_NANOSECONDS])
def test_clock_bytes_equal_rclpy_serializing_the_clock_message(stamp):
    assert codec.clock_bytes(stamp) == serialize_message(conv.clock_message(stamp))


@pytest.mark.parametrize('stamp', [-1, conv.MAX_STAMP_NANOSECONDS + 1])
def test_clock_bytes_refuse_a_time_out_of_range(stamp):
    with pytest.raises(conv.MessageError, match='time out of range'):
        codec.clock_bytes(stamp)


def test_a_forces_reader_checks_the_shard_columns_of_every_answer():
    rows = SceneRows([0, 3], [4, 2])
    reader = SceneForcesReader(rows)
    forces = [np.ones((4, 3)), None, None, np.full((2, 3), 2.0)]
    for shard in (0, 1, 0):  # two shards of one layout, alternating
        data = SceneForcesWriter(rows, 'world', shard=shard, shards=2).serialize(1, forces)
        _, _, block, got_shard, shards = reader.parse_block(data)
        assert (got_shard, shards) == (shard, 2)
        np.testing.assert_array_equal(rows.split(block)[1], forces[3])
    data = bytearray(SceneForcesWriter(rows, 'world', shard=0, shards=2).serialize(2, forces))
    start = len(data) - 1 - 40 * 6
    data[start + 40 * 5 + 28:start + 40 * 5 + 32] = (1).to_bytes(4, 'little')  # last row
    with pytest.raises(conv.MessageError, match='malformed shard columns'):
        reader.parse_block(bytes(data))
    data[start + 40 * 5 + 28:start + 40 * 5 + 32] = (0).to_bytes(4, 'little')
    data[start + 40 * 5 + 24:start + 40 * 5 + 28] = (0).to_bytes(4, 'little')  # object 3 -> 0
    with pytest.raises(conv.MessageError, match="differ from this node's scene"):
        reader.parse_block(bytes(data))


def test_huge_finite_states_are_split_per_half_non_finite_ones_refused():
    # positions and velocities come out of one copy as the C-contiguous halves of one array
    rows = SceneRows([0], [3])
    huge = np.full((3, 3), 1.5e308)
    data = SceneStateWriter(rows, 'world').serialize(5, [huge], [-huge])
    _, _, positions, velocities = SceneStateReader(rows).parse_blocks(data)
    np.testing.assert_array_equal(positions, huge)
    np.testing.assert_array_equal(velocities, -huge)
    assert positions.flags.c_contiguous and velocities.flags.c_contiguous
    with pytest.raises(conv.MessageError, match=r'points\[2\]\.vy.*not finite'):
        bad = -huge.copy()
        bad[2, 1] = np.nan
        SceneStateWriter(rows, 'world').serialize(5, [huge], [bad])


def test_a_stalled_answer_says_so_and_a_malformed_stalled_column_is_refused():
    """``stalled`` 1: the query had no time for its response (forces unknown, not 0 N)."""
    rows = SceneRows([0], [4])
    writer = SceneForcesWriter(rows, 'world')
    reader = SceneForcesReader(rows)
    for stalled in (False, True, True, False):   # the writer's column follows each answer
        reader.parse_block(writer.serialize(1, [np.zeros((4, 3))], stalled=stalled))
        assert reader.stalled is stalled
    data = bytearray(writer.serialize(2, [np.zeros((4, 3))], stalled=True))
    start = len(data) - 1 - 40 * 4
    assert data[start + 36:start + 40] == (1).to_bytes(4, 'little')
    data[start + 40 + 36:start + 40 + 40] = (0).to_bytes(4, 'little')  # row 1 not stalled
    with pytest.raises(conv.MessageError, match='malformed stalled column'):
        reader.parse_block(bytes(data))
    for row in range(4):
        data[start + 40 * row + 36:start + 40 * row + 40] = (2).to_bytes(4, 'little')
    with pytest.raises(conv.MessageError, match='data.stalled'):
        reader.parse_block(bytes(data))
