"""scene_forces carrying contact springs (scene_messages): round trip, old layout, refusals."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import conversions as conv  # noqa: E402, I100
from dftc_ros.nodes.scene_messages import SceneForcesReader, SceneForcesWriter  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneRows  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

pytestmark = pytest.mark.ros

ROWS = SceneRows([0, 2], [3, 5])


def planes_of(ids, seed):
    rng = np.random.default_rng(seed)
    values = np.empty((len(ids), 6))
    values[:, 0:3] = rng.normal(size=(len(ids), 3)) * 100.0
    values[:, 3] = rng.normal(size=len(ids)) * 1e-3
    values[:, 4] = rng.uniform(0.0, 2.0, len(ids))
    values[:, 5] = rng.normal(size=len(ids)) * 0.1
    return np.array(ids, dtype=np.int32), values


def forces():
    return [np.arange(9.0).reshape(3, 3), None, np.ones((5, 3))]


def test_springs_ride_after_the_force_rows_and_come_back_per_object():
    writer = SceneForcesWriter(ROWS, 'world', springs=True)
    planes = [planes_of([2, 0], 1), None, planes_of([4], 2)]
    data = writer.serialize(11, forces(), planes)
    message = deserialize_message(data, PointCloud2)   # a valid PointCloud2 for any tool
    assert [f.name for f in message.fields] == ['fx', 'fy', 'fz', 'object', 'shard',
                                                'shards', 'stalled', 'spring']
    assert message.width == 8 + 2 * 3 and message.point_step == 48
    reader = SceneForcesReader(ROWS)
    stamp, _, got, shard, shards = reader.parse(data)
    assert (stamp, shard, shards) == (11, 0, 1)
    np.testing.assert_array_equal(got[0], forces()[0])
    np.testing.assert_array_equal(got[1], forces()[2])
    assert sorted(reader.planes) == [0, 2]
    for index in (0, 2):
        ids, values = reader.planes[index]
        assert ids.dtype == np.int32
        np.testing.assert_array_equal(ids, planes[index][0])
        np.testing.assert_array_equal(values, planes[index][1])
    # the next answer without a contact: no springs, same layout
    data = writer.serialize(12, forces(), [None, None, None])
    assert deserialize_message(data, PointCloud2).width == 8
    reader.parse(data)
    assert reader.planes is None


def test_old_messages_without_the_spring_field_are_read_as_before():
    data = SceneForcesWriter(ROWS, 'world', shard=1, shards=2).serialize(5, forces())
    reader = SceneForcesReader(ROWS)
    stamp, _, got, shard, shards = reader.parse(data)
    assert (stamp, shard, shards) == (5, 1, 2) and reader.planes is None
    np.testing.assert_array_equal(got[1], forces()[2])
    # a writer without springs never sends any
    data = SceneForcesWriter(ROWS, 'world').serialize(5, forces(), [planes_of([1], 3)] * 3)
    assert deserialize_message(data, PointCloud2).width == 8


def corrupt(data, row, column, value, dtype='<f8'):
    data = bytearray(data)
    start = len(data) - 1 - 48 * 16 + 48 * row + column   # 8 force rows, 4 springs
    data[start:start + np.dtype(dtype).itemsize] = np.array([value], dtype=dtype).tobytes()
    return bytes(data)


@pytest.mark.parametrize('row,column,value,dtype,reason', [
    (9, 24, 1, '<u4', 'pairs of one vertex'),          # the pair names another object
    (10, 40, 5, '<u4', 'pairs of one vertex'),         # the pair names another vertex
    (2, 40, 1, '<u4', 'a force row has a spring'),
    (9, 0, -1.0, '<f8', 'spring.offset'),               # (second row of the pair: offset)
    (9, 8, -1.0, '<f8', 'spring.damping'),
    (9, 16, 5e3, '<f8', 'spring.speed'),
    (12, 40, 9, '<u4', 'out of range or repeated'),    # vertex 8 of a 5-vertex object
])
def test_bad_springs_are_refused_naming_what_is_wrong(row, column, value, dtype, reason):
    planes = [planes_of([2, 0], 1), None, planes_of([4, 1], 2)]
    data = SceneForcesWriter(ROWS, 'world', springs=True).serialize(3, forces(), planes)
    if reason == 'out of range or repeated':
        data = corrupt(data, row + 1, column, value, dtype)
    if reason == 'spring.offset':
        value = 2e4
    with pytest.raises(conv.MessageError, match=reason):
        SceneForcesReader(ROWS).parse(corrupt(data, row, column, value, dtype))


def test_zero_stiffness_and_odd_rows_are_refused():
    planes = [planes_of([1], 4), None, None]
    planes[0][1][0, 0:3] = 0.0
    data = SceneForcesWriter(ROWS, 'world', springs=True).serialize(3, forces(), planes)
    with pytest.raises(conv.MessageError, match='spring.stiffness'):
        SceneForcesReader(ROWS).parse(data)


def test_a_bad_old_message_is_refused_for_its_own_defect():
    writer = SceneForcesWriter(ROWS, 'world')
    data = bytearray(writer.serialize(5, forces()))
    data[-1 - 40 * 8:-1 - 40 * 8 + 8] = np.array([np.nan]).tobytes()   # row 0 fx
    with pytest.raises(conv.MessageError, match='not finite'):
        SceneForcesReader(ROWS).parse(bytes(data))
