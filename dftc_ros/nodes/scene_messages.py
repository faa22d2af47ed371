"""The two messages our own nodes exchange per cycle: every object's state out, forces back.

Between the physics and the collision node one ``sensor_msgs/PointCloud2`` per cycle carries
the coarse state of *every* object that has a sphere tree (``scene_state``: fields
``x y z vx vy vz`` FLOAT64 and ``object`` UINT32, the object's scene index, 56 bytes per
vertex), and one carries the per-vertex contact forces back (``scene_forces``: ``fx fy fz``
FLOAT64, then ``object``, ``shard``, ``shards`` and ``stalled`` UINT32, 40 bytes per vertex,
stamped with the state it answers; when n collision nodes split the pairs, ``shard`` k of
``shards`` n says which one answered, and the physics node sums the n answers; ``stalled``
1 says the query had no time left for its response, so its forces are unknown, not 0 N:
the physics node holds the ones it had). The
objects appear in scene order, each with all its coarse vertices, so the ``object`` column is
the same in every message of a scene: a reader compares it with the one its own scene gives
(one vectorized comparison) and refuses a message from a node running another scene.

``scene_forces`` may also carry the answer's contact springs (physics.vertex_contact: the
contacts as per-vertex moving planes that a physics node re-evaluates in every FEM substep):
its layout then has a fifth UINT32 field ``spring`` (point_step 48), 0 on the force
rows, and after the force rows two rows per sprung vertex, both with ``spring`` = the local
vertex index + 1 and the object's ``object``: the first holds the plane normal times the
stiffness (N/m) in ``fx fy fz``, the second the plane's offset along the normal at the
state answered (m), the damping (N s/m) and the plane's speed along the normal (m/s). A
message without that field (a collision node that sends no springs) is read as before.

Both travel serialized (:mod:`dftc_ros.nodes.codec`): the writer fills one preallocated
buffer, the reader views the received bytes with ``np.frombuffer``.
"""

from typing import List, Sequence, Tuple

from dftc_ros.nodes.codec import CloudReader, CloudWriter, MAX_FRAME_BYTES
from dftc_ros.nodes.codec import (SCENE_FORCES_LAYOUT, SCENE_FORCES_SPRINGS_LAYOUT,
                                  SCENE_STATE_LAYOUT)
from dftc_ros.nodes.message_error import MessageError
from dftc_ros.nodes.parameters import ParameterSpec
import numpy as np

#: Most collision nodes that may split the pairs of one scene.
MAX_SHARDS = 64
#: Bounds of a received contact spring: stiffness (N/m), damping (N s/m), plane speed (m/s)
#: and offset (m). Far beyond any contact (a steel contact of a 1 m part: ~1e9 N/m).
MAX_SPRING_STIFFNESS = 1e12
MAX_SPRING_DAMPING = 1e9
MAX_PLANE_SPEED = 1e3
MAX_PLANE_OFFSET = 1e4
#: Column of the ``spring`` field among the index fields of SCENE_FORCES_SPRINGS_LAYOUT.
SPRING = SCENE_FORCES_SPRINGS_LAYOUT.indices.index('spring')

#: How a cloud declares the ``spring`` field (its CDR name string): the layout it means.
_SPRING_FIELD = b'\x07\x00\x00\x00spring\x00'

#: The collision node's parameter: send the springs (the physics node's: use them).
CONTACT_SPRINGS = ParameterSpec(
    'contact_springs', False,
    'Send the active contacts with scene_forces as per-vertex contact springs (moving planes) '
    'for a physics node with substep_contact, which re-evaluates them in every FEM substep; '
    'the wrench and contact_forces then report the spring force k d at the state answered '
    '(what the step starts with) where a spring acts, not the held force', read_only=True)
