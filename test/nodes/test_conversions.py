"""Tests of dftc_ros.nodes.conversions: layouts, round trips, refusals, real pub/sub."""

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402, I100
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes import qos  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from reference.naive_messages import decode_cloud, encode_cloud  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402
from shape_msgs.msg import Mesh  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

pytestmark = pytest.mark.ros

RNG_SEED = 20240611


def header(stamp=123_456_789_012):
    return conv.make_header('world', stamp)


def random_points(count, seed=RNG_SEED, scale=2.0):
    return (np.random.default_rng(seed).random((count, 3)) - 0.5) * scale


def cloud_from_parts(parts):
    """Build a PointCloud2 from the dict of naive_messages.encode_cloud."""
    message = PointCloud2(header=header(), height=parts['height'], width=parts['width'],
                          point_step=parts['point_step'], row_step=parts['row_step'],
                          is_bigendian=parts['is_bigendian'], is_dense=True)
    message.fields = [PointField(name=name, offset=offset, datatype=datatype, count=1)
                      for name, offset, datatype in parts['fields']]
    message.data = parts['data']
    return message


# ---------------------------------------------------------------------------------------------
# Time


@pytest.mark.parametrize('nanoseconds', [0, 1, 999_999_999, 1_000_000_000,
                                         1_700_000_000_123_456_789,
                                         conv.MAX_STAMP_NANOSECONDS])
def test_time_round_trip(nanoseconds):
    stamp = conv.nanoseconds_to_time(nanoseconds)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert conv.time_to_nanoseconds(stamp) == nanoseconds
    assert conv.time_to_nanoseconds(conv.clock_message(nanoseconds).clock) == nanoseconds


@pytest.mark.parametrize('value', [-1, 1.5, True, conv.MAX_STAMP_NANOSECONDS + 1, '5'])
def test_time_refuses_bad_nanoseconds(value):
    with pytest.raises(conv.MessageError):
        conv.nanoseconds_to_time(value)


def test_time_refuses_bad_messages():
    with pytest.raises(conv.MessageError, match='sec'):
        conv.time_to_nanoseconds(Time(sec=-3, nanosec=0), topic='/state')
    with pytest.raises(conv.MessageError) as error:
        conv.time_to_nanoseconds(Time(sec=1, nanosec=1_000_000_000), topic='/state')
    assert error.value.topic == '/state'
    assert error.value.field == 'header.stamp.nanosec'


# ---------------------------------------------------------------------------------------------
# PointCloud2 building


