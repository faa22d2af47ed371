"""Contact springs in the physics node: which answer's planes a step loads, what acted.

Mixed into :class:`~dftc_ros.nodes.physics_node.PhysicsNode`. A collision node with
``contact_springs`` sends, with the forces of ``scene_forces``, its active contacts as
per-vertex moving planes (:mod:`dftc_ros.nodes.scene_messages`). With ``substep_contact``
the physics node hands the planes of the answer whose forces the step applies to
:meth:`PhysicsWorld.step <dftc_ros.core.world.PhysicsWorld.step>`, aged by the time from
the state they answer to the step's start (a pipelined answer is one step old: its planes
move on by their speed times that), so every explicit FEM substep re-evaluates the contact
(physics.vertex_contact) instead of holding the answer's force over the step. Springs are
taken from one collision node only (an unsharded scene: the shards' planes of one vertex
would not add up); otherwise, or from an answer without springs, the forces are held as
before. Per object, /diagnostics then reports ``contact_vertices`` (vertices whose contact
the last step re-evaluated) and ``contact_force_n``, the norm of the net contact force that
acted over the last step (the mean of the re-evaluated forces; the held forces' sum
otherwise).
"""

from typing import Dict, List, Optional, Tuple

import numpy as np


class SpringIntake:
    """Contact planes of the held answers, and the forces that acted (a mixin)."""

    def _keep_planes(self, stamp: int, shard: int, planes: Optional[Dict]) -> None:
        """Hold the planes (dict by scene index, or None) of ``shard``'s answer to ``stamp``."""
        held = self.__dict__.setdefault('_answer_planes', {})
        if planes is None:
            held.pop(shard, None)
        else:
            held[shard] = (stamp, planes)

    def _springs_for_step(self, forces_stamp: Optional[int]) -> Tuple[Optional[List], float]:
        """Return ``(contact_springs, springs_age)`` for PhysicsWorld.step.

        forces_stamp: the stamp (ns) of the answer whose forces this step applies (None:
        none). (None, 0.0) holds the forces: sharded, no springs in that answer.
        """
        if forces_stamp is None:
            return None, 0.0
        if self._local is not None:
            entry = getattr(self._local, 'last_planes', None)
        elif self._shard_count == 1 and not self._lost_shards:
            entry = self.__dict__.get('_answer_planes', {}).get(0)
        else:
            return None, 0.0
        if entry is None or entry[0] != forces_stamp or (
                self._stamp_ns - entry[0]) // self._dt_ns > self.params['stale_force_steps']:
            return None, 0.0
        stamp, planes = entry
        springs = [planes.get(i) for i in range(len(self.objects))] \
            if isinstance(planes, dict) else planes
        return springs, max(0, self._stamp_ns - stamp) * 1e-9

    def _world_step(self, forces):
        """Step the world with ``forces`` and the springs of their answer; return its step.

        The step is kept for /diagnostics (:meth:`contact_statistics`).
        """
        springs, age = None, 0.0
        if self.params['substep_contact']:
            stamp = self._force_stamp_ns if any(f is not None for f in forces) else None
            springs, age = self._springs_for_step(stamp)
        report = self.world.step(forces, None, springs, age)
        self._acting_step = report
        return report

    def contact_statistics(self, index: int) -> Dict[str, object]:
        """Return object ``index``'s ``contact_vertices`` and ``contact_force_n`` (N)."""
        report = getattr(self, '_acting_step', None)
        values: Dict[str, object] = {
            'contact_vertices': int(self.world.counters.contact_vertices[index])}
        force = None if report is None else report.acting_forces(index)
        values['contact_force_n'] = 0.0 if force is None else float(
            np.linalg.norm(force.sum(axis=0)))
        return values
