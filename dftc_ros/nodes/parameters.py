"""Declare a node's parameters from one spec table, validate every change, apply side effects.

A node lists its parameters once as :class:`ParameterSpec` rows (name, default, description,
unit, range, read-only, choices) and calls :func:`declare_parameters`. That:

* declares each parameter with a ``ParameterDescriptor`` carrying the description (with the
  unit), the range as ``FloatingPointRange``/``IntegerRange`` (so ``ros2 param describe`` and
  rqt show it, and Jazzy's rclpy enforces it), ``read_only`` and ``additional_constraints``;
* takes the start value from the parameter overrides (``--ros-args -p name:=value`` or
  ``--params-file``) when given, checks it like any later change and turns an integer given
  for a float parameter (``deadline: 1`` in YAML) into a float instead of failing;
* registers three callbacks: *pre-set* (integer -> float for float parameters, so
  ``ros2 param set NODE deadline 1`` works), *on-set* (the spec's own checks, then the
  cross-field validators on the proposed full set of values; a refusal returns
  ``SetParametersResult(successful=False, reason=...)``, the node keeps running with its old
  values) and *post-set* (updates the table's snapshot, then calls ``on_change`` for side
  effects).

What Jazzy's rclpy does by itself (checked): a value outside the descriptor range is refused
with ``'Parameter deadline out of range Min: 1e-06, Max: 10.0, value: 20.0'``; NaN fails the
range test too; a wrong type is refused with ``"Wrong parameter type, expected 'Type.DOUBLE'
got 'Type.INTEGER'"``; read-only parameters refuse every set. At *declare* time the same
failures raise exceptions, which is why start values are checked here first, with messages
that say where the value came from. Floats without a range are not checked by rclpy at all, so
the on-set callback refuses non-finite values itself.
"""

from dataclasses import dataclass
import math
from numbers import Integral, Real
import re
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from dftc_ros.core.errors import DftcError
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

#: A cross-field validator gets the proposed values of all spec parameters and returns None
#: when they are consistent, or the reason why not.
Validator = Callable[[Mapping[str, Any]], Optional[str]]
#: A side-effect callback gets the changed values and the full set of values after a change.
ChangeCallback = Callable[[Mapping[str, Any], Mapping[str, Any]], None]

_TYPES = {
    bool: Parameter.Type.BOOL,
    int: Parameter.Type.INTEGER,
    float: Parameter.Type.DOUBLE,
    str: Parameter.Type.STRING,
}
_ARRAY_TYPES = {
    bool: Parameter.Type.BOOL_ARRAY,
    int: Parameter.Type.INTEGER_ARRAY,
    float: Parameter.Type.DOUBLE_ARRAY,
    str: Parameter.Type.STRING_ARRAY,
}


class ParameterError(DftcError):
    """A parameter value or spec is invalid: names the node, parameter, value and the rule."""

    def __init__(self, node: str, name: str, problem: str, value: Any = None,
                 expected: str = ''):
        self.node = node
        self.name = name
        self.problem = problem
        self.value = value
        self.expected = expected
        message = f'{node}: parameter {name!r}: {problem}'
        if value is not None:
            message += f' (got {value!r})'
        if expected:
            message += f'; expected {expected}'
        super().__init__(message)