def test_points_cloud_layout_matches_reference_decoder():
    points = random_points(257)
    message = conv.points_to_cloud(points, header(), topic='/bunny/dense_points')
    assert [(f.name, f.offset, f.datatype, f.count) for f in message.fields] == [
        ('x', 0, PointField.FLOAT32, 1), ('y', 4, PointField.FLOAT32, 1),
        ('z', 8, PointField.FLOAT32, 1)]
    assert (message.height, message.width, message.point_step) == (1, 257, 12)
    assert message.row_step == 257 * 12 == len(message.data)
    assert message.is_dense and not message.is_bigendian
    np.testing.assert_array_equal(decode_cloud(message, 'xyz'),
                                  points.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(conv.cloud_to_points(message),
                                  points.astype(np.float32).astype(np.float64))


def test_float64_cloud_round_trip_is_exact():
    points = random_points(100)
    message = conv.points_to_cloud(points, header(), dtype=np.float64)
    assert message.point_step == 24
    assert {f.datatype for f in message.fields} == {PointField.FLOAT64}
    np.testing.assert_array_equal(conv.cloud_to_points(message, expected_count=100), points)


def test_force_cloud_fields_and_round_trip():
    points = random_points(50)
    forces = random_points(50, seed=7, scale=10.0)
    message = conv.forces_to_cloud(points, forces, header(), dtype=np.float64)
    assert [f.name for f in message.fields] == ['x', 'y', 'z', 'fx', 'fy', 'fz']
    decoded_points, decoded_forces = conv.cloud_to_forces(message, expected_count=50)
    np.testing.assert_array_equal(decoded_points, points)
    np.testing.assert_array_equal(decoded_forces, forces)
    np.testing.assert_array_equal(decode_cloud(message, conv.FORCE_FIELDS),
                                  np.hstack((points, forces)))


def test_extra_fields_follow_xyz():
    points = random_points(10)
    pressure = np.linspace(0.0, 9.0, 10)
    message = conv.points_to_cloud(points, header(), extra_fields={'pressure': pressure},
                                   dtype=np.float64)
    table = conv.cloud_to_array(message, ('x', 'y', 'z', 'pressure'))
    np.testing.assert_array_equal(table[:, 3], pressure)
    with pytest.raises(conv.MessageError, match='pressure'):
        conv.points_to_cloud(points, header(), extra_fields={'pressure': pressure[:5]})


def test_empty_cloud_round_trip():
    message = conv.points_to_cloud(np.empty((0, 3)), header())
    assert message.width == 0 and len(message.data) == 0
    assert conv.cloud_to_points(message).shape == (0, 3)


@pytest.mark.parametrize('bad, field', [
    (math.nan, 'points[3].y'),
    (math.inf, 'points[3].y'),
    (1e39, 'points[3].y'),  # finite in float64, inf in float32
])
def test_cloud_builder_refuses_non_finite(bad, field):
    points = random_points(5)
    points[3, 1] = bad
    with pytest.raises(conv.MessageError) as error:
        conv.points_to_cloud(points, header(), topic='/bunny/dense_points')
    assert error.value.field == field
    assert '/bunny/dense_points' in str(error.value)


def test_cloud_builder_refuses_wrong_shapes():
    with pytest.raises(conv.MessageError, match='shape'):
        conv.points_to_cloud(np.zeros((4, 2)), header())
    with pytest.raises(conv.MessageError, match='forces'):
        conv.forces_to_cloud(np.zeros((4, 3)), np.zeros((3, 3)), header())
    with pytest.raises(conv.MessageError, match='unique'):
        conv.arrays_to_cloud(header(), ('x', 'x'), np.zeros((2, 2)))


# ---------------------------------------------------------------------------------------------
# PointCloud2 parsing: foreign layouts against the struct reference


@pytest.mark.parametrize('layout', [
    {'code': 'f'},
    {'code': 'd'},
    {'code': 'f', 'bigendian': True},
    {'code': 'd', 'bigendian': True},
    {'code': 'f', 'padding': 4},  # PCL style: x y z + 4 bytes
    {'code': 'f', 'row_padding': 8, 'height': 3},
])
def test_parser_decodes_foreign_layouts_like_reference(layout):
    points = random_points(30)
    message = cloud_from_parts(encode_cloud(points, 'xyz', **layout))
    decoded = conv.cloud_to_points(message, expected_count=30)
    np.testing.assert_array_equal(decoded, decode_cloud(message, 'xyz'))
    tolerance = 1e-6 if layout['code'] == 'f' else 0.0
    np.testing.assert_allclose(decoded, points, rtol=0, atol=tolerance)


def test_parser_decodes_fields_by_name_not_position():
    points = random_points(8)
    parts = encode_cloud(points[:, [2, 0, 1]], 'zxy')
    message = cloud_from_parts(parts)
    np.testing.assert_array_equal(conv.cloud_to_points(message),
                                  points.astype(np.float32).astype(np.float64))


def test_parser_ignores_extra_fields_only_when_allowed():
    points = random_points(6)
    message = conv.points_to_cloud(points, header(), extra_fields={'intensity': np.ones(6)})
    with pytest.raises(conv.MessageError, match='intensity'):
        conv.cloud_to_points(message)
    decoded = conv.cloud_to_points(message, allow_extra_fields=True)
    np.testing.assert_array_equal(decoded, points.astype(np.float32).astype(np.float64))


def _good_cloud():
    return conv.points_to_cloud(random_points(6), header())


def _set_field(message, field_name, **changes):
    for field in message.fields:
        if field.name == field_name:
            for key, value in changes.items():
                setattr(field, key, value)
    return message


def _with_value(message, row, column, value):
    table = np.frombuffer(message.data, dtype='<f4').reshape(-1, 3).copy()
    table[row, column] = value
    message.data = table.tobytes()
    return message


MALFORMED = {
    'missing field': (lambda m: _set_field(m, 'z', name='w'), 'fields'),
    'extra field': (lambda m: m.fields.append(
        PointField(name='i', offset=12, datatype=PointField.FLOAT32, count=1)) or m, 'fields'),
    'duplicate field': (lambda m: _set_field(m, 'z', name='x'), "fields['x']"),
    'integer datatype': (lambda m: _set_field(m, 'x', datatype=PointField.INT32),
                         "fields['x'].datatype"),
    'unknown datatype': (lambda m: _set_field(m, 'x', datatype=42), "fields['x'].datatype"),
    'count 3': (lambda m: _set_field(m, 'x', count=3), "fields['x'].count"),
    'offset past point_step': (lambda m: _set_field(m, 'z', offset=10), "fields['z'].offset"),
    'overlapping fields': (lambda m: _set_field(m, 'y', offset=2), "fields['y'].offset"),
    'short data': (lambda m: setattr(m, 'data', bytes(m.data)[:-4]) or m, 'data'),
    'width too large': (lambda m: setattr(m, 'width', m.width + 1)
                        or setattr(m, 'row_step', m.row_step + 12) or m, 'data'),
    'row_step too small': (lambda m: setattr(m, 'row_step', m.row_step - 12) or m, 'row_step'),
    'NaN value': (lambda m: _with_value(m, 3, 1, np.nan), 'data[3].y'),
    'inf value': (lambda m: _with_value(m, 5, 2, -np.inf), 'data[5].z'),
}


@pytest.mark.parametrize('case', sorted(MALFORMED))
def test_parser_refuses_malformed_cloud(case):
    mutate, field = MALFORMED[case]
    message = mutate(_good_cloud())
    with pytest.raises(conv.MessageError) as error:
        conv.cloud_to_points(message, topic='/bunny/coarse_state')
    assert error.value.field == field
    assert str(error.value).startswith('/bunny/coarse_state: ')


def test_parser_refuses_wrong_count_and_type():
    with pytest.raises(conv.MessageError) as error:
        conv.cloud_to_points(_good_cloud(), expected_count=7)
    assert error.value.field == 'width*height' and error.value.value == 6
    with pytest.raises(conv.MessageError, match='too many'):
        conv.cloud_to_array(_good_cloud(), 'xyz', max_points=5)
    with pytest.raises(conv.MessageError, match='PointCloud2'):
        conv.cloud_to_points(Mesh())


def test_parsed_array_is_independent_of_message():
    message = _good_cloud()
    decoded = conv.cloud_to_points(message)
    assert decoded.flags.owndata and decoded.flags.c_contiguous
    before = decoded.copy()
    message.data = bytes(len(message.data))
    np.testing.assert_array_equal(decoded, before)


# ---------------------------------------------------------------------------------------------
# Mesh


def _grid_mesh(columns=20, rows=15):
    x, y = np.meshgrid(np.arange(columns, dtype=float), np.arange(rows, dtype=float))
    vertices = np.column_stack((x.ravel() * 0.01, y.ravel() * 0.01, np.sin(x.ravel())))
    faces = []
    for row in range(rows - 1):
        for column in range(columns - 1):
            a = row * columns + column
            faces += [(a, a + 1, a + columns), (a + 1, a + columns + 1, a + columns)]
    return vertices, np.array(faces, dtype=np.int64)


def test_fast_mesh_serializes_identically_to_naive_constructors():
    vertices, faces = _grid_mesh()
    fast = conv.mesh_topology(vertices, faces)
    naive = conv.mesh_topology(vertices, faces, fast=False)
    assert serialize_message(fast) == serialize_message(naive)
    decoded_vertices, decoded_faces = conv.mesh_to_arrays(fast)
    np.testing.assert_array_equal(decoded_vertices, vertices)
    np.testing.assert_array_equal(decoded_faces, faces)


def test_mesh_does_not_alias_caller_arrays():
    vertices, faces = _grid_mesh(4, 4)
    message = conv.mesh_topology(vertices, faces)
    faces[:] = 0
    vertices[:] = 7.0
    decoded_vertices, decoded_faces = conv.mesh_to_arrays(message)
    assert decoded_faces.max() > 0
    assert decoded_vertices.max() < 7.0


@pytest.mark.parametrize('mutate, field', [
    (lambda v, f: (v, f + 1), 'faces'),  # index == len(vertices)
    (lambda v, f: (v, f - 1), 'faces'),  # index -1
    (lambda v, f: (v, f.astype(float)), 'faces'),
    (lambda v, f: (v, f[:, :2]), 'faces'),
    (lambda v, f: (np.where(np.arange(v.size).reshape(v.shape) == 4, np.nan, v), f),
     'vertices[1][1]'),
])
def test_mesh_refuses_bad_input(mutate, field):
    vertices, faces = _grid_mesh(3, 3)
    vertices, faces = mutate(vertices, faces)
    with pytest.raises(conv.MessageError) as error:
        conv.mesh_topology(vertices, faces, topic='/bunny/mesh')
    assert error.value.field == field


# ---------------------------------------------------------------------------------------------
# Markers


def test_sphere_markers_draw_each_sphere_once_in_its_colour():
    rng = np.random.default_rng(3)
    centres = rng.random((200, 3))
    radii = 0.01 * np.exp(rng.random(200) * 2.0)
    colliding = rng.random(200) < 0.2
    resolution = 0.05
    array = conv.sphere_markers(header(), 'bunny', centres, radii, colliding,
                                radius_resolution=resolution)
    first, *lists = array.markers
    assert first.action == Marker.DELETEALL and first.ns == 'bunny'
    assert len({marker.id for marker in lists}) == len(lists)
    assert all(m.type == Marker.SPHERE_LIST and m.ns == 'bunny' for m in lists)
    drawn = {}
    for marker in lists:
        red = (marker.color.r, marker.color.g, marker.color.b) == conv.CONTACT_COLOUR[:3]
        for point in marker.points:
            key = (point.x, point.y, point.z)
            assert key not in drawn
            drawn[key] = (red, marker.scale.x / 2.0)
    assert len(drawn) == 200
    for centre, radius, hit in zip(centres, radii, colliding):
        red, drawn_radius = drawn[tuple(centre)]
        assert red == hit
        assert radius * (1 - 1e-9) <= drawn_radius <= radius * (1 + resolution) * (1 + 1e-9)


def test_sphere_markers_without_free_spheres_and_clear():
    centres = random_points(10)
    colliding = np.arange(10) < 3
    array = conv.sphere_markers(header(), 'dragon', centres, np.full(10, 0.02), colliding,
                                show_free=False)
    assert sum(len(m.points) for m in array.markers) == 3
    cleared = conv.clear_markers(header(), 'dragon')
    assert [(m.action, m.ns) for m in cleared.markers] == [(Marker.DELETEALL, 'dragon')]


@pytest.mark.parametrize('radii, field', [
    (np.array([0.1, 0.0, 0.1]), 'radii[1]'),
    (np.array([0.1, -0.2, 0.1]), 'radii[1]'),
    (np.array([0.1, np.nan, 0.1]), 'radii[1]'),
    (np.array([0.1, 0.1]), 'radii'),
])
def test_sphere_markers_refuse_bad_radii(radii, field):
    with pytest.raises(conv.MessageError) as error:
        conv.sphere_markers(header(), 'bunny', random_points(3), radii)
    assert error.value.field == field


def test_surface_marker_lists_every_triangle_corner_in_order():
    vertices = random_points(6)
    triangles = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0]])
    marker = conv.surface_marker(header(), 'block', vertices, triangles, (0.1, 0.2, 0.3, 0.8))
    assert marker.type == Marker.TRIANGLE_LIST and marker.action == Marker.ADD
    assert marker.ns == 'block' and marker.id == 0 and marker.pose.orientation.w == 1.0
    corners = np.array([[p.x, p.y, p.z] for p in marker.points])
    np.testing.assert_array_equal(corners, vertices[triangles.reshape(-1)])
    assert marker.color.a == pytest.approx(0.8) and marker.scale.x == 1.0


