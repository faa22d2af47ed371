"""``sensor_msgs/PointCloud2`` messages built from and decoded into numpy arrays.

Vertex positions, per-vertex forces and coarse states travel as PointCloud2 whose ``data`` is
one ``array.array('B')`` filled by numpy (about 0.5 ms for 50k points). The parsers check the
whole layout first and raise :class:`MessageError` naming topic, field, value and expectation.
For the serialized (CDR bytes) form of the same clouds see :mod:`dftc_ros.nodes.codec`.
"""

import array
from typing import Any, Mapping, Optional, Sequence, Tuple

from dftc_ros.nodes.message_error import MessageError
import numpy as np
from sensor_msgs.msg import PointCloud2
from sensor_msgs.msg import PointField
from std_msgs.msg import Header

#: Field names of a per-vertex force cloud: position (m) then force (N).
FORCE_FIELDS = ('x', 'y', 'z', 'fx', 'fy', 'fz')
#: Field names of a coarse-state cloud: position (m) then velocity (m/s) of each vertex.
STATE_FIELDS = ('x', 'y', 'z', 'vx', 'vy', 'vz')
POINT_FIELDS = ('x', 'y', 'z')

_FLOAT_TYPES = {
    PointField.FLOAT32: np.dtype(np.float32),
    PointField.FLOAT64: np.dtype(np.float64),
}
_FLOAT_TYPE_NAMES = 'FLOAT32 (7) or FLOAT64 (8)'


def arrays_to_cloud(header: Header, names: Sequence[str], columns: np.ndarray,
                    dtype=np.float32, topic: str = '') -> PointCloud2:
    """Build an unorganized ``sensor_msgs/PointCloud2`` from one row per point.

    Args:
        header: stamp and frame of the cloud.
        names: the K field names, in column order (for example ``('x', 'y', 'z')``).
        columns: (N, K) array-like of floats, one row per point, SI units.
        dtype: ``numpy.float32`` (default, what RViz expects) or ``numpy.float64``.
        topic: named in errors.

    Returns:
        A cloud with height 1, width N, little-endian FLOAT32/FLOAT64 fields at consecutive
        offsets, ``point_step = K * itemsize`` and ``is_dense`` True.

    Raises:
        MessageError: on a shape mismatch, duplicate names, or a value that is not finite
            after conversion to ``dtype`` (a float64 above 3.4e38 becomes inf in float32).

    """
    names = tuple(str(name) for name in names)
    if not names or len(set(names)) != len(names):
        raise MessageError(topic, 'fields', 'field names must be unique and non-empty', names)
    dtype = np.dtype(dtype)
    datatype = {np.dtype(np.float32): PointField.FLOAT32,
                np.dtype(np.float64): PointField.FLOAT64}.get(dtype)
    if datatype is None:
        raise MessageError(topic, 'dtype', 'unsupported point dtype', str(dtype),
                           'float32 or float64')
    source = np.asarray(columns)
    if source.ndim != 2 or source.shape[1] != len(names):
        raise MessageError(topic, 'points', 'wrong array shape', source.shape,
                           f'(N, {len(names)}) for fields {names}')
    count = source.shape[0]
    itemsize = dtype.itemsize
    point_step = itemsize * len(names)
    # One buffer, written in place by numpy: no intermediate bytes object, and an
    # array.array is stored by the generated setter without per-byte checks.
    data = array.array('B', b'\0') * (count * point_step)
    if count:
        view = np.frombuffer(data, dtype=dtype.newbyteorder('<')).reshape(count, len(names))
        try:
            with np.errstate(over='ignore', invalid='ignore'):  # checked just below
                view[...] = source
        except (TypeError, ValueError) as error:
            raise MessageError(topic, 'points', f'not numeric ({error})') from None
        if not np.isfinite(view).all():
            row, column = (int(i) for i in np.argwhere(~np.isfinite(view))[0])
            raise MessageError(topic, f'points[{row}].{names[column]}',
                               'value is not finite', float(source[row, column]),
                               f'a finite number representable as {dtype}')
        del view  # release the buffer export so the array.array may be resized later
    message = PointCloud2()
    message.header = header
    message.height = 1
    message.width = count
    message.fields = [PointField(name=name, offset=index * itemsize, datatype=datatype, count=1)
                      for index, name in enumerate(names)]
    message.is_bigendian = False
    message.point_step = point_step
    message.row_step = point_step * count
    message.data = data
    message.is_dense = True
    return message


