"""Both nodes in one process on one executor (the ``simulation`` executable, the demo).

The physics node calls the collision node directly (:meth:`PhysicsNode.attach_collision`):
the physics -> collision -> forces loop runs at the speed of the core, without serializing
the state or waiting for an executor round, and every answer is fresh (0 steps old) in both
modes. Everything else is as with two processes: both nodes keep their names, publish every
external topic with the same names, types, QoS, stamps and diagnostics, and the internal
``scene_state`` / ``scene_forces`` are still published while someone (a logger) subscribes;
only the two internal subscriptions are not made. Parameters are per node, so one
``--params-file`` holding a ``physics_node:`` and a ``collision_node:`` section configures
both (see ``config/physics_node_params.yaml`` and ``config/collision_node_params.yaml``).
"""

import sys
import time
from typing import Optional, Sequence

from dftc_ros.nodes.collision_node import CollisionNode
from dftc_ros.nodes.fast_spin import FAST_PHASE_S
from dftc_ros.nodes.node_support import run_executable
from dftc_ros.nodes.physics_node import PhysicsNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

#: Longest burst of physics steps (wall seconds) between two executor rounds (see
#: :data:`dftc_ros.nodes.fast_spin.FAST_PHASE_S`).
SIMULATION_BURST_S = FAST_PHASE_S


class Simulation:
    """A physics node and a collision node on one SingleThreadedExecutor.

    context: the rclpy context (None: the default one). physics_parameters /
    collision_parameters: ``rclpy.parameter.Parameter`` overrides for each node; they win
    over the command line's ``--ros-args`` (rclpy's rule for ``parameter_overrides``). The
    collision node is created first, then attached to the physics node.
    """

    def __init__(self, context=None,
                 physics_parameters: Sequence[Parameter] = (),
                 collision_parameters: Sequence[Parameter] = ()):
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.physics: Optional[PhysicsNode] = None
        self.collision: Optional[CollisionNode] = None
        try:
            self.collision = CollisionNode(context=context, direct=True,
                                           parameter_overrides=list(collision_parameters))
            self.physics = PhysicsNode(context=context, direct=True,
                                       parameter_overrides=list(physics_parameters))
            self.physics.attach_collision(self.collision)
        except BaseException:
            self.close()
            raise
        self.executor.add_node(self.collision)
        self.executor.add_node(self.physics)
        # Bursts end at the next due timer of either node, at the latest after this long:
        # an executor round (both nodes, their services and events) costs ~1-2 ms here,
        # so it comes once per many steps; parameter requests wait at most this long.
        self.physics.burst_s = SIMULATION_BURST_S

    def spin_once(self, timeout_sec: float = 0.1) -> None:
        """Run at most one ready callback of either node (at most one physics step)."""
        burst, self.physics.burst_s = self.physics.burst_s, 0.0
        try:
            self.executor.spin_once(timeout_sec=timeout_sec)
        finally:
            self.physics.burst_s = burst

    def run_until(self, step: int, timeout_s: float = 600.0) -> bool:
        """Spin (the physics stepping in bursts) until step index ``step``; False on timeout."""
        self.physics.step_limit = step
        deadline = time.monotonic() + timeout_s
        try:
            while self.physics.world.step_index < step:
                if time.monotonic() > deadline:
                    return False
                self.executor.spin_once(timeout_sec=0.1)
        finally:
            self.physics.step_limit = None
        return True

    def spin(self) -> None:
        """Run until shutdown (the physics steps in bursts between executor rounds)."""
        self.executor.spin()

    def close(self) -> None:
        """Destroy both nodes and shut the executor down (safe to call twice)."""
        for node in (self.physics, self.collision):
            if node is not None:
                node.destroy_node()
        self.physics = self.collision = None
        self.executor.shutdown(timeout_sec=1.0)


def main(args=None) -> int:
    """Run both nodes in this process until Ctrl-C or shutdown (``simulation`` executable)."""
    return run_executable('simulation', Simulation, lambda simulation: simulation.spin(),
                          lambda simulation: simulation.close(), args)


if __name__ == '__main__':
    sys.exit(main())
