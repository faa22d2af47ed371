"""doc/topics.md and the README carry the generated topic, QoS and parameter tables."""

from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes import collision_node, physics_node, qos, topics  # noqa: E402, I100
from dftc_ros.nodes.parameters import specs_to_markdown  # noqa: E402

pytestmark = pytest.mark.ros

DOC = Path(__file__).resolve().parents[2] / 'doc' / 'topics.md'
README = Path(__file__).resolve().parents[2] / 'README.md'


@pytest.mark.parametrize('table', [
    topics.markdown_table, qos.markdown_table,
    lambda: specs_to_markdown(physics_node.PHYSICS_PARAMETERS),
    lambda: specs_to_markdown(collision_node.COLLISION_PARAMETERS)],
    ids=['topics', 'qos', 'physics_parameters', 'collision_parameters'])
def test_doc_holds_the_generated_table(table):
    assert table() in DOC.read_text(), 'doc/topics.md is out of date: regenerate the table'


def test_readme_holds_the_generated_topic_table():
    assert topics.markdown_table() in README.read_text(), \
        'README.md is out of date: paste the table of dftc_ros.nodes.topics.markdown_table()'


def test_every_topic_leaf_of_the_code_is_in_the_table():
    names = {row.name for row in topics.TOPICS}
    for leaf in (topics.COARSE_STATE, topics.DENSE_POINTS, topics.MESH, topics.CONTACT_FORCES,
                 topics.WRENCH, topics.SPHERES, topics.POSE, topics.POSE_COMMAND,
                 topics.SURFACE_MARKER):
        assert topics.object_topic('<object>', leaf) in names
    assert {topics.CLOCK, topics.DIAGNOSTICS} <= names
    assert all(row.profile in qos.PROFILES for row in topics.TOPICS)