def points_to_cloud(points, header: Header,
                    extra_fields: Optional[Mapping[str, Any]] = None,
                    dtype=np.float32, topic: str = '') -> PointCloud2:
    """Build a PointCloud2 with fields x y z (and optional extra scalar fields).

    Args:
        points: (N, 3) float array-like, metres.
        header: stamp and frame.
        extra_fields: optional mapping of field name to an (N,) array-like, appended after
            x y z in mapping order (for example ``{'fx': ..., 'fy': ..., 'fz': ...}``).
        dtype: ``numpy.float32`` (default) or ``numpy.float64``.
        topic: named in errors.

    Raises:
        MessageError: see :func:`arrays_to_cloud`.

    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise MessageError(topic, 'points', 'wrong array shape', points.shape, '(N, 3)')
    if not extra_fields:
        return arrays_to_cloud(header, POINT_FIELDS, points, dtype=dtype, topic=topic)
    names = list(POINT_FIELDS)
    table = np.empty((points.shape[0], 3 + len(extra_fields)), dtype=np.float64)
    table[:, :3] = points
    for index, (name, values) in enumerate(extra_fields.items()):
        values = np.asarray(values)
        if values.shape != (points.shape[0],):
            raise MessageError(topic, f'extra_fields[{name!r}]', 'wrong array shape',
                               values.shape, f'({points.shape[0]},), one value per point')
        table[:, 3 + index] = values
        names.append(name)
    return arrays_to_cloud(header, names, table, dtype=dtype, topic=topic)


def forces_to_cloud(points, forces, header: Header, dtype=np.float32,
                    topic: str = '') -> PointCloud2:
    """Build a per-vertex force cloud with fields x y z fx fy fz.

    Args:
        points: (N, 3) float array-like, vertex positions, metres.
        forces: (N, 3) float array-like, force on each vertex, newtons.
        header: stamp (echo the state answered) and frame.
        dtype: ``numpy.float32`` (default) or ``numpy.float64``.
        topic: named in errors.

    Raises:
        MessageError: see :func:`arrays_to_cloud`.

    """
    points = np.asarray(points)
    forces = np.asarray(forces)
    if points.ndim != 2 or points.shape[1] != 3:
        raise MessageError(topic, 'points', 'wrong array shape', points.shape, '(N, 3)')
    if forces.shape != points.shape:
        raise MessageError(topic, 'forces', 'wrong array shape', forces.shape,
                           f'{points.shape}, one force per point')
    return arrays_to_cloud(header, FORCE_FIELDS, np.hstack((points, forces)), dtype=dtype,
                           topic=topic)


def state_to_cloud(positions, velocities, header: Header, dtype=np.float64,
                   topic: str = '') -> PointCloud2:
    """Build a coarse-state cloud with fields x y z vx vy vz.

    Args:
        positions: (N, 3) float array-like, vertex positions, metres.
        velocities: (N, 3) float array-like, vertex velocities, m/s.
        header: stamp (sim time of the state) and frame.
        dtype: ``numpy.float64`` (default: the closed loop keeps full precision, so a
            penetration of micrometres is not lost to float32 rounding) or ``numpy.float32``.
        topic: named in errors.

    Raises:
        MessageError: see :func:`arrays_to_cloud`.

    """
    positions = np.asarray(positions)
    velocities = np.asarray(velocities)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise MessageError(topic, 'positions', 'wrong array shape', positions.shape, '(N, 3)')
    if velocities.shape != positions.shape:
        raise MessageError(topic, 'velocities', 'wrong array shape', velocities.shape,
                           f'{positions.shape}, one velocity per point')
    return arrays_to_cloud(header, STATE_FIELDS, np.hstack((positions, velocities)),
                           dtype=dtype, topic=topic)


def cloud_to_state(message: PointCloud2, topic: str = '',
                   expected_count: Optional[int] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Decode a state cloud: positions (N, 3) float64 metres, velocities (N, 3) float64 m/s."""
    table = cloud_to_array(message, STATE_FIELDS, topic=topic, expected_count=expected_count)
    return np.ascontiguousarray(table[:, :3]), np.ascontiguousarray(table[:, 3:])


