"""Fast, strict conversions between numpy arrays and the ROS messages dftc_ros uses.

Hot-path rule: never build one Python message object per element where a byte buffer will do.
Vertex positions and per-vertex forces travel as ``sensor_msgs/PointCloud2`` whose ``data`` is
one ``array.array('B')`` filled by numpy (about 0.5 ms for 50k points). Messages that have no
byte form (``shape_msgs/Mesh``, marker point lists) are built by writing the generated classes'
slots directly, which skips the per-field checks of the generated setters (see
``mesh_topology``); they are meant to be built rarely (the topology is latched once).

Every parser validates what arrives and raises :class:`MessageError` naming the topic, the
field, the offending value and what was expected; a node logs it and drops the message.
Every builder refuses non-finite values, so no NaN or inf is ever published.

Conventions: positions in metres, forces in newtons, torques in newton-metres, time stamps as
integer nanoseconds, quaternions as ``(x, y, z, w)`` (the ROS order).
"""

import array
import math
from numbers import Integral, Real
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from dftc_ros.core.errors import DftcError
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import Point
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Vector3
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from sensor_msgs.msg import PointField
from shape_msgs.msg import Mesh
from shape_msgs.msg import MeshTriangle
from std_msgs.msg import ColorRGBA
from std_msgs.msg import Header
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

NANOSECONDS_PER_SECOND = 1_000_000_000
#: Largest stamp builtin_interfaces/Time can hold (sec is int32).
MAX_STAMP_NANOSECONDS = (2 ** 31 - 1) * NANOSECONDS_PER_SECOND + NANOSECONDS_PER_SECOND - 1

#: Field names of a per-vertex force cloud: position (m) then force (N).
FORCE_FIELDS = ('x', 'y', 'z', 'fx', 'fy', 'fz')
#: Field names of a coarse-state cloud: position (m) then velocity (m/s) of each vertex.
STATE_FIELDS = ('x', 'y', 'z', 'vx', 'vy', 'vz')
POINT_FIELDS = ('x', 'y', 'z')

#: RGBA in [0, 1]: colliding spheres are red, as in the paper's Fig. 9.
CONTACT_COLOUR = (1.0, 0.0, 0.0, 0.9)
#: RGBA of spheres that touch nothing (translucent blue).
FREE_COLOUR = (0.2, 0.5, 1.0, 0.25)

_FLOAT_TYPES = {
    PointField.FLOAT32: np.dtype(np.float32),
    PointField.FLOAT64: np.dtype(np.float64),
}
_FLOAT_TYPE_NAMES = 'FLOAT32 (7) or FLOAT64 (8)'


class MessageError(DftcError):
    """A message cannot be used (or built): names topic, field, value and what was expected."""

    def __init__(self, topic: str, field: str, problem: str, value: Any = None,
                 expected: str = ''):
        self.topic = topic
        self.field = field
        self.problem = problem
        self.value = value
        self.expected = expected
        message = f'{topic or "<message>"}: {field}: {problem}'
        if value is not None:
            message += f' (got {value!r})'
        if expected:
            message += f'; expected {expected}'
        super().__init__(message)


# ---------------------------------------------------------------------------------------------
# Time and headers


