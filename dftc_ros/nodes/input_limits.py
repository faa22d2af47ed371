"""Input bounds of the nodes (issue 11): parameters, and the checks at each input topic.

The bounds are parameters of the nodes (the rows below join each node's spec table), read by
the checks here, which raise :class:`~dftc_ros.nodes.conversions.MessageError` naming the
topic, the field, the value (shortened) and the bound; the node drops, counts and logs the
message (:class:`~dftc_ros.nodes.node_support.InputGuard`, throttled). The plausibility
tests themselves are ROS-free, in :mod:`dftc_ros.core.limits`.
"""

from typing import Mapping, Optional

from dftc_ros.core.limits import CommandLimits, coordinate_problem, force_problem
from dftc_ros.nodes.conversions import MessageError
from dftc_ros.nodes.parameters import ParameterSpec
import numpy as np

#: Longest text of a refused value quoted in an error (a 100 kB frame_id is not logged whole).
QUOTE_CHARACTERS = 64

MAX_FRAME_ID_LENGTH = ParameterSpec(
    'max_frame_id_length', 256,
    'Longest header.frame_id accepted on any input topic (and for the frame_id parameter)',
    minimum=1, maximum=4096)
MAX_COORDINATE = ParameterSpec(
    'max_coordinate', 1.0e4,
    'Largest |coordinate| of an incoming position (states, forces, pose commands); beyond '
    'it the message is dropped', unit='m', minimum=1e-3, maximum=1e12)

#: Default bound (N) of one coarse vertex's contact force, the same in both nodes: the
#: collision node never sends more, the physics node drops an answer holding more.
MAX_FORCE_PER_VERTEX_N = 100.0

#: Bounds of the physics node's inputs (pose commands, contact forces).
PHYSICS_LIMITS = (
    ParameterSpec(
        'min_command_interval', 1e-3,
        'Pose commands become a velocity only over at least this much simulated time',
        unit='s', minimum=1e-6, maximum=10.0),
    ParameterSpec(
        'max_command_speed', 2.0,
        'Largest speed a pose command may imply (over min_command_interval at least); '
        'faster commands are dropped', unit='m/s', minimum=1e-6, maximum=1e4),
    ParameterSpec(
        'max_command_angular_speed', 50.0,
        'Largest angular speed a pose command may imply; faster commands are dropped',
        unit='rad/s', minimum=1e-6, maximum=1e5),
    ParameterSpec(
        'max_command_acceleration', 1000.0,
        'Largest change of the commanded velocity per second; beyond it commands are dropped',
        unit='m/s^2', minimum=1e-6, maximum=1e7),
    ParameterSpec(
        'max_command_lead', 2.0,
        'Pose commands stamped further ahead of the simulated time than this are dropped',
        unit='s', minimum=0.0, maximum=1e6),
    ParameterSpec(
        'max_force_per_vertex', MAX_FORCE_PER_VERTEX_N,
        'Largest contact force on one coarse vertex; a force message with a larger one is '
        'dropped', unit='N', minimum=1e-6, maximum=1e9),
    MAX_COORDINATE,
    MAX_FRAME_ID_LENGTH,
)

#: Bounds of the collision node's inputs (coarse states) and of the forces it sends.
COLLISION_LIMITS = (
    MAX_COORDINATE,
    ParameterSpec(
        'max_state_speed', 1.0e4,
        'Largest |velocity component| of an incoming coarse state; beyond it the state is '
        'dropped', unit='m/s', minimum=1e-3, maximum=1e12),
    MAX_FRAME_ID_LENGTH,
    ParameterSpec(
        'max_force_per_vertex', MAX_FORCE_PER_VERTEX_N,
        'Largest contact force sent on one coarse vertex: a larger one is scaled down to it '
        '(direction kept; counted as clamped_vertices, logged); keep it at most the physics '
        "node's max_force_per_vertex, which drops an answer holding a larger one",
        unit='N', minimum=1e-6, maximum=1e9),
)