@dataclass(frozen=True)
class ParameterSpec:
    """One row of a node's parameter table.

    Attributes:
        name: parameter name (``a.b`` for nested YAML keys).
        default: default value; its Python type fixes the parameter type (bool, int, float,
            str, or a non-empty list or tuple of one of these: rclpy cannot type an empty list,
            so array parameters never accept one).
        description: one sentence, what the parameter does.
        unit: SI unit symbol (``'s'``, ``'m'``, ``'Pa'``); ``''`` for dimensionless.
        minimum: inclusive lower bound for numbers (per element for arrays), or None.
        maximum: inclusive upper bound, or None.
        read_only: only settable at start-up (overrides / params file).
        choices: for strings (per element for string arrays), the allowed values.
        constraints: extra human-readable rule shown in the descriptor (cross-field rules).
        allow_non_finite: accept NaN/inf for float parameters without a range.

    """

    name: str
    default: Any
    description: str
    unit: str = ''
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    read_only: bool = False
    choices: Optional[Tuple[str, ...]] = None
    constraints: str = ''
    allow_non_finite: bool = False

    @property
    def is_array(self) -> bool:
        """Return whether the parameter holds a list."""
        return isinstance(self.default, (list, tuple))

    @property
    def scalar_type(self) -> type:
        """Return the Python type of the value (of each element for arrays)."""
        if self.is_array:
            return type(self.default[0]) if self.default else type(None)
        return type(self.default)

    @property
    def parameter_type(self) -> Parameter.Type:
        """Return the rclpy parameter type."""
        table = _ARRAY_TYPES if self.is_array else _TYPES
        return table[self.scalar_type]

    def range_text(self) -> str:
        """Return the allowed values as text, for example ``1e-06 .. 10 s``."""
        unit = f' {self.unit}' if self.unit else ''
        if self.choices:
            return 'one of ' + ', '.join(repr(choice) for choice in self.choices)
        if self.minimum is not None and self.maximum is not None:
            return f'{self.minimum:g} .. {self.maximum:g}{unit}'
        if self.minimum is not None:
            return f'>= {self.minimum:g}{unit}'
        if self.maximum is not None:
            return f'<= {self.maximum:g}{unit}'
        return ''

    def descriptor(self) -> ParameterDescriptor:
        """Return the ``ParameterDescriptor`` declared for this spec."""
        unit = f' [{self.unit}]' if self.unit else ''
        rules = [text for text in (self.range_text(), self.constraints) if text]
        descriptor = ParameterDescriptor(
            name=self.name,
            type=self.parameter_type.value,
            description=self.description + unit,
            additional_constraints='; '.join(rules),
            read_only=self.read_only)
        if not self.is_array and self.scalar_type in (int, float) and (
                self.minimum is not None or self.maximum is not None):
            if self.scalar_type is float:
                low = -math.inf if self.minimum is None else float(self.minimum)
                high = math.inf if self.maximum is None else float(self.maximum)
                low = max(low, -1.7976931348623157e308)
                high = min(high, 1.7976931348623157e308)
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=low, to_value=high, step=0.0)]
            else:
                low = -2 ** 63 if self.minimum is None else int(self.minimum)
                high = 2 ** 63 - 1 if self.maximum is None else int(self.maximum)
                descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=0)]
        return descriptor

    def coerce(self, value: Any) -> Any:
        """Return ``value`` converted to this spec's type where that loses nothing.

        Integers become floats for float parameters (elementwise for arrays); tuples,
        ``array.array`` (what rclpy hands over for arrays set through the parameter service)
        and numpy arrays become lists. Anything else is returned unchanged for :meth:`check`
        to judge.
        """
        if self.is_array:
            if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
                items = list(value.tolist() if hasattr(value, 'tolist') else value)
                if self.scalar_type is float:
                    items = [float(item) if isinstance(item, Integral)
                             and not isinstance(item, bool) else item for item in items]
                return items
            return value
        if (self.scalar_type is float and isinstance(value, Integral)
                and not isinstance(value, bool)):
            return float(value)
        return value

    def check(self, value: Any) -> Optional[str]:
        """Return None if ``value`` is allowed, else the reason (without the parameter name)."""
        if self.is_array:
            if isinstance(value, (str, bytes)) or not hasattr(value, '__len__'):
                return f'must be a list of {self.scalar_type.__name__}'
            items = list(value.tolist() if hasattr(value, 'tolist') else value)
        else:
            items = [value]
        if self.is_array and not items:
            return 'must not be an empty list (rclpy cannot type an empty list)'
        for index, item in enumerate(items):
            where = f'element {index} ' if self.is_array else ''
            if not _is_type(item, self.scalar_type):
                return (f'{where}has type {type(item).__name__}, '
                        f'expected {self.scalar_type.__name__}')
            if self.scalar_type is float and not self.allow_non_finite and not math.isfinite(
                    item):
                return f'{where}value {item!r} is not finite'
            if self.scalar_type in (int, float):
                if self.minimum is not None and not item >= self.minimum:
                    return f'{where}value {item!r} is out of range {self.range_text()}'
                if self.maximum is not None and not item <= self.maximum:
                    return f'{where}value {item!r} is out of range {self.range_text()}'
            if self.choices is not None and item not in self.choices:
                return f'{where}value {item!r} is not {self.range_text()}'
        return None