@pytest.mark.parametrize('vertices, triangles, field', [
    (np.array([[0.0, 0.0, np.nan], [1, 0, 0], [0, 1, 0]]), [[0, 1, 2]], 'vertices[0][2]'),
    (np.eye(3), [[0, 1, 3]], 'triangles'),
    (np.eye(3), [[0, 1]], 'triangles'),
    (np.eye(3), [[0.0, 1.0, 2.0]], 'triangles'),
])
def test_surface_marker_refuses_bad_geometry(vertices, triangles, field):
    with pytest.raises(conv.MessageError) as error:
        conv.surface_marker(header(), 'block', vertices, np.asarray(triangles))
    assert error.value.field == field

# ---------------------------------------------------------------------------------------------
# Wrench, pose, diagnostics


def test_wrench_round_trip_and_refusal():
    message = conv.wrench_stamped(header(), [1.0, -2.0, 3.5], [0.0, 0.25, -1.0])
    force, torque = conv.wrench_to_arrays(message)
    np.testing.assert_array_equal(force, [1.0, -2.0, 3.5])
    np.testing.assert_array_equal(torque, [0.0, 0.25, -1.0])
    with pytest.raises(conv.MessageError) as error:
        conv.wrench_stamped(header(), [1.0, np.nan, 0.0], [0.0, 0.0, 0.0])
    assert error.value.field == 'wrench.force[1]'
    message.wrench.torque.z = math.inf
    with pytest.raises(conv.MessageError, match='torque'):
        conv.wrench_to_arrays(message, topic='/tool/wrench')


