"""A numpy codec for the serialized (CDR) form of our ``sensor_msgs/PointCloud2`` streams.

The nodes publish their clouds as bytes (``publisher.publish(bytes)`` sends serialized data)
and take them from ``raw=True`` subscriptions, so no message object, no generated setter and
no per-point Python is involved. :class:`CloudWriter` keeps one preallocated ``bytearray``
holding the whole serialized message; numpy writes the points into it in place and
:meth:`CloudWriter.serialize` stamps it and returns one ``bytes`` copy. :class:`CloudReader`
checks a received buffer against the layout it expects (encapsulation, stamp, frame, height,
width, every field's name / offset / datatype / count, point_step, row_step, data length) and
views the points with ``np.frombuffer``; whatever does not match raises
:class:`~dftc_ros.nodes.message_error.MessageError` naming the field, the value and what was
expected.

The CDR layout (XCDR1, little-endian, what ``rclpy.serialization.serialize_message`` gives for
a PointCloud2; a test compares both byte for byte): 4 bytes encapsulation ``00 01 00 00``;
``int32 sec, uint32 nanosec``; ``frame_id`` as ``uint32`` length (with the NUL) + bytes + NUL;
then, each ``uint32`` aligned to 4 bytes from the end of the encapsulation: height, width,
the field count and per field its name (string), ``uint32 offset``, ``uint8 datatype``,
``uint32 count``; ``bool is_bigendian``; ``uint32 point_step, row_step``; the data as
``uint32`` length + bytes; ``bool is_dense``.

Our layouts (:data:`STATE_LAYOUT`, :data:`FORCE_LAYOUT`, :data:`DENSE_LAYOUT`, and the scene
layouts :data:`SCENE_STATE_LAYOUT`, :data:`SCENE_FORCES_LAYOUT` that carry every object of a
scene in one message, see :mod:`dftc_ros.nodes.scene_messages`) are float fields packed from
offset 0, optionally followed by a ``UINT32`` field (the object index) and padding up to a
multiple of the float size.
"""

from dataclasses import dataclass
import struct
from typing import Dict, Optional, Sequence, Tuple

from dftc_ros.nodes.message_error import MessageError
import numpy as np

#: Encapsulation of little-endian plain CDR (the first 4 bytes of every message we take).
CDR_LE = b'\x00\x01\x00\x00'
#: PointField datatypes used here (sensor_msgs/PointField constants).
UINT32 = 6
FLOAT32 = 7
FLOAT64 = 8
_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
_FLOAT_DTYPES = {FLOAT32: np.dtype('<f4'), FLOAT64: np.dtype('<f8')}
#: Longest frame_id the codec reads (bytes with the NUL): the largest value the nodes'
#: ``max_frame_id_length`` parameter may take (4096 characters), so that parameter, checked
#: after decoding, is the bound that applies; anything longer is refused here unread.
MAX_FRAME_BYTES = 4097
#: Most fields a received cloud may declare.
MAX_FIELDS = 64
_NANOSECONDS = 1_000_000_000


def _align4(offset: int) -> int:
    """Return ``offset`` (counted from the start of the buffer) aligned as CDR wants."""
    body = offset - 4  # alignment counts from the end of the encapsulation header
    return 4 + ((body + 3) & ~3)


def _string(text: str, start: int) -> bytes:
    """Return the CDR bytes of a string starting at buffer offset ``start`` (pad included)."""
    encoded = text.encode('utf-8') + b'\0'
    raw = struct.pack('<I', len(encoded)) + encoded
    return raw + b'\0' * (_align4(start + len(raw)) - start - len(raw))


