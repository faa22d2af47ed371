"""Tests of dftc_ros.nodes.parameters on real rclpy nodes (private context per test)."""

import contextlib
import math

import pytest

pytest.importorskip('rclpy')

from dftc_ros.nodes.parameters import DEADLINE  # noqa: E402, I100
from dftc_ros.nodes.parameters import declare_parameters  # noqa: E402
from dftc_ros.nodes.parameters import ParameterError  # noqa: E402
from dftc_ros.nodes.parameters import ParameterSpec  # noqa: E402
from dftc_ros.nodes.parameters import specs_to_markdown  # noqa: E402
from dftc_ros.nodes.parameters import specs_to_yaml  # noqa: E402
from dftc_ros.nodes.parameters import validate_specs  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
import yaml  # noqa: E402

pytestmark = pytest.mark.ros

SPECS = (
    DEADLINE,
    ParameterSpec('min_radius', 0.01, 'Smallest sphere radius drawn', unit='m', minimum=0.0,
                  maximum=1.0, constraints='min_radius < max_radius'),
    ParameterSpec('max_radius', 0.5, 'Largest sphere radius drawn', unit='m', minimum=0.0,
                  maximum=10.0, constraints='min_radius < max_radius'),
    ParameterSpec('max_level', 3, 'Deepest sphere-tree level traversed', minimum=0, maximum=8),
    ParameterSpec('mode', 'free_running', 'How physics and collision are synchronized',
                  choices=('free_running', 'lockstep')),
    ParameterSpec('scene', 'default.yaml', 'Scene file', read_only=True),
    ParameterSpec('publish_markers', True, 'Publish sphere markers'),
    ParameterSpec('gravity', [0.0, 0.0, -9.81], 'Gravity vector', unit='m/s^2',
                  minimum=-100.0, maximum=100.0),
    ParameterSpec('solver.substeps', 4, 'FEM substeps per physics step', minimum=1,
                  maximum=1000),
    ParameterSpec('solver.integrator', 'rk4', 'Time integrator', choices=('rk4', 'euler')),
)


def radii_ordered(values):
    if not values['min_radius'] < values['max_radius']:
        return (f"min_radius ({values['min_radius']} m) must be smaller than max_radius "
                f"({values['max_radius']} m)")
    return None


class Recorder:
    """Collect the post-set side-effect calls."""

    def __init__(self):
        self.calls = []

    def __call__(self, changed, values):
        self.calls.append((changed, values))


def make_table(ros, name='params_under_test', overrides=None, specs=SPECS):
    node = ros.node(name, parameter_overrides=overrides or [])
    recorder = Recorder()
    table = declare_parameters(node, specs, validators=[radii_ordered], on_change=recorder)
    return node, table, recorder


