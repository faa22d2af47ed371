"""Fuzzing of every message parser (issue 11 item 4): a clean refusal or a valid result.

Hypothesis builds arbitrary PointCloud2 layouts (field names, offsets, datatypes, counts,
steps, sizes, byte orders, bytes), poses, stamps and parameter values. Each parser must either
return finite values of the documented shape or raise its documented refusal
(:class:`MessageError`, :class:`CommandRefused`, a reason string): never another exception,
never NaN or inf. Example counts are modest and there is no per-example deadline, so the run
stays short and does not flake on a loaded machine.
"""

import math

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402, I100
from dftc_ros.core.limits import CommandRefused  # noqa: E402
from dftc_ros.core.world import PosedBody  # noqa: E402
from dftc_ros.nodes import collision_node, physics_node  # noqa: E402
from dftc_ros.nodes import conversions as conv  # noqa: E402
from dftc_ros.nodes import input_limits  # noqa: E402
from dftc_ros.nodes.message_error import MessageError  # noqa: E402
from dftc_ros.nodes.scene_messages import MAX_SHARDS, SceneForcesReader  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneForcesWriter, SceneRows  # noqa: E402
from dftc_ros.nodes.scene_messages import SceneStateReader, SceneStateWriter  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402

FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
NAMES = st.sampled_from(['x', 'y', 'z', 'vx', 'vy', 'vz', 'fx', 'fy', 'fz', 'rgb', '',
                         'object', 'shard', 'shards'])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def point_fields(draw):
    return PointField(name=draw(NAMES), offset=draw(st.integers(0, 80)),
                      datatype=draw(st.integers(0, 9)), count=draw(st.integers(0, 3)))