def _is_type(value: Any, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return isinstance(value, Integral) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, Real) and not isinstance(value, (bool, Integral))
    return isinstance(value, kind)


#: The collision query's time budget (issue 6): positive, finite, at most 10 s.
DEADLINE = ParameterSpec(
    name='deadline', default=0.005,
    description='Time budget of one whole collision query (sphere update, broad phase, '
                'traversal and penalty response); when it runs out, untested sphere pairs '
                'count as colliding',
    unit='s', minimum=1e-6, maximum=10.0)


#: Parameters both nodes declare, with the same meaning.
SCENE = ParameterSpec(
    'scene', 'default',
    'Scene file (.yaml path) or the name of a shipped scene in config/', read_only=True)
CACHE_DIR = ParameterSpec(
    'cache_dir', '',
    "Root of the prepared-object cache ('' = $DFTC_CACHE_DIR or ~/.cache/dftc_ros)",
    read_only=True)
DIAGNOSTICS_PERIOD = ParameterSpec(
    'diagnostics_period', 0.5, 'Wall-clock time between two /diagnostics messages',
    unit='s', minimum=0.01, maximum=3600.0)


def validate_specs(specs: Sequence[ParameterSpec], node_name: str = '<specs>') -> None:
    """Check a spec table itself: unique names, supported types, defaults allowed.

    Raises:
        ParameterError: naming the first bad row.

    """
    seen = set()
    for spec in specs:
        if spec.name in seen:
            raise ParameterError(node_name, spec.name, 'declared twice in the spec table')
        seen.add(spec.name)
        if spec.is_array and not spec.default:
            raise ParameterError(node_name, spec.name, 'array default must not be empty')
        if spec.scalar_type not in _TYPES:
            raise ParameterError(node_name, spec.name, 'unsupported type',
                                 spec.scalar_type.__name__, 'bool, int, float or str')
        if not spec.description:
            raise ParameterError(node_name, spec.name, 'has no description')
        reason = spec.check(spec.coerce(spec.default))
        if reason:
            raise ParameterError(node_name, spec.name, f'default {reason}')