SUBSTEP_CONTACT = ParameterSpec(
    'substep_contact', False,
    'Re-evaluate contact in every FEM substep from the contact springs a collision node sends '
    'with scene_forces (its contact_springs) instead of holding the answered forces over the '
    'step: a light or pressing contact then carries the material stiffness and settles; '
    '/diagnostics reports the force that acted (contact_force_n). One collision node only '
    '(not sharded); an answer without springs is held as before')


class SceneRows:
    """Which objects ride in the scene messages and where their rows are.

    indices: scene indices of the objects, ascending. counts: coarse vertices of each.
    """

    def __init__(self, indices: Sequence[int], counts: Sequence[int]):
        self.indices = [int(i) for i in indices]
        self.counts = [int(c) for c in counts]
        if self.indices != sorted(set(self.indices)):
            raise ValueError(f'object indices must be ascending and unique: {self.indices}')
        ends = np.cumsum([0] + self.counts)
        self.slices = [slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:])]
        self.total = int(ends[-1])
        self.object_column = np.repeat(np.asarray(self.indices, dtype=np.int64),
                                       np.asarray(self.counts, dtype=np.int64))

    def split(self, block: np.ndarray) -> List[np.ndarray]:
        """Return the rows of each object of ``block`` ((total, ...) array) as views."""
        return [block[rows] for rows in self.slices]

    def describe(self) -> str:
        """Return ``index:count`` per object, for error messages."""
        return ', '.join(f'{i}:{c}' for i, c in zip(self.indices, self.counts))

    def check_objects(self, column: np.ndarray, topic: str) -> None:
        """Refuse a message whose ``object`` column is not this scene's."""
        if column.shape == self.object_column.shape and np.array_equal(column,
                                                                       self.object_column):
            return
        found, counts = np.unique(column, return_counts=True)
        got = ', '.join(f'{i}:{c}' for i, c in zip(found.tolist(), counts.tolist()))
        raise MessageError(topic, 'data.object', 'objects or vertex counts differ from this '
                           "node's scene (is the other node running another scene?)",
                           got or 'no points', f'object:vertices {self.describe()}')


class SceneStateWriter:
    """Serializes the coarse states of the objects of ``rows`` into one message."""

    def __init__(self, rows: SceneRows, frame_id: str, topic: str = ''):
        self.rows = rows
        self._writer = CloudWriter(SCENE_STATE_LAYOUT, rows.total, frame_id, topic)
        self._writer.set_index('object', rows.object_column)

    @property
    def frame_id(self) -> str:
        """Return the frame written in every message."""
        return self._writer.frame_id

    def serialize(self, stamp_ns: int, positions: Sequence[np.ndarray],
                  velocities: Sequence[np.ndarray]) -> bytes:
        """Return the CDR bytes of one state.

        positions / velocities: per *scene* object (scene order) (M, 3) float64 arrays; only
        the objects of ``rows`` are read.
        """
        floats = self._writer.floats
        for index, rows in zip(self.rows.indices, self.rows.slices):
            floats[rows, 0:3] = positions[index]
            floats[rows, 3:6] = velocities[index]
        return self._writer.serialize(stamp_ns)


class SceneStateReader:
    """Checks and splits ``scene_state`` messages (see the module docstring)."""

    def __init__(self, rows: SceneRows, topic: str = ''):
        self.rows = rows
        self.topic = topic
        self._reader = CloudReader(SCENE_STATE_LAYOUT, rows.total, topic)

    def parse_blocks(self, data: bytes) -> Tuple[int, str, np.ndarray, np.ndarray]:
        """Return ``(stamp_ns, frame_id, positions, velocities)`` of every row at once.

        positions / velocities: (rows.total, 3) float64, C-contiguous, objects in the order
        of ``rows`` (:meth:`SceneRows.split` cuts them per object without a copy).

        Raises:
            MessageError: on any defect (layout, count, objects, non-finite values).

        """
        stamp, frame, floats, column = self._reader.parse(data)
        self.rows.check_objects(column, self.topic)
        # one copy into (2, N, 3): positions and velocities are its C-contiguous halves
        halves = floats.reshape(-1, 2, 3).transpose(1, 0, 2).copy()
        return stamp, frame, halves[0], halves[1]

    def parse(self, data: bytes) -> Tuple[int, str, List[np.ndarray], List[np.ndarray]]:
        """Return ``(stamp_ns, frame_id, positions, velocities)``, one (M, 3) array per object.

        Raises:
            MessageError: on any defect (layout, count, objects, non-finite values).

        """
        stamp, frame, positions, velocities = self.parse_blocks(data)
        return stamp, frame, self.rows.split(positions), self.rows.split(velocities)