def time_to_nanoseconds(stamp: Time, topic: str = '', field: str = 'header.stamp') -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds (>= 0).

    Raises:
        MessageError: if ``sec`` is negative or ``nanosec`` is not below 1e9.

    """
    if stamp.sec < 0:
        raise MessageError(topic, field + '.sec', 'negative time', stamp.sec, 'sec >= 0')
    if stamp.nanosec >= NANOSECONDS_PER_SECOND:
        raise MessageError(topic, field + '.nanosec', 'not normalized', stamp.nanosec,
                           'nanosec < 1000000000')
    return int(stamp.sec) * NANOSECONDS_PER_SECOND + int(stamp.nanosec)


def nanoseconds_to_time(nanoseconds: int, field: str = 'stamp') -> Time:
    """Return integer nanoseconds (0 .. MAX_STAMP_NANOSECONDS) as ``builtin_interfaces/Time``.

    Raises:
        MessageError: if ``nanoseconds`` is not an integer or is out of range.

    """
    if isinstance(nanoseconds, bool) or not isinstance(nanoseconds, Integral):
        raise MessageError('', field, 'time must be integer nanoseconds', nanoseconds,
                           'an int (use round(seconds * 1e9))')
    nanoseconds = int(nanoseconds)
    if not 0 <= nanoseconds <= MAX_STAMP_NANOSECONDS:
        raise MessageError('', field, 'time out of range', nanoseconds,
                           f'0 .. {MAX_STAMP_NANOSECONDS} ns')
    sec, nanosec = divmod(nanoseconds, NANOSECONDS_PER_SECOND)
    return Time(sec=sec, nanosec=nanosec)


def make_header(frame_id: str, stamp_nanoseconds: int) -> Header:
    """Return a ``std_msgs/Header`` for ``frame_id`` stamped ``stamp_nanoseconds`` (int, ns)."""
    return Header(frame_id=str(frame_id), stamp=nanoseconds_to_time(stamp_nanoseconds))


def clock_message(nanoseconds: int) -> Clock:
    """Return the ``rosgraph_msgs/Clock`` for simulated time ``nanoseconds`` (int, ns)."""
    return Clock(clock=nanoseconds_to_time(nanoseconds, field='clock'))


# ---------------------------------------------------------------------------------------------
# Small validation helpers


def _finite_array(values, shape_tail: Tuple[int, ...], topic: str, field: str) -> np.ndarray:
    """Return ``values`` as a finite float64 array of shape ``(N,) + shape_tail`` (or exact)."""
    try:
        result = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise MessageError(topic, field, f'not a numeric array ({error})') from None
    expected_ndim = len(shape_tail) + 1
    if result.ndim != expected_ndim or result.shape[1:] != shape_tail:
        raise MessageError(topic, field, 'wrong array shape', result.shape,
                           'shape (N, ' + ', '.join(map(str, shape_tail)) + ')'
                           if shape_tail else 'shape (N,)')
    _require_finite(result, topic, field)
    return result


def _require_finite(values: np.ndarray, topic: str, field: str) -> None:
    """Raise MessageError naming the first non-finite entry of ``values``."""
    if values.size and not np.isfinite(values).all():
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(values))[0])
        location = ''.join(f'[{i}]' for i in index)
        raise MessageError(topic, field + location, 'value is not finite',
                           float(values[index]), 'a finite number')


def _vector(values, length: int, topic: str, field: str) -> np.ndarray:
    """Return ``values`` as a finite float64 vector of ``length`` entries."""
    try:
        result = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise MessageError(topic, field, f'not a numeric vector ({error})') from None
    if result.shape != (length,):
        raise MessageError(topic, field, 'wrong vector shape', result.shape, f'({length},)')
    _require_finite(result, topic, field)
    return result


# ---------------------------------------------------------------------------------------------
# PointCloud2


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


# ---------------------------------------------------------------------------------------------
# Per-element message objects, built fast


def _has_slots(cls, names: Sequence[str]) -> bool:
    slots = getattr(cls, '__slots__', ())
    return all(name in slots for name in names)


# The generated message classes keep each field in a slot named '_' + field and validate in
# the property setters (only when ROS_PYTHON_CHECK_FIELDS=1). Writing the slots ourselves after
# our own validation is ~3x (Point) to ~6x (MeshTriangle) faster than the constructors. If a
# future rosidl changes the layout, fall back to the constructors.
_FAST_POINTS = _has_slots(Point, ('_x', '_y', '_z', '_check_fields'))
_FAST_TRIANGLES = _has_slots(MeshTriangle, ('_vertex_indices', '_check_fields'))


def _make_point(x: float, y: float, z: float, _new=Point.__new__, _cls=Point) -> Point:
    point = _new(_cls)
    point._x = x
    point._y = y
    point._z = z
    point._check_fields = False
    return point


def _make_triangle(indices: np.ndarray, _new=MeshTriangle.__new__,
                   _cls=MeshTriangle) -> MeshTriangle:
    triangle = _new(_cls)
    triangle._vertex_indices = indices
    triangle._check_fields = False
    return triangle


def array_to_points(values: np.ndarray, fast: bool = True) -> List[Point]:
    """Return ``geometry_msgs/Point`` objects for an already validated (N, 3) float64 array.

    ``fast=False`` uses the generated constructors (the naive path, kept for benchmarks).
    """
    columns = (values[:, 0].tolist(), values[:, 1].tolist(), values[:, 2].tolist())
    if fast and _FAST_POINTS:
        return list(map(_make_point, *columns))
    return [Point(x=x, y=y, z=z) for x, y, z in zip(*columns)]


def mesh_topology(vertices, faces, topic: str = '', fast: bool = True) -> Mesh:
    """Build the ``shape_msgs/Mesh`` of a dense surface (rest positions and triangles).

    Meant to be published once on a latched topic: even the fast path costs ~35 ms per 50k
    vertices plus ~65 ms per 100k triangles (the naive constructors ~4x more).

    Args:
        vertices: (N, 3) float array-like, metres, finite.
        faces: (M, 3) integer array-like of vertex indices in ``0 .. N-1``.
        topic: named in errors.
        fast: write message slots directly (default); False uses the constructors.

    Raises:
        MessageError: on wrong shapes, non-finite vertices, non-integer or out-of-range
            indices.

    """
    vertices = _finite_array(vertices, (3,), topic, 'vertices')
    face_array = np.asarray(faces)
    if face_array.ndim != 2 or face_array.shape[1] != 3:
        raise MessageError(topic, 'faces', 'wrong array shape', face_array.shape, '(M, 3)')
    if face_array.size and not np.issubdtype(face_array.dtype, np.integer):
        raise MessageError(topic, 'faces', 'indices must be integers', str(face_array.dtype))
    if face_array.size:
        low, high = int(face_array.min()), int(face_array.max())
        if low < 0 or high >= len(vertices):
            bad = low if low < 0 else high
            raise MessageError(topic, 'faces', 'vertex index out of range', bad,
                               f'0 .. {len(vertices) - 1}')
    indices = np.array(face_array, dtype=np.uint32, order='C', copy=True)
    message = Mesh()
    message.vertices = array_to_points(vertices, fast=fast)
    if fast and _FAST_TRIANGLES:
        message.triangles = list(map(_make_triangle, indices))
    else:
        message.triangles = [MeshTriangle(vertex_indices=row) for row in indices.tolist()]
    return message


def mesh_to_arrays(message: Mesh, topic: str = '') -> Tuple[np.ndarray, np.ndarray]:
    """Decode a ``shape_msgs/Mesh``: vertices (N, 3) float64 metres, faces (M, 3) int64.

    Raises:
        MessageError: on non-finite vertices or out-of-range indices.

    """
    if not isinstance(message, Mesh):
        raise MessageError(topic, 'type', 'not a shape_msgs/Mesh', type(message).__name__)
    vertices = np.array([(p.x, p.y, p.z) for p in message.vertices],
                        dtype=np.float64).reshape(-1, 3)
    _require_finite(vertices, topic, 'vertices')
    flat = np.fromiter((index for triangle in message.triangles
                        for index in triangle.vertex_indices),
                       dtype=np.int64, count=3 * len(message.triangles))
    faces = flat.reshape(-1, 3)
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        row = int(np.argwhere((faces < 0) | (faces >= len(vertices)))[0][0])
        raise MessageError(topic, f'triangles[{row}].vertex_indices',
                           'vertex index out of range', faces[row].tolist(),
                           f'0 .. {len(vertices) - 1}')
    return vertices, faces


# ---------------------------------------------------------------------------------------------
# Markers


def _colour(rgba: Sequence[float], field: str) -> ColorRGBA:
    values = _vector(rgba, 4, '', field)
    if values.min() < 0.0 or values.max() > 1.0:
        raise MessageError('', field, 'colour component out of range', tuple(values),
                           'r, g, b, a in [0, 1]')
    return ColorRGBA(r=float(values[0]), g=float(values[1]), b=float(values[2]),
                     a=float(values[3]))


def clear_markers(header: Header, namespace: str) -> MarkerArray:
    """Return a MarkerArray holding only a DELETEALL for ``namespace``."""
    return MarkerArray(markers=[Marker(header=header, ns=namespace, action=Marker.DELETEALL)])


def sphere_markers(header: Header, namespace: str, centres, radii, colliding=None,
                   contact_colour: Sequence[float] = CONTACT_COLOUR,
                   free_colour: Sequence[float] = FREE_COLOUR, show_free: bool = True,
                   radius_resolution: float = 0.05, topic: str = '') -> MarkerArray:
    """Draw spheres as SPHERE_LIST markers: colliding ones red (paper Fig. 9), others faint.

    The array starts with a DELETEALL for ``namespace``, so each message replaces the previous
    drawing completely (a skipped message loses nothing, stale ids never linger). A
    SPHERE_LIST has one diameter for all its points, so spheres are grouped per colour and per
    radius bin: bins grow geometrically by ``1 + radius_resolution`` on a fixed grid (stable
    from frame to frame), and each sphere is drawn with its bin's upper radius, never smaller
    than the true radius and at most ``radius_resolution`` larger. Marker ids count from 1.

    Args:
        header: stamp and frame of the sphere centres.
        namespace: marker namespace, for example the object name.
        centres: (N, 3) float array-like, metres.
        radii: (N,) float array-like, metres, > 0.
        colliding: (N,) bool array-like, or None (nothing colliding).
        contact_colour: RGBA in [0, 1] for colliding spheres.
        free_colour: RGBA in [0, 1] for the others.
        show_free: draw the non-colliding spheres too.
        radius_resolution: relative bin width, > 0 (0.05: 5 %).
        topic: named in errors.

    Raises:
        MessageError: on wrong shapes, non-finite values or non-positive radii.

    """
    centres = _finite_array(centres, (3,), topic, 'centres')
    radii = _finite_array(radii, (), topic, 'radii')
    if radii.shape != (len(centres),):
        raise MessageError(topic, 'radii', 'wrong array shape', radii.shape,
                           f'({len(centres)},), one radius per centre')
    if radii.size and radii.min() <= 0.0:
        row = int(np.argmin(radii))
        raise MessageError(topic, f'radii[{row}]', 'radius must be positive',
                           float(radii[row]), '> 0 m')
    if colliding is None:
        colliding = np.zeros(len(centres), dtype=bool)
    colliding = np.asarray(colliding)
    if colliding.shape != (len(centres),) or colliding.dtype != np.bool_:
        raise MessageError(topic, 'colliding', 'wrong mask', (colliding.shape,
                           str(colliding.dtype)), f'({len(centres)},) bool')
    if not (radius_resolution > 0.0 and math.isfinite(radius_resolution)):
        raise MessageError(topic, 'radius_resolution', 'must be positive and finite',
                           radius_resolution)
    groups = [(colliding, _colour(contact_colour, 'contact_colour'))]
    if show_free:
        groups.append((~colliding, _colour(free_colour, 'free_colour')))
    growth = math.log1p(radius_resolution)
    bins = np.ceil(np.log(radii) / growth - 1e-9).astype(np.int64) if radii.size else radii
    markers = [Marker(header=header, ns=namespace, action=Marker.DELETEALL)]
    for mask, colour in groups:
        for bin_index in np.unique(bins[mask]):
            members = mask & (bins == bin_index)
            radius = math.exp(float(bin_index) * growth)
            marker = Marker(header=header, ns=namespace, id=len(markers), type=Marker.SPHERE_LIST,
                            action=Marker.ADD, color=colour)
            marker.pose.orientation.w = 1.0
            marker.scale = Vector3(x=2.0 * radius, y=2.0 * radius, z=2.0 * radius)
            marker.points = array_to_points(centres[members])
            markers.append(marker)
    return MarkerArray(markers=markers)


#: Colours of the surface markers, by object index (cycled).
SURFACE_COLOURS = ((0.55, 0.65, 0.85, 0.8), (0.85, 0.7, 0.5, 0.8), (0.6, 0.8, 0.6, 0.8),
                   (0.8, 0.6, 0.8, 0.8))


def surface_marker(header: Header, namespace: str, vertices, triangles,
                   colour: Sequence[float] = SURFACE_COLOURS[0], topic: str = '') -> Marker:
    """Draw a triangle surface as one TRIANGLE_LIST marker (id 0, ADD: it replaces itself).

    Args:
        header: stamp and frame of the vertex positions.
        namespace: marker namespace, for example the object name.
        vertices: (N, 3) float array-like, metres, finite.
        triangles: (M, 3) integer array-like of vertex indices in ``0 .. N-1``.
        colour: RGBA in [0, 1].
        topic: named in errors.

    Raises:
        MessageError: on wrong shapes, non-finite vertices or out-of-range indices.

    """
    vertices = _finite_array(vertices, (3,), topic, 'vertices')
    triangles = np.asarray(triangles)
    if triangles.ndim != 2 or triangles.shape[1] != 3 or \
            not np.issubdtype(triangles.dtype, np.integer):
        raise MessageError(topic, 'triangles', 'wrong array', (triangles.shape,
                           str(triangles.dtype)), '(M, 3) integer vertex indices')
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise MessageError(topic, 'triangles', 'vertex index out of range',
                           (int(triangles.min()), int(triangles.max())),
                           f'0 .. {len(vertices) - 1}')
    marker = Marker(header=header, ns=namespace, id=0, type=Marker.TRIANGLE_LIST,
                    action=Marker.ADD, color=_colour(colour, 'colour'))
    marker.pose.orientation.w = 1.0
    marker.scale = Vector3(x=1.0, y=1.0, z=1.0)
    marker.points = array_to_points(np.ascontiguousarray(vertices[triangles.reshape(-1)]))
    return marker

# ---------------------------------------------------------------------------------------------
# Wrench and pose


def wrench_stamped(header: Header, force, torque, topic: str = '') -> WrenchStamped:
    """Build a ``geometry_msgs/WrenchStamped`` from force (3,) N and torque (3,) N m."""
    force = _vector(force, 3, topic, 'wrench.force')
    torque = _vector(torque, 3, topic, 'wrench.torque')
    message = WrenchStamped(header=header)
    message.wrench.force = Vector3(x=float(force[0]), y=float(force[1]), z=float(force[2]))
    message.wrench.torque = Vector3(x=float(torque[0]), y=float(torque[1]), z=float(torque[2]))
    return message


def wrench_to_arrays(message: WrenchStamped, topic: str = '') -> Tuple[np.ndarray, np.ndarray]:
    """Decode a WrenchStamped: force (3,) float64 N, torque (3,) float64 N m (finite)."""
    if not isinstance(message, WrenchStamped):
        raise MessageError(topic, 'type', 'not a geometry_msgs/WrenchStamped',
                           type(message).__name__)
    wrench = message.wrench
    force = np.array([wrench.force.x, wrench.force.y, wrench.force.z])
    torque = np.array([wrench.torque.x, wrench.torque.y, wrench.torque.z])
    _require_finite(force, topic, 'wrench.force')
    _require_finite(torque, topic, 'wrench.torque')
    return force, torque


def _unit_quaternion(values: np.ndarray, tolerance: float, topic: str,
                     field: str) -> np.ndarray:
    norm = float(np.linalg.norm(values))
    if not abs(norm - 1.0) <= tolerance:
        raise MessageError(topic, field, 'quaternion is not unit-norm', float(norm),
                           f'norm within {tolerance} of 1 (x, y, z, w)')
    return values / norm


def pose_to_arrays(message: PoseStamped, topic: str = '',
                   expected_frame: Optional[str] = None,
                   quaternion_tolerance: float = 1e-3) -> Tuple[np.ndarray, np.ndarray]:
    """Decode a ``geometry_msgs/PoseStamped`` into position and unit quaternion.

    Args:
        message: the received pose.
        topic: named in errors.
        expected_frame: refuse a pose in another ``header.frame_id`` (None: accept any).
        quaternion_tolerance: a quaternion whose norm is within this of 1 is normalized;
            one further off (including the all-zero quaternion) is refused.

    Returns:
        position (3,) float64 metres and quaternion (4,) float64 ``(x, y, z, w)``, unit norm.

    Raises:
        MessageError: on a wrong type or frame, non-finite values or a non-unit quaternion.

    """
    if not isinstance(message, PoseStamped):
        raise MessageError(topic, 'type', 'not a geometry_msgs/PoseStamped',
                           type(message).__name__)
    if expected_frame is not None and message.header.frame_id != expected_frame:
        raise MessageError(topic, 'header.frame_id', 'pose is in another frame',
                           message.header.frame_id, repr(expected_frame))
    pose = message.pose
    position = np.array([pose.position.x, pose.position.y, pose.position.z])
    orientation = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z,
                            pose.orientation.w])
    _require_finite(position, topic, 'pose.position')
    _require_finite(orientation, topic, 'pose.orientation')
    return position, _unit_quaternion(orientation, quaternion_tolerance, topic,
                                      'pose.orientation')


def arrays_to_pose(position, quaternion_xyzw, header: Header, topic: str = '',
                   quaternion_tolerance: float = 1e-3) -> PoseStamped:
    """Build a PoseStamped from position (3,) metres and quaternion (4,) ``(x, y, z, w)``.

    The quaternion is normalized if its norm is within ``quaternion_tolerance`` of 1 and
    refused otherwise.
    """
    position = _vector(position, 3, topic, 'pose.position')
    quaternion = _unit_quaternion(_vector(quaternion_xyzw, 4, topic, 'pose.orientation'),
                                  quaternion_tolerance, topic, 'pose.orientation')
    message = PoseStamped(header=header)
    message.pose.position = Point(x=float(position[0]), y=float(position[1]),
                                  z=float(position[2]))
    orientation = message.pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = (float(q) for q in quaternion)
    return message


# ---------------------------------------------------------------------------------------------
# Diagnostics

_LEVELS = {
    int.from_bytes(DiagnosticStatus.OK, 'little'): DiagnosticStatus.OK,
    int.from_bytes(DiagnosticStatus.WARN, 'little'): DiagnosticStatus.WARN,
    int.from_bytes(DiagnosticStatus.ERROR, 'little'): DiagnosticStatus.ERROR,
    int.from_bytes(DiagnosticStatus.STALE, 'little'): DiagnosticStatus.STALE,
}


def format_statistic(value: Any, key: str = '', topic: str = '') -> str:
    """Format one statistic for a ``diagnostic_msgs/KeyValue``.

    bool -> ``true``/``false``; integers -> decimal; floats -> shortest round-trip ``repr``
    (must be finite); str -> unchanged.

    Raises:
        MessageError: on a non-finite float or an unsupported type.

    """
    if isinstance(value, (bool, np.bool_)):
        return 'true' if value else 'false'
    if isinstance(value, Integral):
        return str(int(value))
    if isinstance(value, Real):
        number = float(value)
        if not math.isfinite(number):
            raise MessageError(topic, f'values[{key!r}]', 'statistic is not finite', number,
                               'a finite number')
        return repr(number)
    if isinstance(value, str):
        return value
    raise MessageError(topic, f'values[{key!r}]', 'unsupported statistic type',
                       type(value).__name__, 'bool, int, float or str')


def diagnostic_status(name: str, values: Mapping[str, Any], level: Any = 0, message: str = '',
                      hardware_id: str = '', topic: str = '') -> DiagnosticStatus:
    """Build a ``diagnostic_msgs/DiagnosticStatus`` from a dict of statistics.

    Args:
        name: status name, for example ``'dftc collision: bunny-dragon'``.
        values: statistic name -> bool, int, float (finite) or str; kept in mapping order.
        level: 0 OK, 1 WARN, 2 ERROR, 3 STALE (int or the message's byte constants).
        message: one-line summary.
        hardware_id: what the status is about (for example the object or node name).
        topic: named in errors.

    Raises:
        MessageError: on an unknown level or a statistic that cannot be formatted.

    """
    level_key = int.from_bytes(level, 'little') if isinstance(level, bytes) else level
    if isinstance(level_key, bool) or level_key not in _LEVELS:
        raise MessageError(topic, 'level', 'unknown diagnostic level', level,
                           '0 OK, 1 WARN, 2 ERROR or 3 STALE')
    return DiagnosticStatus(
        level=_LEVELS[level_key], name=str(name), message=str(message),
        hardware_id=str(hardware_id),
        values=[KeyValue(key=str(key), value=format_statistic(value, str(key), topic))
                for key, value in values.items()])


def diagnostic_array(header: Header, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """Wrap statuses into the ``diagnostic_msgs/DiagnosticArray`` published on /diagnostics."""
    return DiagnosticArray(header=header, status=list(statuses))


def status_values(status: DiagnosticStatus) -> Dict[str, str]:
    """Return the key/value pairs of a DiagnosticStatus as a dict (values stay strings)."""
    return {pair.key: pair.value for pair in status.values}


def status_level(status: DiagnosticStatus) -> int:
    """Return the level of a DiagnosticStatus as an int (0 OK .. 3 STALE)."""
    level = status.level
    return int.from_bytes(level, 'little') if isinstance(level, bytes) else int(level)