def test_pose_round_trip_normalizes_near_unit_quaternions():
    half = math.sqrt(0.5)
    message = conv.arrays_to_pose([0.1, 0.2, 0.3], [0.0, 0.0, half, half * 1.0004], header())
    position, quaternion = conv.pose_to_arrays(message, expected_frame='world')
    np.testing.assert_array_equal(position, [0.1, 0.2, 0.3])
    assert abs(np.linalg.norm(quaternion) - 1.0) < 1e-15
    np.testing.assert_allclose(quaternion, [0.0, 0.0, half, half], atol=3e-4)


@pytest.mark.parametrize('orientation, position, frame, field', [
    ((0.0, 0.0, 0.0, 1.1), (0.0, 0.0, 0.0), 'world', 'pose.orientation'),
    ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 'world', 'pose.orientation'),
    ((0.0, math.nan, 0.0, 1.0), (0.0, 0.0, 0.0), 'world', 'pose.orientation[1]'),
    ((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, math.inf), 'world', 'pose.position[2]'),
    ((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 'tool0', 'header.frame_id'),
])
def test_pose_refusals(orientation, position, frame, field):
    message = PoseStamped(header=conv.make_header(frame, 0))
    message.pose.position.x, message.pose.position.y, message.pose.position.z = position
    o = message.pose.orientation
    o.x, o.y, o.z, o.w = orientation
    with pytest.raises(conv.MessageError) as error:
        conv.pose_to_arrays(message, topic='/tool/pose_command', expected_frame='world')
    assert error.value.field == field


