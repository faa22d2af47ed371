"""doc/topics.md lists exactly the parameters each node lets ``ros2 param set`` change."""

from pathlib import Path
import re

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import collision_node, physics_node  # noqa: E402, I100

pytestmark = pytest.mark.ros

DOC = Path(__file__).resolve().parents[1] / 'doc' / 'topics.md'


def documented_runtime_parameters(node: str) -> set:
    """Return the backticked names of the paragraph 'Run-time parameters of the NODE'."""
    text = DOC.read_text()
    start = text.index(f'Run-time parameters of the {node}')
    paragraph = text[start:text.index('\n\n', start)]
    listing = paragraph[:paragraph.index('refused value')]
    return set(re.findall(r'`([a-z_]+)`', listing)) - {'ros2'}


@pytest.mark.parametrize('node, specs', [
    ('physics node', physics_node.PHYSICS_PARAMETERS),
    ('collision node', collision_node.COLLISION_PARAMETERS)], ids=['physics', 'collision'])
def test_the_doc_lists_every_writable_parameter_and_no_read_only_one(node, specs):
    writable = {spec.name for spec in specs if not spec.read_only}
    assert writable, 'no writable parameter found: the specs changed shape'
    assert documented_runtime_parameters(node) == writable