def quote(value, limit: int = QUOTE_CHARACTERS) -> str:
    """Return ``repr(value)`` cut to about ``limit`` characters (with the full length)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    return f'{text[:limit]}... ({len(text)} characters)'


def command_limits(params: Mapping) -> CommandLimits:
    """Return the :class:`CommandLimits` of a physics node's parameter values."""
    return CommandLimits(
        min_interval=params['min_command_interval'], max_speed=params['max_command_speed'],
        max_angular_speed=params['max_command_angular_speed'],
        max_acceleration=params['max_command_acceleration'],
        max_lead=params['max_command_lead'])


def check_frame(frame_id: str, expected: Optional[str], params: Mapping, topic: str,
                what: str = 'message') -> None:
    """Refuse a ``header.frame_id`` longer than the bound or other than ``expected``."""
    limit = params['max_frame_id_length']
    if len(frame_id) > limit:
        raise MessageError(topic, 'header.frame_id', 'frame_id too long', None,
                           f'at most max_frame_id_length {limit} characters, got '
                           f'{len(frame_id)}: {quote(frame_id)}')
    if expected is not None and frame_id != expected:
        raise MessageError(topic, 'header.frame_id', f'{what} is in another frame', None,
                           f'{expected!r}, got {quote(frame_id)}')


def check_positions(values: np.ndarray, params: Mapping, topic: str,
                    field: str = 'positions') -> None:
    """Refuse positions (m) beyond ``max_coordinate``."""
    reason = coordinate_problem(values, params['max_coordinate'], field,
                                bound_name='max_coordinate')
    if reason:
        raise MessageError(topic, field, reason)


def check_state(positions: np.ndarray, velocities: np.ndarray, params: Mapping,
                topic: str) -> None:
    """Refuse a coarse state beyond ``max_coordinate`` or ``max_state_speed``."""
    check_positions(positions, params, topic)
    reason = coordinate_problem(velocities, params['max_state_speed'], 'velocities', 'm/s',
                                'max_state_speed')
    if reason:
        raise MessageError(topic, 'velocities', reason)


#: A vertex force no component of which exceeds bound / sqrt(3) has a norm within the bound.
_INV_SQRT3 = 1.0 / np.sqrt(3.0)


def check_forces(forces: np.ndarray, params: Mapping, topic: str) -> None:
    """Refuse a force cloud with a per-vertex force above ``max_force_per_vertex``."""
    bound = params['max_force_per_vertex']
    forces = np.asarray(forces)
    if forces.size and np.abs(forces).max() <= bound * _INV_SQRT3:
        return  # every norm is within the bound (NaN compares False: the exact look)
    reason = force_problem(forces, bound)
    if reason:
        raise MessageError(topic, 'forces', reason)


def check_scene_state(positions: np.ndarray, velocities: np.ndarray, rows, params: Mapping,
                      topic: str) -> None:
    """:func:`check_state` on every row of a scene state at once ((total, 3) arrays).

    rows: the :class:`~dftc_ros.nodes.scene_messages.SceneRows` of the message; a refusal
    names the vertex within its object, as a check per object would.
    """
    try:
        check_state(positions, velocities, params, topic)
    except MessageError:
        for p, v in zip(rows.split(positions), rows.split(velocities)):
            check_state(p, v, params, topic)
        raise


def check_scene_forces(forces: np.ndarray, rows, params: Mapping, topic: str) -> None:
    """:func:`check_forces` on every row of a scene answer at once ((total, 3) newtons).

    rows: as for :func:`check_scene_state`.
    """
    try:
        check_forces(forces, params, topic)
    except MessageError:
        for values in rows.split(forces):
            check_forces(values, params, topic)
        raise


def check_frame_id_length(values) -> Optional[str]:
    """Cross-field validator: the ``frame_id`` parameter within ``max_frame_id_length``."""
    frame = values.get('frame_id')
    limit = values.get('max_frame_id_length')
    if frame is not None and limit is not None and len(frame) > limit:
        return (f"parameter 'frame_id' has {len(frame)} characters, more than "
                f'max_frame_id_length {limit}')
    return None


def apply_command_limits(world, params: Mapping) -> None:
    """Give every kinematic body of a PhysicsWorld the command bounds of ``params``."""
    from dftc_ros.core.world import PosedBody

    bounds = command_limits(params)
    for body in world.bodies:
        if isinstance(body, PosedBody):
            body.limits = bounds