def test_diagnostics_format_and_parse():
    values = {'time_used': 0.00123, 'interrupted': True, 'pair_list': np.int64(42),
              'level_reached': 2, 'mode': 'lockstep', 'ratio': np.float32(0.5)}
    status = conv.diagnostic_status('dftc collision', values, level=1, message='interrupted',
                                    hardware_id='bunny')
    array = conv.diagnostic_array(header(), [status])
    assert array.status[0] is status
    assert conv.status_level(status) == 1
    parsed = conv.status_values(status)
    assert list(parsed) == list(values)
    assert parsed['interrupted'] == 'true' and parsed['mode'] == 'lockstep'
    assert int(parsed['pair_list']) == 42 and int(parsed['level_reached']) == 2
    assert float(parsed['time_used']) == 0.00123 and float(parsed['ratio']) == 0.5


@pytest.mark.parametrize('values, level, match', [
    ({'overshoot': math.nan}, 0, 'overshoot'),
    ({'overshoot': math.inf}, 0, 'overshoot'),
    ({'spheres': [1, 2]}, 0, 'unsupported'),
    ({}, 7, 'level'),
    ({}, True, 'level'),
])
def test_diagnostics_refusals(values, level, match):
    with pytest.raises(conv.MessageError, match=match):
        conv.diagnostic_status('x', values, level=level)