@st.composite
def clouds(draw):
    """Return an arbitrary PointCloud2: often well formed, often subtly not."""
    message = PointCloud2()
    if draw(st.booleans()):  # a well-formed layout, then perturbed
        names = draw(st.sampled_from([conv.STATE_FIELDS, conv.FORCE_FIELDS,
                                      conv.POINT_FIELDS]))
        kind = draw(st.sampled_from([(PointField.FLOAT32, 4), (PointField.FLOAT64, 8)]))
        fields = [PointField(name=n, offset=i * kind[1], datatype=kind[0], count=1)
                  for i, n in enumerate(names)]
        point_step = kind[1] * len(names) + draw(st.integers(0, 8))
    else:
        fields = draw(st.lists(point_fields(), max_size=8))
        point_step = draw(st.integers(0, 80))
    message.fields = fields
    message.width = draw(st.integers(0, 6))
    message.height = draw(st.integers(0, 3))
    message.point_step = point_step
    natural = message.width * point_step
    message.row_step = draw(st.one_of(st.just(natural), st.integers(0, 600)))
    message.is_bigendian = draw(st.booleans())
    size = message.row_step * message.height
    if draw(st.booleans()):
        data = draw(st.binary(min_size=size, max_size=size))
    else:
        data = draw(st.binary(max_size=600))
    if draw(st.booleans()) and len(data) == size and size:  # plausible little numbers
        values = draw(st.lists(st.floats(-1.0, 1.0), min_size=size // 8, max_size=size // 8))
        data = np.asarray(values, dtype='<f8').tobytes() + bytes(size - 8 * len(values))
    message.data = data
    return message


@FUZZ
@given(clouds(), st.sampled_from([conv.STATE_FIELDS, conv.FORCE_FIELDS, conv.POINT_FIELDS]),
       st.one_of(st.none(), st.integers(0, 20)), st.booleans())
def test_point_cloud_parser_refuses_cleanly_or_returns_finite_points(
        message, fields, expected_count, extra):
    try:
        table = conv.cloud_to_array(message, fields, topic='/fuzz',
                                    expected_count=expected_count, allow_extra_fields=extra)
    except conv.MessageError as error:
        assert str(error).startswith('/fuzz: ')
        return
    assert table.dtype == np.float64 and table.shape == (message.width * message.height,
                                                         len(fields))
    assert np.isfinite(table).all()
    if expected_count is not None:
        assert table.shape[0] == expected_count


LIMITS = {'max_coordinate': 1e4, 'max_state_speed': 1e4, 'max_force_per_vertex': 100.0,
          'max_frame_id_length': 256}


@FUZZ
@given(clouds())
def test_state_and_force_inputs_pass_the_bounds_or_are_refused(message):
    for decode, check in ((conv.cloud_to_state, input_limits.check_state),
                          (conv.cloud_to_forces, None)):
        try:
            first, second = decode(message, '/fuzz')
            if check is not None:
                check(first, second, LIMITS, '/fuzz')
            else:
                input_limits.check_positions(first, LIMITS, '/fuzz')
                input_limits.check_forces(second, LIMITS, '/fuzz')
        except conv.MessageError:
            continue
        assert np.abs(first).max(initial=0.0) <= 1e4
        assert np.isfinite(second).all()


@st.composite
def poses(draw):
    message = PoseStamped()
    message.header.frame_id = draw(st.one_of(st.just('world'), st.text(max_size=300)))
    message.header.stamp = Time(sec=draw(st.integers(0, 2 ** 31 - 1)),
                                nanosec=draw(st.integers(0, 2 ** 32 - 1)))
    p, o = message.pose.position, message.pose.orientation
    p.x, p.y, p.z = (draw(st.one_of(ANY_FLOAT, st.floats(-0.1, 0.1))) for _ in range(3))
    unit = draw(st.booleans())
    if unit:
        angle = draw(st.floats(-3.2, 3.2))
        o.x, o.y, o.z, o.w = 0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)
    else:
        o.x, o.y, o.z, o.w = (draw(ANY_FLOAT) for _ in range(4))
    return message


@FUZZ
@given(st.lists(poses(), min_size=1, max_size=6))
def test_pose_commands_give_a_finite_bounded_twist_or_are_refused(messages):
    body = PosedBody(np.eye(3) * 0.01, (0.0, 0.0, 0.1), (0.0, 0.0, 0.0, 1.0), name='tool')
    params = {'max_frame_id_length': 256}
    for message in messages:
        try:
            input_limits.check_frame(message.header.frame_id, 'world', params, '/fuzz', 'pose')
            position, orientation = conv.pose_to_arrays(message, '/fuzz')
            stamp = conv.time_to_nanoseconds(message.header.stamp, '/fuzz')
            input_limits.check_positions(position, {'max_coordinate': 1e4}, '/fuzz')
            body.command(position, orientation, stamp * 1e-9 if stamp else None)
        except (conv.MessageError, CommandRefused) as error:
            assert len(str(error)) < 1000  # short enough to log
            continue
        assert np.isfinite(body.positions).all() and np.isfinite(body.velocities).all()
        assert np.linalg.norm(body.linear) <= body.limits.max_speed * (1 + 1e-9)
        assert np.linalg.norm(body.angular) <= body.limits.max_angular_speed * (1 + 1e-9)
        body.advance(0.001)


SPECS = {spec.name: spec for spec in physics_node.PHYSICS_PARAMETERS
         + collision_node.COLLISION_PARAMETERS}
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2 ** 70, 2 ** 70), ANY_FLOAT,
                   st.text(max_size=20), st.lists(st.integers(-5, 5), max_size=3),
                   st.lists(ANY_FLOAT, max_size=3))


@FUZZ
@given(st.sampled_from(sorted(SPECS)), VALUES)
def test_parameter_values_are_judged_never_raise(name, value):
    spec = SPECS[name]
    coerced = spec.coerce(value)
    reason = spec.check(coerced)
    if reason is not None:
        assert isinstance(reason, str) and reason
        return
    # an array parameter (e.g. shard [k, n]) is judged element by element
    for item in (list(coerced) if spec.is_array else [coerced]):
        assert isinstance(item, spec.scalar_type) and not isinstance(item, bool) or (
            spec.scalar_type is bool)
        if isinstance(item, float):
            assert math.isfinite(item)
        if spec.minimum is not None:
            assert item >= spec.minimum
        if spec.maximum is not None:
            assert item <= spec.maximum


