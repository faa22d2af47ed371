"""Fast, strict conversions between numpy arrays and the ROS messages dftc_ros uses.

Hot-path rule: never build one Python message object per element where a byte buffer will do.
Vertex positions and per-vertex forces travel as ``sensor_msgs/PointCloud2``: the message
objects are built and decoded in :mod:`dftc_ros.nodes.clouds` (re-exported here), their
serialized CDR bytes in :mod:`dftc_ros.nodes.codec` (the nodes' fast path). Messages that have no
byte form (``shape_msgs/Mesh``, marker point lists) are built by writing the generated classes'
slots directly, which skips the per-field checks of the generated setters (see
``mesh_topology``); they are meant to be built rarely (the topology is latched once).

Every parser validates what arrives and raises :class:`MessageError` naming the topic, the
field, the offending value and what was expected; a node logs it and drops the message.
Every builder refuses non-finite values, so no NaN or inf is ever published.

Conventions: positions in metres, forces in newtons, torques in newton-metres, time stamps as
integer nanoseconds, quaternions as ``(x, y, z, w)`` (the ROS order).
"""

import math
from numbers import Integral, Real
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from dftc_ros.nodes.clouds import arrays_to_cloud, cloud_to_array  # noqa: F401 (re-exported)
from dftc_ros.nodes.clouds import cloud_to_forces, cloud_to_points  # noqa: F401
from dftc_ros.nodes.clouds import cloud_to_state, FORCE_FIELDS, forces_to_cloud  # noqa: F401
from dftc_ros.nodes.clouds import POINT_FIELDS, points_to_cloud, STATE_FIELDS  # noqa: F401
from dftc_ros.nodes.clouds import state_to_cloud  # noqa: F401
from dftc_ros.nodes.message_error import MessageError
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import Point
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Vector3
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2  # noqa: F401 (re-exported for callers)
from sensor_msgs.msg import PointField  # noqa: F401
from shape_msgs.msg import Mesh
from shape_msgs.msg import MeshTriangle
from std_msgs.msg import ColorRGBA
from std_msgs.msg import Header
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

NANOSECONDS_PER_SECOND = 1_000_000_000
#: Largest stamp builtin_interfaces/Time can hold (sec is int32).
MAX_STAMP_NANOSECONDS = (2 ** 31 - 1) * NANOSECONDS_PER_SECOND + NANOSECONDS_PER_SECOND - 1


#: RGBA in [0, 1]: colliding spheres are red, as in the paper's Fig. 9.
CONTACT_COLOUR = (1.0, 0.0, 0.0, 0.9)
#: RGBA of spheres that touch nothing (translucent blue).
FREE_COLOUR = (0.2, 0.5, 1.0, 0.25)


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
    return checked_pose_arrays(position, orientation, topic, quaternion_tolerance)


def checked_pose_arrays(position: np.ndarray, orientation: np.ndarray, topic: str = '',
                        quaternion_tolerance: float = 1e-3) -> Tuple[np.ndarray, np.ndarray]:
    """Check a decoded pose as :func:`pose_to_arrays` does; return it with a unit quaternion.

    Raises:
        MessageError: on non-finite values or a non-unit quaternion.

    """
    # on Python floats: a 1 kHz command stream pays this per message (numpy's calls cost
    # several microseconds each on 3 and 4 values); numpy names a defect when there is one
    x, y, z, w = quaternion = orientation.tolist()
    if not all(map(math.isfinite, position.tolist() + quaternion)):
        _require_finite(position, topic, 'pose.position')
        _require_finite(orientation, topic, 'pose.orientation')
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not abs(norm - 1.0) <= quaternion_tolerance:
        return position, _unit_quaternion(orientation, quaternion_tolerance, topic,
                                          'pose.orientation')  # raises, naming the norm
    return position, orientation / norm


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