# ---------------------------------------------------------------------------------------------
# Through a real publisher and subscriber, in process


def test_large_force_cloud_round_trip_through_pubsub(ros):
    count = 120_000
    points = random_points(count)
    forces = random_points(count, seed=11, scale=50.0)
    publisher_node = ros.node('cloud_source')
    subscriber_node = ros.node('cloud_sink')
    received = []
    subscriber_node.create_subscription(PointCloud2, 'forces', received.append,
                                        qos.dense_cloud_qos())
    publisher = publisher_node.create_publisher(PointCloud2, 'forces', qos.dense_cloud_qos())
    assert ros.wait_for_subscribers(publisher)
    message = conv.forces_to_cloud(points, forces, header(42), topic='forces')
    publisher.publish(message)
    assert ros.spin_until(lambda: received, timeout_sec=10.0)
    decoded_points, decoded_forces = conv.cloud_to_forces(received[0], topic='forces',
                                                          expected_count=count)
    np.testing.assert_array_equal(decoded_points, points.astype(np.float32))
    np.testing.assert_array_equal(decoded_forces, forces.astype(np.float32))
    assert conv.time_to_nanoseconds(received[0].header.stamp) == 42


def test_malformed_clouds_are_dropped_and_good_ones_still_decoded(ros):
    """A subscriber that decodes with cloud_to_points logs and drops bad clouds, keeps going."""
    source = ros.node('bad_source')
    sink = ros.node('strict_sink')
    accepted, refused = [], []

    def on_cloud(message):
        try:
            accepted.append(conv.cloud_to_points(message, topic='state', expected_count=6))
        except conv.MessageError as error:
            refused.append(error)

    sink.create_subscription(PointCloud2, 'state', on_cloud, qos.state_qos())
    publisher = source.create_publisher(PointCloud2, 'state', qos.state_qos())
    assert ros.wait_for_subscribers(publisher)
    nan_cloud = _with_value(_good_cloud(), 2, 0, np.nan)
    short_cloud = _good_cloud()
    short_cloud.data = bytes(short_cloud.data)[:-8]
    wrong_fields = _set_field(_good_cloud(), 'y', name='v')
    good = _good_cloud()
    for message in (nan_cloud, short_cloud, wrong_fields, good):
        publisher.publish(message)
        count = len(accepted) + len(refused)
        assert ros.spin_until(lambda: len(accepted) + len(refused) > count, timeout_sec=5.0)
    assert [error.field for error in refused] == ['data[2].x', 'data', 'fields']
    assert len(accepted) == 1
    np.testing.assert_array_equal(accepted[0], conv.cloud_to_points(good))
