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

Both travel serialized (:mod:`dftc_ros.nodes.codec`): the writer fills one preallocated
buffer, the reader views the received bytes with ``np.frombuffer``.
"""

from typing import List, Sequence, Tuple

from dftc_ros.nodes.codec import CloudReader, CloudWriter
from dftc_ros.nodes.codec import SCENE_FORCES_LAYOUT, SCENE_STATE_LAYOUT
from dftc_ros.nodes.message_error import MessageError
import numpy as np

#: Most collision nodes that may split the pairs of one scene.
MAX_SHARDS = 64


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


class SceneForcesWriter:
    """Serializes the contact forces of the objects of ``rows`` into one message.

    shard, shards: this answer is from collision node ``shard`` (0-based) of ``shards``.
    """

    def __init__(self, rows: SceneRows, frame_id: str, topic: str = '', shard: int = 0,
                 shards: int = 1):
        self.rows = rows
        self._writer = CloudWriter(SCENE_FORCES_LAYOUT, rows.total, frame_id, topic)
        self._writer.set_index('object', rows.object_column)
        self._writer.set_index('shard', np.full(rows.total, int(shard)))
        self._writer.set_index('shards', np.full(rows.total, int(shards)))
        self._stalled = False

    @property
    def frame_id(self) -> str:
        """Return the frame written in every message."""
        return self._writer.frame_id

    def serialize(self, stamp_ns: int, forces: Sequence[np.ndarray],
                  stalled: bool = False) -> bytes:
        """Return the CDR bytes of one answer; forces: per scene object (M, 3) newtons.

        stalled: the query had no time for its response (its forces say nothing).
        """
        if bool(stalled) != self._stalled:
            self._stalled = bool(stalled)
            self._writer.set_index('stalled', np.full(self.rows.total, int(self._stalled)))
        floats = self._writer.floats
        for index, rows in zip(self.rows.indices, self.rows.slices):
            floats[rows, 0:3] = forces[index]
        return self._writer.serialize(stamp_ns)


class SceneForcesReader:
    """Checks and splits ``scene_forces`` messages (see the module docstring)."""

    def __init__(self, rows: SceneRows, topic: str = ''):
        self.rows = rows
        self.topic = topic
        self._reader = CloudReader(SCENE_FORCES_LAYOUT, rows.total, topic)
        #: (shard, shards, stalled) -> the index columns of a well-formed answer of that kind
        self._columns = {}
        #: whether the last answer parsed is marked stalled (no time was left for its
        #: response: its forces are unknown, not zero)
        self.stalled = False

    def parse_block(self, data: bytes) -> Tuple[int, str, np.ndarray, int, int]:
        """Return ``(stamp_ns, frame_id, forces, shard, shards)`` with the forces of every row.

        forces: (rows.total, 3) float64 (N), C-contiguous, objects in the order of ``rows``
        (:meth:`SceneRows.split` cuts them per object); shard / shards: which of how many
        collision nodes answered. Whether the answer is marked stalled is then in
        :attr:`stalled`.

        Raises:
            MessageError: on any defect (layout, count, objects, shard, stalled, non-finite
                values).

        """
        stamp, frame, floats, columns = self._reader.parse(data)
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
                self._columns[key] = columns
        self.stalled = bool(stalled)
        return stamp, frame, floats, shard, shards

    def parse(self, data: bytes) -> Tuple[int, str, List[np.ndarray], int, int]:
        """Return ``(stamp_ns, frame_id, forces, shard, shards)``.

        forces: one (M, 3) float64 array (N) per object of ``rows``; shard / shards: which of
        how many collision nodes answered.

        Raises:
            MessageError: on any defect (layout, count, objects, shard, non-finite values).

        """
        stamp, frame, forces, shard, shards = self.parse_block(data)
        return stamp, frame, self.rows.split(forces), shard, shards