class ParameterTable:
    """The declared parameters of one node, their current values and their callbacks.

    Create it with :func:`declare_parameters`. Reading ``table['deadline']`` or
    ``table.values`` is a plain dict access (no rclpy call), safe from any callback.
    """

    def __init__(self, node: Node, specs: Sequence[ParameterSpec],
                 validators: Sequence[Validator] = (),
                 on_change: Optional[ChangeCallback] = None):
        validate_specs(specs, node.get_name())
        self._node = node
        self._specs: Dict[str, ParameterSpec] = {spec.name: spec for spec in specs}
        self._validators = list(validators)
        self._on_change = on_change
        self._values: Dict[str, Any] = {}

    @property
    def specs(self) -> Mapping[str, ParameterSpec]:
        """Return the spec rows by name."""
        return dict(self._specs)

    @property
    def values(self) -> Dict[str, Any]:
        """Return a copy of the current values, by name."""
        return dict(self._values)

    def __getitem__(self, name: str) -> Any:
        """Return the current value of parameter ``name``."""
        return self._values[name]

    def _declare(self) -> None:
        node_name = self._node.get_name()
        overrides = getattr(self._node, '_parameter_overrides', None)
        values = {}
        for spec in self._specs.values():
            value = spec.coerce(spec.default)
            if overrides is not None and spec.name in overrides:
                given = overrides[spec.name].value
                value = spec.coerce(given)
                reason = spec.check(value)
                if reason:
                    raise ParameterError(
                        node_name, spec.name,
                        f'start value from the parameter overrides {reason}', given,
                        spec.range_text() or spec.scalar_type.__name__)
            values[spec.name] = value
        reason = self._cross_check(values)
        if reason:
            raise _cross_field_error(node_name, self._specs, reason)
        for spec in self._specs.values():
            self._node.declare_parameter(spec.name, values[spec.name], spec.descriptor(),
                                         ignore_override=overrides is not None)
        self._values = {name: spec.coerce(self._node.get_parameter(name).value)
                        for name, spec in self._specs.items()}
        # rclpy concatenates what every pre-set callback returns: with two tables on one
        # node (the collision node's start-up and query tables) each would hand back every
        # parameter, unconverted by the other, and rclpy would then refuse the duplicate
        # integer. So one callback per node converts for all of the node's tables.
        tables = getattr(self._node, '_dftc_parameter_tables', None)
        if tables is None:
            tables = []
            self._node._dftc_parameter_tables = tables
            if hasattr(self._node, 'add_pre_set_parameters_callback'):
                self._node.add_pre_set_parameters_callback(
                    lambda parameters: [_convert(tables, p) for p in parameters])
        tables.append(self)
        self._node.add_on_set_parameters_callback(self._on_set)
        self._node.add_post_set_parameters_callback(self._post_set)

    def _cross_check(self, values: Mapping[str, Any]) -> Optional[str]:
        for validator in self._validators:
            reason = validator(values)
            if reason:
                return reason
        return None

    def _pre_set(self, parameters: List[Parameter]) -> List[Parameter]:
        """Turn integers given for float parameters into floats (before rclpy's type check)."""
        return [_convert([self], parameter) for parameter in parameters]

    def _on_set(self, parameters: List[Parameter]) -> SetParametersResult:
        """Refuse a change that breaks a spec or a cross-field rule; never raise."""
        if not self._values:  # still declaring: the values were checked in _declare
            return SetParametersResult(successful=True)
        proposed = dict(self._values)
        for parameter in parameters:
            spec = self._specs.get(parameter.name)
            if spec is None:
                continue  # not ours (use_sim_time, qos_overrides.*): leave it to its owner
            value = spec.coerce(parameter.value)
            reason = spec.check(value)
            if reason:
                return SetParametersResult(
                    successful=False,
                    reason=f'parameter {spec.name!r}: {reason}')
            proposed[spec.name] = value
        try:
            reason = self._cross_check(proposed)
        except Exception as error:  # a validator bug must not take the node down
            reason = f'validator failed: {type(error).__name__}: {error}'
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, parameters: List[Parameter]) -> None:
        """Record the accepted values, then run the side effects."""
        changed = {parameter.name: self._specs[parameter.name].coerce(parameter.value)
                   for parameter in parameters if parameter.name in self._specs}
        if not changed or not self._values:
            return
        self._values.update(changed)
        if self._on_change is not None:
            self._on_change(dict(changed), dict(self._values))


def _cross_field_error(node_name: str, specs: Mapping[str, ParameterSpec],
                       reason: str) -> ParameterError:
    """Return the start-up error of a refused cross-field rule, naming the offending parameter.

    A validator's reason starts with ``parameter 'name'`` when it knows which one is wrong;
    otherwise every parameter of the table is named.
    """
    found = re.match(r"parameter '([^']+)'[:,]? *(.*)$", reason, re.DOTALL)
    if found and found.group(1) in specs:
        return ParameterError(node_name, found.group(1), found.group(2))
    return ParameterError(node_name, ', '.join(specs), reason)