def _planes_of(planes, index: int):
    """Return object ``index``'s entry of per-object planes (a list or a dict), or None."""
    if isinstance(planes, dict):
        return planes.get(index)
    return planes[index] if index < len(planes) else None


class SceneForcesWriter:
    """Serializes the contact forces (and springs) of the objects of ``rows`` into one message.

    shard, shards: this answer is from collision node ``shard`` (0-based) of ``shards``.
    springs: whether the messages carry contact springs (the ``spring`` field, see the
    module docstring); the writer of each spring count is kept (a few at a time).
    """

    def __init__(self, rows: SceneRows, frame_id: str, topic: str = '', shard: int = 0,
                 shards: int = 1, springs: bool = False):
        self.rows = rows
        self.springs = bool(springs)
        self._frame_id = frame_id
        self._topic = topic
        self._shard = int(shard)
        self._shards = int(shards)
        #: sprung count -> [its writer, the stalled value (0 / 1) its column holds now]
        self._writers = {}
        self._writer = self._writer_for(0)[0]   # the writer of an answer without springs

    def _writer_for(self, sprung: int) -> list:
        kept = self._writers.get(sprung)
        if kept is not None:
            return kept
        rows = self.rows
        width = rows.total + 2 * sprung
        layout = SCENE_FORCES_SPRINGS_LAYOUT if self.springs else SCENE_FORCES_LAYOUT
        writer = CloudWriter(layout, width, self._frame_id, self._topic)
        column = np.zeros(width, dtype=np.int64)
        column[:rows.total] = rows.object_column
        writer.set_index('object', column)
        writer.set_index('shard', np.full(width, self._shard))
        writer.set_index('shards', np.full(width, self._shards))
        writer.set_index('stalled', np.zeros(width, dtype=np.int64))
        if len(self._writers) >= 8:
            self._writers = {0: self._writers[0]}
        kept = self._writers[sprung] = [writer, 0]
        return kept

    @property
    def frame_id(self) -> str:
        """Return the frame written in every message."""
        return self._frame_id

    def serialize(self, stamp_ns: int, forces: Sequence[np.ndarray], planes=None,
                  stalled: bool = False) -> bytes:
        """Return the CDR bytes of one answer; forces: per scene object (M, 3) newtons.

        planes: None, or per scene object (a list, or a dict by scene index) None or
        ``(vertex_ids, planes)`` (physics.vertex_contact.PLANE_FIELDS columns); sent only by a
        ``springs`` writer. stalled: the query had no time for its response (its forces say
        nothing).
        """
        sprung = 0
        if self.springs and planes is not None:
            sprung = sum(_planes_of(planes, i)[0].shape[0] for i in self.rows.indices
                         if _planes_of(planes, i) is not None)
        kept = self._writer_for(sprung)
        writer = kept[0]
        stalled = int(bool(stalled))
        if kept[1] != stalled:
            writer.set_index('stalled', np.full(writer.count, stalled))
            kept[1] = stalled
        floats = writer.floats
        for index, rows in zip(self.rows.indices, self.rows.slices):
            floats[rows, 0:3] = forces[index]
        if self.springs:
            spring = np.zeros(writer.count, dtype=np.int64)
            if sprung:
                objects = np.zeros(writer.count, dtype=np.int64)
                objects[:self.rows.total] = self.rows.object_column
                at = self.rows.total
                for index in self.rows.indices:
                    if _planes_of(planes, index) is None:
                        continue
                    ids, values = _planes_of(planes, index)
                    pair = slice(at, at + 2 * ids.shape[0])
                    floats[at:pair.stop:2, 0:3] = values[:, 0:3]
                    floats[at + 1:pair.stop:2, 0:3] = values[:, 3:6]
                    spring[pair] = np.repeat(ids.astype(np.int64) + 1, 2)
                    objects[pair] = index
                    at = pair.stop
                writer.set_index('object', objects)
            writer.set_index('spring', spring)
        return writer.serialize(stamp_ns)