def cloud_to_array(message: PointCloud2, expected_fields: Sequence[str], topic: str = '',
                   expected_count: Optional[int] = None, max_points: Optional[int] = None,
                   allow_extra_fields: bool = False) -> np.ndarray:
    """Decode the named float fields of a PointCloud2, checking everything first.

    Checks, in order: message type; field names (each expected field present exactly once,
    count 1, datatype FLOAT32 or FLOAT64; no other fields unless ``allow_extra_fields``);
    fields fit inside ``point_step`` without overlapping; ``width * height`` against
    ``expected_count`` and ``max_points``; ``row_step >= width * point_step``;
    ``len(data) == row_step * height``; every decoded value finite. Big-endian clouds are
    decoded correctly; padding between fields and at row ends is skipped.

    Args:
        message: the received cloud.
        expected_fields: K field names, in the column order wanted.
        topic: named in errors.
        expected_count: number of points required, or None for any.
        max_points: refuse larger clouds, or None.
        allow_extra_fields: ignore fields not in ``expected_fields`` instead of refusing.

    Returns:
        (N, K) float64 array, C-contiguous, owning its memory (independent of the message).

    Raises:
        MessageError: naming the first defect found.

    """
    if not isinstance(message, PointCloud2):
        raise MessageError(topic, 'type', 'not a sensor_msgs/PointCloud2',
                           type(message).__name__)
    expected_fields = tuple(expected_fields)
    if not expected_fields or len(set(expected_fields)) != len(expected_fields):
        raise MessageError(topic, 'expected_fields', 'must be unique and non-empty',
                           expected_fields)
    fields = list(message.fields)
    names = [field.name for field in fields]
    for name in set(names):
        if names.count(name) > 1:
            raise MessageError(topic, f'fields[{name!r}]', 'field appears more than once',
                               names.count(name), 'exactly once')
    by_name = {field.name: field for field in fields}
    missing = [name for name in expected_fields if name not in by_name]
    if missing:
        raise MessageError(topic, 'fields', f'missing field(s) {missing}', names,
                           f'fields {list(expected_fields)}')
    extra = [name for name in names if name not in expected_fields]
    if extra and not allow_extra_fields:
        raise MessageError(topic, 'fields', f'unexpected field(s) {extra}', names,
                           f'exactly the fields {list(expected_fields)}')
    point_step = int(message.point_step)
    byte_order = '>' if message.is_bigendian else '<'
    # Every declared field must be well formed and lie inside the point (also the ignored
    # ones: a malformed layout means the publisher and we disagree about the bytes).
    spans = []
    for field in fields:
        label = f'fields[{field.name!r}]'
        if field.datatype not in _FLOAT_TYPES and field.name in expected_fields:
            raise MessageError(topic, label + '.datatype', 'unsupported datatype',
                               field.datatype, _FLOAT_TYPE_NAMES)
        if field.count != 1 and field.name in expected_fields:
            raise MessageError(topic, label + '.count', 'wrong element count', field.count, '1')
        size = _DATATYPE_SIZES.get(field.datatype)
        if size is None:
            raise MessageError(topic, label + '.datatype', 'unknown PointField datatype',
                               field.datatype, 'one of 1..8')
        end = field.offset + size * max(int(field.count), 1)
        if end > point_step:
            raise MessageError(topic, label + '.offset', 'field extends past point_step',
                               field.offset, f'offset + {size * max(field.count, 1)} <= '
                               f'point_step {point_step}')
        spans.append((int(field.offset), end, field.name))
    spans.sort()
    for (_, end, name), (start, _, next_name) in zip(spans, spans[1:]):
        if start < end:
            raise MessageError(topic, f'fields[{next_name!r}].offset',
                               f'overlaps field {name!r}', start, f'offset >= {end}')
    width = int(message.width)
    height = int(message.height)
    count = width * height
    if expected_count is not None and count != expected_count:
        raise MessageError(topic, 'width*height', 'wrong number of points', count,
                           f'{expected_count} (width {width} x height {height})')
    if max_points is not None and count > max_points:
        raise MessageError(topic, 'width*height', 'too many points', count,
                           f'at most {max_points}')
    data = message.data
    if count == 0:
        if len(data) != int(message.row_step) * height:
            raise MessageError(topic, 'data', 'data length does not match row_step * height',
                               len(data), f'{int(message.row_step) * height} bytes')
        return np.empty((0, len(expected_fields)), dtype=np.float64)
    if point_step <= 0:
        raise MessageError(topic, 'point_step', 'must be positive', point_step)
    row_step = int(message.row_step)
    if row_step < width * point_step:
        raise MessageError(topic, 'row_step', 'shorter than width * point_step', row_step,
                           f'>= {width * point_step} ({width} x {point_step})')
    if len(data) != row_step * height:
        raise MessageError(topic, 'data', 'data length does not match row_step * height',
                           len(data), f'{row_step * height} bytes ({row_step} x {height})')
    raw = np.frombuffer(data, dtype=np.uint8)
    if row_step != width * point_step:
        raw = np.ascontiguousarray(raw.reshape(height, row_step)[:, :width * point_step])
        raw = raw.reshape(-1)
    kinds = [_FLOAT_TYPES[by_name[name].datatype].newbyteorder(byte_order)
             for name in expected_fields]
    offsets = [int(by_name[name].offset) for name in expected_fields]
    itemsize = kinds[0].itemsize
    packed = (all(kind == kinds[0] for kind in kinds)
              and offsets == [index * itemsize for index in range(len(offsets))]
              and point_step == itemsize * len(offsets))
    if packed:  # one strided cast, the layout we publish
        result = raw.view(kinds[0]).reshape(count, len(offsets)).astype(np.float64)
    else:
        layout = np.dtype({'names': list(expected_fields), 'formats': kinds,
                           'offsets': offsets, 'itemsize': point_step})
        records = raw.view(layout)
        result = np.empty((count, len(expected_fields)), dtype=np.float64)
        for column, name in enumerate(expected_fields):
            result[:, column] = records[name]
    if not np.isfinite(result).all():
        row, column = (int(i) for i in np.argwhere(~np.isfinite(result))[0])
        raise MessageError(topic, f'data[{row}].{expected_fields[column]}',
                           'value is not finite', float(result[row, column]), 'a finite number')
    return result


_DATATYPE_SIZES = {
    PointField.INT8: 1, PointField.UINT8: 1, PointField.INT16: 2, PointField.UINT16: 2,
    PointField.INT32: 4, PointField.UINT32: 4, PointField.FLOAT32: 4, PointField.FLOAT64: 8,
}


def cloud_to_points(message: PointCloud2, topic: str = '',
                    expected_count: Optional[int] = None,
                    allow_extra_fields: bool = False) -> np.ndarray:
    """Decode fields x y z of a cloud: (N, 3) float64, metres. See :func:`cloud_to_array`."""
    return cloud_to_array(message, POINT_FIELDS, topic=topic, expected_count=expected_count,
                          allow_extra_fields=allow_extra_fields)


def cloud_to_forces(message: PointCloud2, topic: str = '',
                    expected_count: Optional[int] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Decode a force cloud: positions (N, 3) float64 metres, forces (N, 3) float64 newtons."""
    table = cloud_to_array(message, FORCE_FIELDS, topic=topic, expected_count=expected_count)
    return np.ascontiguousarray(table[:, :3]), np.ascontiguousarray(table[:, 3:])
