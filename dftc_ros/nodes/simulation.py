"""Both nodes in one process on one executor (the ``simulation`` executable, the demo).

The two nodes still talk over their topics exactly as in two processes (the middleware
delivers in-process messages without the network), so a single-process run exercises the same
code paths; it only saves a process and shares one core. Parameters are per node, so one
``--params-file`` holding a ``physics_node:`` and a ``collision_node:`` section configures
both (see ``config/physics_node_params.yaml`` and ``config/collision_node_params.yaml``).
"""

import sys
from typing import Optional, Sequence

from dftc_ros.nodes.collision_node import CollisionNode
from dftc_ros.nodes.node_support import run_executable
from dftc_ros.nodes.physics_node import PhysicsNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter


class Simulation:
    """A physics node and a collision node on one SingleThreadedExecutor.

    context: the rclpy context (None: the default one). physics_parameters /
    collision_parameters: ``rclpy.parameter.Parameter`` overrides for each node; they win
    over the command line's ``--ros-args`` (rclpy's rule for ``parameter_overrides``). The
    collision node is created first, so it can answer the physics node's first state.
    """

    def __init__(self, context=None,
                 physics_parameters: Sequence[Parameter] = (),
                 collision_parameters: Sequence[Parameter] = ()):
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.physics: Optional[PhysicsNode] = None
        self.collision: Optional[CollisionNode] = None
        try:
            self.collision = CollisionNode(context=context,
                                           parameter_overrides=list(collision_parameters))
            self.physics = PhysicsNode(context=context,
                                       parameter_overrides=list(physics_parameters))
        except BaseException:
            self.close()
            raise
        self.executor.add_node(self.collision)
        self.executor.add_node(self.physics)

    def spin_once(self, timeout_sec: float = 0.1) -> None:
        """Run at most one ready callback of either node."""
        self.executor.spin_once(timeout_sec=timeout_sec)

    def spin(self) -> None:
        """Run until shutdown."""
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
