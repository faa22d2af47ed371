"""Notice a second publisher on a topic that must have one (issue 11 D5).

Two physics nodes on one scene and domain both publish every ``coarse_state``: the collision
node sees time jump back and forth and answers half as often, and nothing said why. A
:class:`PublisherWatch` counts the publishers of the topics a node reads (at most one source
each) and of the topics it publishes itself (no one else), from the ROS graph, each time the
node publishes its diagnostics; an extra publisher is logged (once when it appears, then at
most every ``throttle_s``) and reported in ``/diagnostics``.
"""

import time
from typing import Dict, Sequence

from dftc_ros.nodes import topics


def likely_source(topic: str) -> str:
    """Return who most likely publishes ``topic`` a second time (for the warning's hint)."""
    name = topic.rsplit('/', 1)[-1]
    if name in (topics.SCENE_FORCES, topics.CONTACT_FORCES, topics.WRENCH):
        return 'a second collision node on this scene and domain'
    if name == topics.POSE_COMMAND:
        return 'a second driver commanding this body'
    return 'a second physics node on this scene and domain'


class PublisherWatch:
    """Publisher counts of a node's single-source topics.

    node: an rclpy node. inputs: topics the node subscribes to that one publisher feeds.
    outputs: topics the node itself publishes, which nobody else should.
    """

    def __init__(self, node, inputs: Sequence[str], outputs: Sequence[str] = (),
                 throttle_s: float = 10.0, clock=time.monotonic):
        self._node = node
        self._allowed = dict.fromkeys(inputs, 1)
        for topic in outputs:
            self._allowed[topic] = 1
        self._throttle_s = float(throttle_s)
        self._clock = clock
        self._logged_at: Dict[str, float] = {}
        #: Topic -> publishers counted there at the last check, where more than allowed.
        self.extra: Dict[str, int] = {}
        self.detections = 0

    def check(self) -> Dict[str, int]:
        """Count the publishers now; log and return the topics that have too many."""
        extra = {}
        for topic, allowed in self._allowed.items():
            count = self._node.count_publishers(topic)
            if count > allowed:
                extra[topic] = count
        now = self._clock()
        for topic, count in extra.items():
            if topic not in self.extra:
                self.detections += 1
            last = self._logged_at.get(topic)
            if topic not in self.extra or last is None or now - last >= self._throttle_s:
                self._node.get_logger().warning(
                    f'{topic} has {count} publishers, expected at most '
                    f'{self._allowed[topic]}: another node publishes the same topic '
                    f'({likely_source(topic)}?); its messages mix with ours')
                self._logged_at[topic] = now
        self.extra = extra
        return extra

    def statistics(self) -> Dict[str, object]:
        """Return the diagnostics values: how many topics have extra publishers, and which."""
        values: Dict[str, object] = {'topics_with_extra_publishers': len(self.extra),
                                     'extra_publisher_detections': self.detections}
        for topic, count in sorted(self.extra.items()):
            values[f'publishers {topic}'] = count
        return values
