"""Physical plausibility bounds on what comes in from outside (ROS-free).

The nodes read these bounds from their parameters and call the checks below at each input;
each check returns None for a plausible input, or the reason it is refused (a sentence that
names the value and the bound), so the caller can drop, count and log it.

* :class:`CommandLimits` and :func:`command_twist`: a stream of stamped pose commands becomes
  a twist only over a sane interval, within the largest commanded speed and acceleration;
  stamps older than the held command, or further ahead of the simulated time than a bound,
  are refused.
* :func:`coordinate_problem`: positions (and other vectors) within a largest magnitude.
* :func:`force_problem`: per-vertex forces within a largest magnitude.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

from dftc_ros.core.physics.rigid import quaternion_multiply
import numpy as np


class CommandRefused(ValueError):
    """A pose command breaks a bound of :class:`CommandLimits`; the message says which."""


@dataclass(frozen=True)
class CommandLimits:
    """Bounds on a stream of stamped pose commands (SI units, simulated seconds).

    min_interval: a twist is estimated only over at least this many seconds between the two
    commands it differences (closer commands move the pose and keep the estimate).
    max_speed (m/s) / max_angular_speed (rad/s): largest speed a command may imply, over
    max(interval, min_interval). max_acceleration (m/s^2): largest change of the estimated
    linear velocity per second. max_lead: largest time a stamp may be ahead of the
    simulated time.
    """

    min_interval: float = 1e-3
    max_speed: float = 2.0
    max_angular_speed: float = 50.0
    max_acceleration: float = 1000.0
    max_lead: float = 2.0


def _rotation_vector(orientation: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Return the rotation vector (rad) that turns quaternion ``previous`` into ``orientation``."""
    relative = quaternion_multiply(orientation, previous * np.array([-1.0, -1.0, -1.0, 1.0]))
    if relative[3] < 0:
        relative = -relative
    sine = float(np.linalg.norm(relative[:3]))
    if sine == 0.0:
        return np.zeros(3)
    angle = 2.0 * math.atan2(sine, relative[3])
    return relative[:3] / sine * angle


def command_twist(limits: CommandLimits, now: float, stamp: float,
                  anchor: Optional[Tuple[float, np.ndarray, np.ndarray]],
                  held_stamp: Optional[float], linear: np.ndarray,
                  position: np.ndarray, orientation: np.ndarray
                  ) -> Tuple[Optional[np.ndarray], Optional[np.ndarray], bool]:
    """Judge one stamped command and estimate the twist it implies.

    Args:
        limits: the bounds.
        now: simulated time (s) of the body receiving the command.
        stamp: the command's stamp (s, simulated time).
        anchor: (stamp, position, orientation) of the command the last twist was estimated
            from, or None (first stamped command).
        held_stamp: stamp of the newest accepted command, or None.
        linear: the current linear velocity estimate (m/s), for the acceleration bound.
        position, orientation: the command (m; unit quaternion x, y, z, w).

    Returns:
        (linear, angular, new_anchor): the new twist (None, None when the interval since
        the anchor is below ``min_interval``: keep the old one) and whether this command
        becomes the anchor.

    Raises:
        CommandRefused: the stamp is older than the held command or too far ahead, or the
            command implies a speed or acceleration beyond the bounds.

    """
    if held_stamp is not None and stamp < held_stamp:
        raise CommandRefused(f'stamp {stamp:.9f} s is older than the command already held '
                             f'({held_stamp:.9f} s)')
    if stamp - now > limits.max_lead:
        raise CommandRefused(f'stamp {stamp:.9f} s is {stamp - now:.3g} s ahead of the '
                             f'simulated time {now:.6f} s (at most max_command_lead '
                             f'{limits.max_lead:g} s; drive on sim time, /clock)')
    if anchor is None:
        return np.zeros(3), np.zeros(3), True
    anchor_stamp, anchor_position, anchor_orientation = anchor
    interval = stamp - anchor_stamp
    window = max(interval, limits.min_interval)
    shift = position - anchor_position
    speed = float(np.linalg.norm(shift)) / window
    if not speed <= limits.max_speed:
        raise CommandRefused(f'moves {float(np.linalg.norm(shift)):.4g} m in {interval:.3g} s '
                             f'(over at least min_command_interval {limits.min_interval:g} s: '
                             f'{speed:.4g} m/s), above max_command_speed '
                             f'{limits.max_speed:g} m/s')
    turn = _rotation_vector(orientation, anchor_orientation)
    angular_speed = float(np.linalg.norm(turn)) / window
    if not angular_speed <= limits.max_angular_speed:
        raise CommandRefused(f'turns {float(np.linalg.norm(turn)):.4g} rad in {interval:.3g} s '
                             f'({angular_speed:.4g} rad/s), above max_command_angular_speed '
                             f'{limits.max_angular_speed:g} rad/s')
    if interval < limits.min_interval:
        return None, None, False
    velocity = shift / interval
    acceleration = float(np.linalg.norm(velocity - linear)) / interval
    if not acceleration <= limits.max_acceleration:
        raise CommandRefused(f'changes the velocity by {acceleration * interval:.4g} m/s in '
                             f'{interval:.3g} s ({acceleration:.4g} m/s^2), above '
                             f'max_command_acceleration {limits.max_acceleration:g} m/s^2')
    return velocity, turn / interval, True


def coordinate_problem(values: np.ndarray, bound: float, what: str = 'coordinate',
                       unit: str = 'm', bound_name: str = 'the largest allowed magnitude'
                       ) -> Optional[str]:
    """Return None if every entry of ``values`` has magnitude <= ``bound``, else the reason."""
    values = np.asarray(values)
    if values.size == 0:
        return None
    magnitude = np.abs(values)
    worst = int(np.argmax(magnitude))
    if not magnitude.flat[worst] <= bound:
        index = np.unravel_index(worst, values.shape)
        return (f'{what}{[int(i) for i in index]} = {float(values[index]):.6g} {unit} '
                f'is beyond {bound_name} {bound:g} {unit}')
    return None


def force_problem(forces: np.ndarray, bound: float) -> Optional[str]:
    """Return None if every per-vertex force (N, 3) has norm <= ``bound`` newtons."""
    forces = np.asarray(forces, dtype=np.float64)
    if forces.size == 0:
        return None
    with np.errstate(over='ignore'):
        norms = np.linalg.norm(forces, axis=1)
    worst = int(np.argmax(norms))
    if not norms[worst] <= bound:
        return (f'force on vertex {worst} is {float(norms[worst]):.6g} N, above '
                f'max_force_per_vertex {bound:g} N')
    return None