#: A scene of three objects, two with a sphere tree (scene indices 0 and 2, 3 and 2 vertices).
ROWS = SceneRows([0, 2], [3, 2])
BIG_FLOAT = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def scene_messages(draw, forces):
    """Return bytes: a valid scene_state / scene_forces message, mutated, or arbitrary."""
    kind = draw(st.sampled_from(['valid', 'mutated', 'cloud', 'random']))
    if kind == 'random':
        return draw(st.binary(max_size=600))
    if kind == 'cloud':  # an arbitrary layout through rclpy's own serializer
        return serialize_message(draw(clouds()))
    frame = draw(st.one_of(st.just('world'), st.text(max_size=300)))
    stamp = draw(st.integers(0, 2 ** 31 * 10 ** 9 - 1))
    arrays = [[np.asarray(draw(st.lists(st.one_of(BIG_FLOAT, st.floats(-0.1, 0.1)),
                                        min_size=3 * n, max_size=3 * n))).reshape(n, 3)
               if i in ROWS.indices else np.zeros((0, 3)) for i, n in enumerate([3, 1, 2])]
              for _ in range(2)]
    if forces:
        shards = draw(st.integers(1, 4))
        writer = SceneForcesWriter(ROWS, frame, '/fuzz', draw(st.integers(0, shards - 1)),
                                   shards)
        data = bytearray(writer.serialize(stamp, arrays[0]))
    else:
        data = bytearray(SceneStateWriter(ROWS, frame, '/fuzz').serialize(stamp, *arrays))
    if kind == 'mutated':
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        cut = draw(st.one_of(st.none(), st.integers(0, len(data))))
        if cut is not None:
            data = data[:cut] + draw(st.binary(max_size=16))
    return bytes(data)


@FUZZ
@given(scene_messages(forces=False))
def test_scene_state_reader_refuses_cleanly_or_returns_finite_bounded_states(data):
    try:
        stamp, frame, positions, velocities = SceneStateReader(ROWS, '/fuzz').parse(data)
        input_limits.check_frame(frame, 'world', LIMITS, '/fuzz', 'state')
        for p, v in zip(positions, velocities):
            input_limits.check_state(p, v, LIMITS, '/fuzz')
    except MessageError as error:
        assert str(error).startswith('/fuzz: ') and len(str(error)) < 1000
        return
    assert stamp >= 0 and frame == 'world'
    assert [p.shape for p in positions] == [(3, 3), (2, 3)]
    assert [v.shape for v in velocities] == [(3, 3), (2, 3)]
    for p, v in zip(positions, velocities):
        assert np.abs(p).max() <= 1e4 and np.abs(v).max() <= 1e4


@FUZZ
@given(scene_messages(forces=True))
def test_scene_forces_reader_refuses_cleanly_or_returns_finite_bounded_forces(data):
    try:
        stamp, frame, forces, shard, shards = SceneForcesReader(ROWS, '/fuzz').parse(data)
        input_limits.check_frame(frame, 'world', LIMITS, '/fuzz', 'forces')
        for values in forces:
            input_limits.check_forces(values, LIMITS, '/fuzz')
    except MessageError as error:
        assert str(error).startswith('/fuzz: ') and len(str(error)) < 1000
        return
    assert stamp >= 0 and frame == 'world' and 0 <= shard < shards <= MAX_SHARDS
    assert [f.shape for f in forces] == [(3, 3), (2, 3)]
    for values in forces:
        assert np.isfinite(values).all()
        assert np.linalg.norm(values, axis=1).max() <= 100.0