@contextlib.contextmanager
def node_with_arguments(arguments, domain_id, name='params_under_test'):
    """Yield a node on its own context initialized with command-line ``arguments``."""
    context = Context()
    rclpy.init(args=['prog'] + list(arguments), context=context, domain_id=domain_id)
    node = Node(name, context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_descriptors_carry_description_unit_range_and_read_only(ros):
    node, table, _ = make_table(ros)
    deadline = node.describe_parameter('deadline')
    assert deadline.type == ParameterType.PARAMETER_DOUBLE
    assert deadline.description.endswith('[s]')
    assert (deadline.floating_point_range[0].from_value,
            deadline.floating_point_range[0].to_value) == (1e-6, 10.0)
    assert '1e-06 .. 10 s' in deadline.additional_constraints
    level = node.describe_parameter('max_level')
    assert (level.integer_range[0].from_value, level.integer_range[0].to_value) == (0, 8)
    assert node.describe_parameter('scene').read_only
    assert "'lockstep'" in node.describe_parameter('mode').additional_constraints
    assert 'min_radius < max_radius' in node.describe_parameter(
        'max_radius').additional_constraints
    assert table.values == {spec.name: spec.default for spec in SPECS}
    assert table['solver.substeps'] == node.get_parameter('solver.substeps').value == 4


@pytest.mark.parametrize('value, reason', [
    (20.0, 'out of range'),
    (0.0, 'out of range'),
    (-1.0, 'out of range'),
    (math.nan, 'out of range'),
    (math.inf, 'out of range'),
    ('fast', 'Wrong parameter type'),
])
def test_out_of_range_deadline_is_refused_and_node_keeps_running(ros, value, reason):
    node, table, recorder = make_table(ros)
    result = node.set_parameters([Parameter('deadline', value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    assert node.get_parameter('deadline').value == table['deadline'] == DEADLINE.default
    assert recorder.calls == []
    accepted = node.set_parameters([Parameter('deadline', value=0.02)])[0]
    assert accepted.successful
    assert table['deadline'] == 0.02


@pytest.mark.parametrize('value', [DEADLINE.minimum, DEADLINE.maximum, 1])
def test_deadline_bounds_and_integers_are_accepted(ros, value):
    node, table, recorder = make_table(ros)
    assert node.set_parameters([Parameter('deadline', value=value)])[0].successful
    assert table['deadline'] == float(value)
    assert isinstance(node.get_parameter('deadline').value, float)
    assert recorder.calls == [({'deadline': float(value)}, table.values)]


def test_spec_checks_refuse_what_rclpy_does_not(ros):
    node, table, _ = make_table(ros)
    refusals = {
        'mode': 'turbo',
        'gravity': [0.0, 0.0, 1e6],
        'solver.integrator': 'leapfrog',
    }
    for name, value in refusals.items():
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert repr(name) in result.reason
    assert list(node.get_parameter('gravity').value) == [0.0, 0.0, -9.81]
    assert node.set_parameters([Parameter('gravity', value=[0, 0, -3])])[0].successful
    assert table['gravity'] == [0.0, 0.0, -3.0]


def test_read_only_parameter_is_refused_at_run_time(ros):
    node, table, _ = make_table(ros)
    result = node.set_parameters([Parameter('scene', value='other.yaml')])[0]
    assert not result.successful and 'read-only' in result.reason
    assert table['scene'] == 'default.yaml'


def test_cross_field_rule_refuses_with_reason_and_allows_atomic_change(ros):
    node, table, recorder = make_table(ros)
    result = node.set_parameters([Parameter('min_radius', value=0.9)])[0]
    assert not result.successful
    assert 'min_radius (0.9 m) must be smaller than max_radius (0.5 m)' == result.reason
    assert table['min_radius'] == 0.01 and recorder.calls == []
    atomic = node.set_parameters_atomically([Parameter('max_radius', value=2.0),
                                             Parameter('min_radius', value=0.9)])
    assert atomic.successful
    assert (table['min_radius'], table['max_radius']) == (0.9, 2.0)
    assert recorder.calls[-1][0] == {'max_radius': 2.0, 'min_radius': 0.9}


def test_foreign_parameters_are_left_alone(ros):
    node, table, recorder = make_table(ros)
    assert node.set_parameters([Parameter('use_sim_time', value=True)])[0].successful
    assert recorder.calls == []
    assert 'use_sim_time' not in table.values


def test_integer_override_for_float_parameter_is_converted(ros):
    node, table, _ = make_table(ros, overrides=[Parameter('deadline', value=2),
                                                Parameter('scene', value='bunny.yaml')])
    assert table['deadline'] == 2.0
    assert node.get_parameter('deadline').type_ == Parameter.Type.DOUBLE
    assert table['scene'] == 'bunny.yaml'


@pytest.mark.parametrize('overrides, match', [
    ([Parameter('deadline', value=20.0)], "'deadline'.*overrides.*out of range"),
    ([Parameter('mode', value='turbo')], "'mode'.*not one of"),
    ([Parameter('max_level', value=1.5)], "'max_level'.*expected int"),
    ([Parameter('min_radius', value=0.7), Parameter('max_radius', value=0.6)],
     'must be smaller than max_radius'),
])
def test_invalid_start_values_raise_parameter_error(ros, overrides, match):
    with pytest.raises(ParameterError, match=match):
        make_table(ros, overrides=overrides)


def test_params_file_and_command_line(tmp_path, ros_domain_id):
    values = {'deadline': 0.25, 'max_level': 2, 'mode': 'lockstep',
              'gravity': [0.0, -9.81, 0.0], 'solver.substeps': 16,
              'solver.integrator': 'euler', 'scene': 'dragon_dragon.yaml'}
    params_file = tmp_path / 'params.yaml'
    params_file.write_text(specs_to_yaml('params_under_test', SPECS, values))
    arguments = ['--ros-args', '--params-file', str(params_file), '-p', 'deadline:=1']
    with node_with_arguments(arguments, ros_domain_id) as node:
        table = declare_parameters(node, SPECS, validators=[radii_ordered])
        expected = {spec.name: spec.default for spec in SPECS}
        expected.update(values)
        expected['deadline'] = 1.0  # -p comes after the file and wins; integer -> float
        assert table.values == expected


def test_generated_yaml_nests_dotted_names_once():
    document = yaml.safe_load(specs_to_yaml('collision_node', SPECS))
    parameters = document['collision_node']['ros__parameters']
    assert parameters['solver'] == {'substeps': 4, 'integrator': 'rk4'}
    assert parameters['deadline'] == DEADLINE.default
    assert len(parameters) == len(SPECS) - 1  # two solver.* entries share one key


def test_markdown_table_has_one_row_per_parameter():
    lines = specs_to_markdown(SPECS).strip().splitlines()
    assert len(lines) == 2 + len(SPECS)
    assert all(f'`{spec.name}`' in lines[2 + index] for index, spec in enumerate(SPECS))


@pytest.mark.parametrize('specs, match', [
    ((DEADLINE, DEADLINE), 'twice'),
    ((ParameterSpec('x', 5.0, 'x', maximum=1.0),), 'default value 5.0 is out of range'),
    ((ParameterSpec('x', [], 'x'),), 'must not be empty'),
    ((ParameterSpec('x', None, 'x'),), 'unsupported type'),
    ((ParameterSpec('x', 1.0, ''),), 'no description'),
])
def test_bad_spec_tables_are_refused(specs, match):
    with pytest.raises(ParameterError, match=match):
        validate_specs(specs)


def test_refusal_through_the_parameter_service(ros):
    """What ``ros2 param set`` does: the service answers with the reason, the node lives on."""
    node, table, _ = make_table(ros, name='served')
    client_node = ros.node('param_client')
    client = AsyncParameterClient(client_node, 'served')
    assert client.wait_for_services(timeout_sec=10.0)

    def call(future):
        assert ros.spin_until(future.done, timeout_sec=10.0)
        return future.result()

    refused = call(client.set_parameters([Parameter('deadline', value=50.0)]))
    assert not refused.results[0].successful
    assert 'out of range' in refused.results[0].reason
    refused = call(client.set_parameters([Parameter('min_radius', value=0.9)]))
    assert 'must be smaller than max_radius' in refused.results[0].reason
    refused = call(client.set_parameters([Parameter('gravity', value=[0.0, 0.0, 200.0])]))
    assert 'out of range' in refused.results[0].reason
    accepted = call(client.set_parameters([Parameter('gravity', value=[1.0, 0.0, -9.0])]))
    assert accepted.results[0].successful
    assert table['gravity'] == [1.0, 0.0, -9.0]
    accepted = call(client.set_parameters([Parameter('deadline', value=3)]))
    assert accepted.results[0].successful
    values = call(client.get_parameters(['deadline', 'min_radius']))
    assert [v.double_value for v in values.values] == [3.0, 0.01]
    assert table['deadline'] == 3.0