class SceneForcesReader:
    """Checks and splits ``scene_forces`` messages (see the module docstring)."""

    def __init__(self, rows: SceneRows, topic: str = ''):
        self.rows = rows
        self.topic = topic
        self._reader = CloudReader(SCENE_FORCES_LAYOUT, rows.total, topic)
        self._spring_reader = CloudReader(SCENE_FORCES_SPRINGS_LAYOUT, None, topic,
                                          max_points=3 * rows.total)
        #: (shard, shards, stalled) -> the index columns of a well-formed answer of that kind
        self._columns = {}
        #: whether the last answer parsed is marked stalled (no time was left for its
        #: response: its forces are unknown, not zero)
        self.stalled = False
        #: the contact springs of the last message parsed (see :meth:`parse_block`)
        self.planes = None

    def _parse(self, data: bytes):
        """Return the reader's parse of a message of either layout (springs or not).

        A defective message is refused with the defect of the layout it has: a message
        without the ``spring`` field is judged by the layout without springs.
        """
        try:
            return self._spring_reader.parse(data)
        except MessageError as error:
            try:
                return self._reader.parse(data)
            except MessageError as old:
                declared = _SPRING_FIELD in bytes(data[:MAX_FRAME_BYTES + 512])
                raise (error if declared else old) from None

    def parse_block(self, data: bytes) -> Tuple[int, str, np.ndarray, int, int]:
        """Return ``(stamp_ns, frame_id, forces, shard, shards)`` with the forces of every row.

        forces: (rows.total, 3) float64 (N), C-contiguous, objects in the order of ``rows``
        (:meth:`SceneRows.split` cuts them per object); shard / shards: which of how many
        collision nodes answered. Whether the answer is marked stalled is then in
        :attr:`stalled`; the message's contact springs are left in :attr:`planes`: None
        without any, else a dict: scene index -> ``(vertex_ids, planes)``.

        Raises:
            MessageError: on any defect (layout, count, objects, shard, stalled, springs,
                non-finite values).

        """
        stamp, frame, floats, columns = self._parse(data)
        total = self.rows.total
        self.planes = None
        if columns.shape[1] == SPRING + 1:
            if floats.shape[0] < total:
                raise MessageError(self.topic, 'width', 'fewer points than the force rows',
                                   floats.shape[0], f'at least {total} (object:vertices '
                                   f'{self.rows.describe()})')
            if floats.shape[0] > total:
                self.planes = self._springs(floats[total:], columns[total:])
            if columns[:total, SPRING].any():
                raise MessageError(self.topic, 'data.spring', 'a force row has a spring',
                                   int(columns[:total, SPRING].max()), '0 on the first '
                                   f'{total} rows')
            floats = floats[:total]
            columns = columns[:total, :SPRING]
        shard, shards, stalled = ((int(columns[0, 1]), int(columns[0, 2]), int(columns[0, 3]))
                                  if len(columns) else (0, 1, 0))
        key = (shard, shards, stalled)
        expected = self._columns.get(key)
        if expected is None or not np.array_equal(columns, expected):
            self.rows.check_objects(columns[:, 0], self.topic)
            if not (0 <= shard < shards <= MAX_SHARDS) or not (
                    np.all(columns[:, 1] == shard) and np.all(columns[:, 2] == shards)):
                raise MessageError(self.topic, 'data.shard', 'malformed shard columns',
                                   (shard, shards),
                                   f'one shard k < n <= {MAX_SHARDS} per message')
            if stalled not in (0, 1) or not np.all(columns[:, 3] == stalled):
                raise MessageError(self.topic, 'data.stalled', 'malformed stalled column',
                                   stalled, 'the same 0 or 1 in every point')
            if len(self._columns) < 2 * MAX_SHARDS:
                self._columns[key] = np.ascontiguousarray(columns)
        self.stalled = bool(stalled)
        return stamp, frame, floats, shard, shards

    def _springs(self, floats: np.ndarray, columns: np.ndarray):
        """Return per scene object the springs of the spring rows (see the module docstring)."""
        topic = self.topic
        if floats.shape[0] % 2:
            raise MessageError(topic, 'data.spring', 'odd number of spring rows',
                               floats.shape[0], 'two rows per sprung vertex')
        first, second = columns[0::2], columns[1::2]
        if not (np.array_equal(first[:, [0, SPRING]], second[:, [0, SPRING]])
                and first[:, SPRING].all()):
            raise MessageError(topic, 'data.spring', 'spring rows not in pairs of one vertex',
                               None, 'two rows with the same object and spring > 0')
        stiffness = np.linalg.norm(floats[0::2], axis=1)
        offset, damping, speed = floats[1::2].T
        for name, values, low, high, expected in (
                ('stiffness', stiffness, 1e-300, MAX_SPRING_STIFFNESS,
                 f'(0, {MAX_SPRING_STIFFNESS:g}] N/m'),
                ('damping', damping, 0.0, MAX_SPRING_DAMPING,
                 f'[0, {MAX_SPRING_DAMPING:g}] N s/m'),
                ('speed', speed, -MAX_PLANE_SPEED, MAX_PLANE_SPEED,
                 f'|speed| <= {MAX_PLANE_SPEED:g} m/s'),
                ('offset', offset, -MAX_PLANE_OFFSET, MAX_PLANE_OFFSET,
                 f'|offset| <= {MAX_PLANE_OFFSET:g} m')):
            bad = np.flatnonzero(~((values >= low) & (values <= high)))
            if bad.size:
                raise MessageError(topic, f'data.spring.{name}', 'out of range',
                                   float(values[bad[0]]), expected)
        planes = {}
        objects = first[:, 0]
        vertices = first[:, SPRING] - 1
        for index, count in zip(self.rows.indices, self.rows.counts):
            mine = np.flatnonzero(objects == index)
            if not mine.size:
                continue
            ids = vertices[mine]
            if ids.max() >= count or np.unique(ids).shape[0] != ids.shape[0]:
                raise MessageError(topic, 'data.spring', f'object {index}: vertex indices '
                                   'out of range or repeated', int(ids.max()) + 1,
                                   f'1 .. {count}, each once')
            values = np.empty((mine.shape[0], 6))
            values[:, 0:3] = floats[2 * mine]
            values[:, 3:6] = floats[2 * mine + 1]
            planes[index] = (ids.astype(np.int32), values)
        known = sum(p[0].shape[0] for p in planes.values())
        if known != objects.shape[0]:
            raise MessageError(topic, 'data.object', 'spring rows of an object not in this '
                               'scene', sorted(set(objects.tolist())),
                               f'objects {self.rows.indices}')
        return planes

    def parse(self, data: bytes) -> Tuple[int, str, List[np.ndarray], int, int]:
        """Return ``(stamp_ns, frame_id, forces, shard, shards)``.

        forces: one (M, 3) float64 array (N) per object of ``rows``; shard / shards: which of
        how many collision nodes answered (the springs, if any, in :attr:`planes`).

        Raises:
            MessageError: on any defect (layout, count, objects, shard, non-finite values).

        """
        stamp, frame, forces, shard, shards = self.parse_block(data)
        return stamp, frame, self.rows.split(forces), shard, shards