def _convert(tables: Sequence[ParameterTable], parameter: Parameter) -> Parameter:
    """Return ``parameter`` with an integer turned into a float where a table wants a float."""
    for table in tables:
        spec = table._specs.get(parameter.name)
        if spec is not None and spec.scalar_type is float and parameter.type_ in (
                Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY):
            return Parameter(parameter.name, spec.parameter_type, spec.coerce(parameter.value))
    return parameter


def declare_parameters(node: Node, specs: Sequence[ParameterSpec],
                       validators: Sequence[Validator] = (),
                       on_change: Optional[ChangeCallback] = None) -> ParameterTable:
    """Declare every parameter of ``specs`` on ``node`` and install the callbacks.

    Args:
        node: the node; its parameter overrides give the start values.
        specs: the node's parameter table.
        validators: cross-field rules, each ``f(values) -> None or reason``; called with the
            proposed values of all spec parameters on every change and once at start-up.
        on_change: side effects, ``f(changed, values)``, called after a change was accepted
            (not for the start values).

    Returns:
        The table holding the current values.

    Raises:
        ParameterError: if the spec table is invalid, or a start value (default or
            override) breaks a spec or a cross-field rule.

    """
    table = ParameterTable(node, specs, validators, on_change)
    table._declare()
    return table


def specs_to_yaml(node_name: str, specs: Sequence[ParameterSpec],
                  values: Optional[Mapping[str, Any]] = None) -> str:
    """Return a ``--params-file`` YAML for ``node_name`` with each parameter documented.

    Dotted names become nested keys (``a.b`` and ``a.c`` share one ``a:`` block, in the order
    of first appearance). ``values`` overrides the defaults written.
    """
    import yaml

    values = dict(values or {})
    # Group specs under their key paths, keeping first-appearance order.
    tree: Dict[str, Any] = {}
    for spec in specs:
        node = tree
        parts = spec.name.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if isinstance(node, ParameterSpec):
                raise ParameterError(node_name, spec.name, 'name nests under a parameter')
        node[parts[-1]] = spec
    lines = [f'{node_name}:', '  ros__parameters:']
    pending = [(key, item, 2) for key, item in reversed(list(tree.items()))]
    while pending:
        key, item, depth = pending.pop()
        indent = '  ' * depth
        if isinstance(item, dict):
            lines.append(f'{indent}{key}:')
            pending.extend((child, sub, depth + 1) for child, sub in reversed(list(item.items())))
            continue
        spec = item
        rule = spec.range_text()
        unit = f' [{spec.unit}]' if spec.unit else ''
        comment = f'{indent}# {spec.description}{unit}' + (f'; {rule}' if rule else '')
        if spec.read_only:
            comment += ' (read-only)'
        lines.append(comment)
        value = values.get(spec.name, spec.coerce(spec.default))
        text = yaml.safe_dump(value, default_flow_style=True).strip()
        if text.endswith('...'):
            text = text[:-3].strip()
        lines.append(f'{indent}{key}: {text}')
    return '\n'.join(lines) + '\n'


def specs_to_markdown(specs: Sequence[ParameterSpec]) -> str:
    """Return a markdown table (name, type, default, unit, range, description) for docs."""
    rows = ['| name | type | default | unit | allowed | description |',
            '|---|---|---|---|---|---|']
    for spec in specs:
        kind = spec.scalar_type.__name__ + ('[]' if spec.is_array else '')
        allowed = spec.range_text() + (' (read-only)' if spec.read_only else '')
        rows.append(f'| `{spec.name}` | {kind} | `{spec.coerce(spec.default)!r}` | '
                    f'{spec.unit or "-"} | {allowed or "-"} | {spec.description} |')
    return '\n'.join(rows) + '\n'