@dataclass(frozen=True)
class CloudLayout:
    """The fields of a cloud: float fields packed from offset 0, then optional UINT32 ones.

    Attributes:
        floats: names of the float fields, in order, at offsets 0, size, 2 size, ...
        float_type: FLOAT32 or FLOAT64.
        indices: names of UINT32 fields after the floats (for example ``('object',)``).

    """

    floats: Tuple[str, ...]
    float_type: int = FLOAT64
    indices: Tuple[str, ...] = ()

    @property
    def float_dtype(self) -> np.dtype:
        """Return the little-endian numpy dtype of the float fields."""
        return _FLOAT_DTYPES[self.float_type]

    @property
    def fields(self) -> Tuple[Tuple[str, int, int], ...]:
        """Return ``(name, offset, datatype)`` of every field, in order."""
        size = self.float_dtype.itemsize
        rows = [(name, size * k, self.float_type) for k, name in enumerate(self.floats)]
        start = size * len(self.floats)
        rows += [(name, start + 4 * k, UINT32) for k, name in enumerate(self.indices)]
        return tuple(rows)

    @property
    def point_step(self) -> int:
        """Return the bytes per point (padded to a multiple of the float size)."""
        size = self.float_dtype.itemsize
        used = size * len(self.floats) + 4 * len(self.indices)
        return -(-used // size) * size

    @property
    def stride(self) -> int:
        """Return the floats per point, padding and index fields included."""
        return self.point_step // self.float_dtype.itemsize

    def tail(self, width: int, start: int) -> Tuple[bytes, np.ndarray]:
        """Return the CDR bytes from ``height`` to the data length for ``width`` points.

        start: the buffer offset where ``height`` goes (already aligned). Also returns the
        (len,) bool mask of the bytes that carry a value: padding bytes are not compared
        (rclpy's own serializer leaves them uninitialized).
        """
        out = bytearray(struct.pack('<III', 1, width, len(self.fields)))
        mask = [True] * len(out)
        for name, offset, datatype in self.fields:
            text = _string(name, start + len(out))
            used = 4 + len(name.encode('utf-8')) + 1
            out += text
            mask += [True] * used + [False] * (len(text) - used)
            out += struct.pack('<IB', offset, datatype) + b'\0\0\0' + struct.pack('<I', 1)
            mask += [True] * 5 + [False] * 3 + [True] * 4
        out += b'\0\0\0\0'  # is_bigendian False + padding to the next uint32
        mask += [True, False, False, False]
        step = self.point_step
        out += struct.pack('<III', step, step * width, step * width)
        mask += [True] * 12
        return bytes(out), np.array(mask, dtype=bool)


#: One message per object: coarse state (m, m/s), float64 (sub-micrometre penetrations).
STATE_LAYOUT = CloudLayout(('x', 'y', 'z', 'vx', 'vy', 'vz'), FLOAT64)
#: Per-vertex forces of one object (position m, force N), float64.
FORCE_LAYOUT = CloudLayout(('x', 'y', 'z', 'fx', 'fy', 'fz'), FLOAT64)
#: Dense vertex positions (m), float32 as RViz expects.
DENSE_LAYOUT = CloudLayout(('x', 'y', 'z'), FLOAT32)
#: Every tree object's coarse state in one message; ``object`` is the scene index.
SCENE_STATE_LAYOUT = CloudLayout(('x', 'y', 'z', 'vx', 'vy', 'vz'), FLOAT64, ('object',))
#: Every tree object's per-vertex forces (N) in one message; ``object`` is the scene index,
#: ``shard`` / ``shards`` say which of how many collision nodes answered (0 / 1 unsharded),
#: ``stalled`` 1 when the query had no time left for its response (forces unknown, not 0 N).
SCENE_FORCES_LAYOUT = CloudLayout(('fx', 'fy', 'fz'), FLOAT64,
                                  ('object', 'shard', 'shards', 'stalled'))
#: The same with the contact springs (scene_messages): ``spring`` is 0 on the force rows and
#: the local vertex index + 1 on the spring rows appended after them (point_step 48).
SCENE_FORCES_SPRINGS_LAYOUT = CloudLayout(('fx', 'fy', 'fz'), FLOAT64,
                                          ('object', 'shard', 'shards', 'stalled', 'spring'))


class CloudWriter:
    """One preallocated serialized PointCloud2 of ``count`` points in ``layout``.

    Write the points into :attr:`floats` (a ``(count, layout.stride)`` view of the message
    buffer: columns ``0 .. len(layout.floats) - 1`` are the float fields) and the index
    fields with :meth:`set_index`; :meth:`serialize` checks the floats are finite and returns
    the stamped bytes.
    """

    def __init__(self, layout: CloudLayout, count: int, frame_id: str, topic: str = ''):
        self.layout = layout
        self.count = int(count)
        self.frame_id = str(frame_id)
        self.topic = topic
        head = bytearray(CDR_LE + b'\0' * 8)
        head += _string(self.frame_id, len(head))
        head += layout.tail(self.count, len(head))[0]
        self.data_offset = len(head)
        size = layout.point_step * self.count
        self._buffer = bytearray(head) + bytearray(size) + b'\x01'  # is_dense True
        self.floats = np.frombuffer(self._buffer, dtype=layout.float_dtype,
                                    count=self.count * layout.stride,
                                    offset=self.data_offset).reshape(self.count, layout.stride)

    @property
    def nbytes(self) -> int:
        """Return the size of the serialized message in bytes."""
        return len(self._buffer)

    def set_index(self, name: str, values: np.ndarray) -> None:
        """Write the UINT32 field ``name`` of every point (``values``: (count,) integers)."""
        column = self.layout.indices.index(name)
        words = np.frombuffer(self._buffer, dtype='<u4',
                              count=self.count * self.layout.point_step // 4,
                              offset=self.data_offset).reshape(self.count, -1)
        offset = self.layout.fields[len(self.layout.floats) + column][1]
        words[:, offset // 4] = values

    def serialize(self, stamp_ns: int) -> bytes:
        """Return the message stamped ``stamp_ns`` (int, ns >= 0) as CDR bytes.

        Raises:
            MessageError: if a float field holds NaN or inf (nothing non-finite is sent).

        """
        used = self.floats[:, :len(self.layout.floats)]
        if not np.isfinite(used).all():
            row, column = (int(i) for i in np.argwhere(~np.isfinite(used))[0])
            raise MessageError(self.topic, f'points[{row}].{self.layout.floats[column]}',
                               'value is not finite', float(used[row, column]),
                               'a finite number')
        sec, nanosec = divmod(int(stamp_ns), _NANOSECONDS)
        if not 0 <= sec < 2 ** 31:
            raise MessageError(self.topic, 'header.stamp', 'time out of range', stamp_ns,
                               '0 .. 2^31 s in nanoseconds')
        struct.pack_into('<iI', self._buffer, 4, sec, nanosec)
        return bytes(self._buffer)


def clock_bytes(stamp_ns: int, topic: str = '/clock') -> bytes:
    """Return the CDR bytes of ``rosgraph_msgs/Clock`` at ``stamp_ns`` (int, ns >= 0).

    Encapsulation, ``int32 sec``, ``uint32 nanosec``: 12 bytes, what ``serialize_message``
    gives (a test compares them), in about a fifth of the time of building and publishing
    the message object.

    Raises:
        MessageError: if the time is negative or beyond 2^31 s.

    """
    sec, nanosec = divmod(int(stamp_ns), _NANOSECONDS)
    if not 0 <= sec < 2 ** 31:
        raise MessageError(topic, 'clock', 'time out of range', stamp_ns,
                           '0 .. 2^31 s in nanoseconds')
    return _CLOCK.pack(CDR_LE, sec, nanosec)


_CLOCK = struct.Struct('<4siI')


class CloudReader:
    """Checks and decodes serialized PointCloud2 messages of one layout.

    layout: the fields expected (exactly these, at these offsets). count: the number of
    points required, or None for any number up to ``max_points``. topic: named in errors.
    """

    def __init__(self, layout: CloudLayout, count: Optional[int] = None, topic: str = '',
                 max_points: int = 10_000_000):
        self.layout = layout
        self.count = count
        self.topic = topic
        self.max_points = int(max_points)
        self._tails: Dict[Tuple[int, int], Tuple[np.ndarray, np.ndarray]] = {}
        #: the last accepted message: (its length, its bytes from the frame_id to the
        #: points, frame_id, width, offset of the points); see :meth:`parse`
        self._known: Optional[Tuple[int, bytes, str, int, int]] = None

    def _error(self, field: str, problem: str, value=None, expected: str = ''):
        return MessageError(self.topic, field, problem, value, expected)

    def header(self, data: bytes) -> Tuple[int, str, int]:
        """Return ``(stamp_ns, frame_id, offset of height)`` of a serialized cloud."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise self._error('type', 'not serialized bytes', type(data).__name__, 'bytes')
        if len(data) < 20:
            raise self._error('data', 'message too short', len(data), 'at least 20 bytes')
        if bytes(data[:4]) != CDR_LE:
            raise self._error('encapsulation', 'not little-endian CDR', bytes(data[:4]).hex(),
                              CDR_LE.hex())
        sec, nanosec, length = struct.unpack_from('<iII', data, 4)
        if sec < 0:
            raise self._error('header.stamp.sec', 'negative time', sec, 'sec >= 0')
        if nanosec >= _NANOSECONDS:
            raise self._error('header.stamp.nanosec', 'not normalized', nanosec,
                              'nanosec < 1000000000')
        if MAX_FRAME_BYTES < length and 16 + length <= len(data):
            raise self._error('header.frame_id', 'frame_id too long', None,
                              f'at most {MAX_FRAME_BYTES - 1} bytes (the largest '
                              f'max_frame_id_length), got {length - 1}')
        if not 1 <= length <= MAX_FRAME_BYTES or 16 + length > len(data):
            raise self._error('header.frame_id', 'malformed string length', length,
                              f'1 .. {MAX_FRAME_BYTES} bytes inside the message')
        raw = bytes(data[16:16 + length])
        if raw[-1:] != b'\0':
            raise self._error('header.frame_id', 'string is not NUL-terminated', raw[-8:])
        try:
            frame = raw[:-1].decode('utf-8')
        except UnicodeDecodeError as error:
            raise self._error('header.frame_id', f'not UTF-8 ({error})') from None
        return sec * _NANOSECONDS + nanosec, frame, _align4(16 + length)

    def parse(self, data: bytes) -> Tuple[int, str, np.ndarray, Optional[np.ndarray]]:
        """Decode one serialized cloud after checking its whole layout.

        A message as long as the last one whose layout passed, with the same bytes from the
        frame_id to the points (a stream from one writer: only the stamp and the points
        change), skips the header and field checks: they read nothing else, so they would
        pass again.

        Returns:
            ``(stamp_ns, frame_id, floats, index)``: floats (N, F) float64, C-contiguous and
            owning its memory (F float fields in layout order, all finite); index (N,) int64
            of the UINT32 field ((N, I) for I of them), or None when the layout has none.

        Raises:
            MessageError: naming the first defect found.

        """
        known = self._known
        if known is not None and isinstance(data, bytes) and len(data) == known[0] and (
                data.startswith(known[1], 12)):
            sec, nanosec = struct.unpack_from('<iI', data, 4)
            if sec >= 0 and nanosec < _NANOSECONDS:
                return self._points(data, sec * _NANOSECONDS + nanosec, known[2], known[3],
                                    known[4])
        stamp, frame, start = self.header(data)
        if start + 8 > len(data):
            raise self._error('width', 'message too short', len(data))
        height, width = struct.unpack_from('<II', data, start)
        points = width * height
        if self.count is not None and points != self.count:
            raise self._error('width*height', 'wrong number of points', points,
                              f'{self.count} (width {self.count} x height 1)')
        if height != 1:
            raise self._error('height', 'organized cloud', height, '1 (one row of points)')
        if points > self.max_points:
            raise self._error('width*height', 'too many points', points,
                              f'at most {self.max_points}')
        known = self._tails.get((start, width))
        if known is None:
            tail, mask = self.layout.tail(width, start)
            known = np.frombuffer(tail, dtype=np.uint8)[mask], np.flatnonzero(mask)
            if len(self._tails) < 64:
                self._tails[(start, width)] = known
        values, where = known
        end = start + int(where[-1]) + 1
        if end > len(data) or not np.array_equal(
                np.frombuffer(data, dtype=np.uint8, count=end - start, offset=start)[where],
                values):
            self._explain(data, start, width)  # raises with the precise defect
            raise self._error('fields', 'layout differs from the expected one',
                              expected=str(self.layout.fields))
        size = self.layout.point_step * width
        if not end + size + 1 <= len(data) <= end + size + 4:
            raise self._error('data', 'data length does not match the message size', len(data),
                              f'{end + size + 1} bytes')
        if isinstance(data, bytes):
            self._known = (len(data), data[12:end], frame, width, end)
        return self._points(data, stamp, frame, width, end)

    def _points(self, data: bytes, stamp: int, frame: str, width: int,
                end: int) -> Tuple[int, str, np.ndarray, Optional[np.ndarray]]:
        """Decode the ``width`` points at offset ``end`` of a checked message (see parse)."""
        layout = self.layout
        block = np.frombuffer(data, dtype=layout.float_dtype, count=width * layout.stride,
                              offset=end).reshape(width, layout.stride)
        floats = block[:, :len(layout.floats)].astype(np.float64)
        if not np.isfinite(floats).all():
            row, column = (int(i) for i in np.argwhere(~np.isfinite(floats))[0])
            raise self._error(f'data[{row}].{layout.floats[column]}', 'value is not finite',
                              float(floats[row, column]), 'a finite number')
        index = None
        if layout.indices:
            words = np.frombuffer(data, dtype='<u4', count=width * layout.point_step // 4,
                                  offset=end).reshape(width, -1)
            first = len(layout.floats) * layout.float_dtype.itemsize // 4
            index = words[:, first:first + len(layout.indices)].astype(np.int64)
            if index.shape[1] == 1:
                index = index[:, 0]
        return stamp, frame, floats, index

    def _explain(self, data: bytes, start: int, width: int) -> None:
        """Walk the fields of a cloud whose layout differs and raise for the first defect."""
        try:
            count, = struct.unpack_from('<I', data, start + 8)
            if count > MAX_FIELDS:
                raise self._error('fields', 'too many fields', count, f'at most {MAX_FIELDS}')
            offset = start + 12
            seen = []
            for _ in range(count):
                length, = struct.unpack_from('<I', data, offset)
                if not 1 <= length <= 256:
                    raise self._error('fields', 'malformed field name length', length)
                name = bytes(data[offset + 4:offset + 3 + length]).decode('utf-8', 'replace')
                offset = _align4(offset + 4 + length)
                field_offset, datatype = struct.unpack_from('<IB', data, offset)
                elements, = struct.unpack_from('<I', data, offset + 8)
                offset += 12
                seen.append((name, field_offset, datatype, elements))
            big_endian = data[offset]
            point_step, row_step, size = struct.unpack_from('<III', data, _align4(offset + 1))
        except (struct.error, IndexError):  # the bytes end inside the field list
            raise self._error('data', 'message ends inside the field list', len(data)) from None
        names = [row[0] for row in seen]
        expected = [name for name, _, _ in self.layout.fields]
        for name, field_offset, datatype in self.layout.fields:
            if name not in names:
                raise self._error('fields', f'missing field(s) {[name]}', names,
                                  f'fields {expected}')
        extra = [name for name in names if name not in expected]
        if extra:
            raise self._error('fields', f'unexpected field(s) {extra}', names,
                              f'exactly the fields {expected}')
        by_name = {row[0]: row for row in seen}
        for name, field_offset, datatype in self.layout.fields:
            _, got_offset, got_type, elements = by_name[name]
            label = f'fields[{name!r}]'
            if got_type != datatype:
                raise self._error(label + '.datatype', 'unsupported datatype', got_type,
                                  f'{datatype}')
            if elements != 1:
                raise self._error(label + '.count', 'wrong element count', elements, '1')
            if got_offset != field_offset:
                raise self._error(label + '.offset', 'unexpected offset', got_offset,
                                  f'{field_offset}')
        if names != expected:
            raise self._error('fields', 'fields in another order', names, f'{expected}')
        if big_endian:
            raise self._error('is_bigendian', 'big-endian points', True, 'little-endian')
        if point_step != self.layout.point_step:
            raise self._error('point_step', 'unexpected point_step', point_step,
                              f'{self.layout.point_step}')
        if row_step != point_step * width:
            raise self._error('row_step', 'row_step is not width * point_step', row_step,
                              f'{point_step * width} ({width} x {point_step})')
        if size != row_step:
            raise self._error('data', 'data length does not match row_step * height', size,
                              f'{row_step} bytes')


def column_names(layout: CloudLayout) -> Sequence[str]:
    """Return every field name of ``layout`` in order (for docs and tests)."""
    return [name for name, _, _ in layout.fields]
