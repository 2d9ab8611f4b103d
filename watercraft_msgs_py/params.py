"""Declared, validated parameters: the one idiom every watercraft node follows.

A node lists its parameters once, as a ``NodeParameters`` table of ``Param`` specs (name,
default, description, type, range, when a change may take effect).  From that table:

- ``declare`` gives every parameter a ``ParameterDescriptor`` (description, type,
  ``FloatingPointRange`` / ``IntegerRange``, ``read_only``), validates the start-up values
  and refuses a bad one with a ``ParameterError`` of one line (the node does not start);
- one validate-then-commit callback handles ``ros2 param set``: a batch of changes is
  checked whole (types, ranges, the node's own cross-checks and its ``apply`` hook) and then
  committed whole, or refused whole with the reason;
- ``check_arguments`` / ``check_params_files`` run the same checks on the command line and
  the params files before ``rclpy.init``, so the one line can name the file or the override.

When a change may take effect (``Param.change``):

``STARTUP``
    Read only: ports, baud rates, files, QoS-affecting options, timer periods, buffer
    sizes, anything built once at start.
``GUARDED``
    Changes what the boat sees or does (heights, wavelengths, thresholds, speeds,
    timeouts): read only unless the node was started with ``allow_runtime_changes: true``
    (itself read only), so a stray ``ros2 param set`` cannot change a boat under way.
``LIVE``
    Only diagnostics or the operator's picture: may change any time.

A wrong type or an out-of-range value is refused at start-up, never replaced by a default:
a boat that runs with a value nobody chose is worse than one that does not start.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any
from typing import Callable
from typing import Optional

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

STARTUP = 'startup'
GUARDED = 'guarded'
LIVE = 'live'
ALLOW_RUNTIME_CHANGES = 'allow_runtime_changes'

_KINDS = {bool: 'bool', int: 'integer', float: 'float', str: 'string'}
_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


class ParameterError(ValueError):
    """A parameter value a node refuses; ``str()`` is the one line to show."""

    def __init__(self, message, node=None, name=None, source=None):
        super().__init__(message)
        self.node, self.name, self.source = node, name, source

    def at(self, source):
        """The same error with ``source`` (a file or an override) in front."""
        if not source:
            return self
        return ParameterError(f'{source}: {self}', self.node, self.name, source)


def _number_text(value):
    return f'{value:g}' if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class Param:
    """One parameter: its default (whose type is the parameter's), meaning and limits.

    ``low`` / ``high`` bound a number inclusively (``low_open`` refuses ``low`` itself, for
    a period or a speed that must be positive); ``choices`` lists a string's values;
    ``check`` is a further test that returns the value to use (normalised) or raises
    ``ValueError``; ``bool_as_text`` takes a bool for a string (``-p reference:=true``
    arrives as a bool).
    """

    name: str
    default: Any
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    choices: tuple = ()
    check: Optional[Callable[[Any], Any]] = None
    change: str = GUARDED
    bool_as_text: bool = False

    def __post_init__(self):
        kind = type(self.default)
        if kind not in _KINDS:
            raise TypeError(f'{self.name}: default of unsupported type {kind.__name__}')
        if kind in (int, float) and (self.low is None or self.high is None):
            raise ValueError(f'{self.name}: a number needs a range (low and high)')
        if self.change not in (STARTUP, GUARDED, LIVE):
            raise ValueError(f'{self.name}: change must be startup, guarded or live')
        self.validate(self.default)

    @property
    def kind(self):
        return type(self.default)

    def expected(self):
        """What the parameter takes, in words (``float in (0, 10]``)."""
        text = _KINDS[self.kind]
        if self.kind in (int, float):
            low = _number_text(self.kind(self.low))
            high = _number_text(self.kind(self.high))
            text += f' in {"(" if self.low_open else "["}{low}, {high}]'
        elif self.choices:
            text += ' ' + ' | '.join(self.choices)
        return text

    def coerce(self, value):
        """The value as the parameter's type, where the conversion loses nothing."""
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if self.kind is str and self.bool_as_text and isinstance(value, bool):
            return 'true' if value else 'false'
        return value

    def validate(self, value):
        """Return the value to use, or raise ``ValueError`` saying what is expected."""
        wrong = ValueError(f'expected {self.expected()}, got {value!r}')
        value = self.coerce(value)
        if self.kind is bool:
            if not isinstance(value, bool):
                raise wrong
        elif self.kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise wrong
        elif self.kind is float:
            if isinstance(value, bool) or not isinstance(value, float):
                raise wrong
        elif not isinstance(value, str):
            raise wrong
        if self.kind in (int, float):
            if not math.isfinite(value) or value > self.high or value < self.low or (
                    self.low_open and value == self.low):
                raise wrong
        if self.choices and value not in self.choices:
            raise wrong
        if self.check is not None:
            try:
                value = self.check(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f'{exc} (expected {self.expected()})') from None
        return value

    def descriptor(self, read_only):
        """The ``ParameterDescriptor`` that ``ros2 param describe`` shows."""
        descriptor = ParameterDescriptor(
            description=self.description, type=_TYPES[self.kind], read_only=read_only)
        if self.choices:
            descriptor.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if self.kind is float:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.low), to_value=float(self.high), step=0.0)]
        elif self.kind is int:
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.low), to_value=int(self.high), step=0)]
        return descriptor


def _allow_runtime_changes():
    return Param(ALLOW_RUNTIME_CHANGES, False,
                 'allow guarded parameters (what the boat sees or does) to change while '
                 'running; read only, set at start', change=STARTUP)


class NodeParameters:
    """The parameter table of one node (``node`` is its ROS name).

    ``check(values)`` is the node's cross-parameter test (``persistence_k <=
    persistence_n``); it raises ``ValueError``.  A table with a guarded parameter also has
    ``allow_runtime_changes`` (false, read only).
    """

    def __init__(self, node, params, check=None):
        params = tuple(params)
        if any(p.change == GUARDED for p in params):
            params += (_allow_runtime_changes(),)
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ValueError(f'{node}: a parameter is listed twice')
        self.node = node
        self.params = params
        self.by_name = {p.name: p for p in params}
        self.check = check
        self.check_values(self.defaults())

    def defaults(self):
        """``{name: default}`` (what config/watercraft.yaml lists)."""
        return {p.name: p.default for p in self.params}

    def check_values(self, values):
        """Run the node's cross-parameter test on a full set of values."""
        if self.check is not None:
            try:
                self.check(values)
            except ValueError as exc:
                raise ParameterError(f'{self.node}: {exc}', self.node) from None

    def validate(self, name, value):
        """The value of ``name`` to use, or a ``ParameterError`` naming node and parameter."""
        try:
            return self.by_name[name].validate(value)
        except ValueError as exc:
            raise ParameterError(f'{self.node}: parameter {name}: {exc}', self.node,
                                 name) from None

    def read_only(self, param, allow_runtime_changes):
        """Whether ``param`` is declared read only, given the node's opt-in."""
        if param.change == STARTUP:
            return True
        return param.change == GUARDED and not allow_runtime_changes

    def declare(self, node, apply=None):
        """Declare every parameter on ``node``; return the validated values (a dict).

        Raises ``ParameterError`` (one line) for a start-up value of the wrong type, out of
        range or refused by a check.  After that, changes go through one callback: each
        changed value is validated, then the node's cross-check, then ``apply(values,
        changed)`` (which builds whatever the new values need and may raise ``ValueError``
        to refuse, leaving everything as it was); only when all pass are the values
        committed to the returned dict, which the node may read at any time.
        """
        # rclpy offers no public view of the overrides (params files, -p): read them to
        # validate before declaring and to take an integer for a float, as a params file
        # written by hand often has it (``2`` for ``2.0``).  Plain attribute access: if
        # rclpy renamed it, this must fail loudly, not run on defaults.
        overrides = node._parameter_overrides
        values = {}
        allow = False
        for spec in sorted(self.params, key=lambda p: p.name != ALLOW_RUNTIME_CHANGES):
            raw = spec.default
            if spec.name in overrides:
                raw = spec.coerce(overrides[spec.name].value)
            values[spec.name] = self.validate(spec.name, raw)
            try:
                node.declare_parameter(spec.name, raw,
                                       spec.descriptor(self.read_only(spec, allow)),
                                       ignore_override=True)
            except ParameterException as exc:
                raise ParameterError(f'{self.node}: parameter {spec.name}: {exc}', self.node,
                                     spec.name) from None
            if spec.name == ALLOW_RUNTIME_CHANGES:
                allow = values[spec.name]
        self.check_values(values)

        def coerce(parameters):
            return [Parameter(p.name, value=self.by_name[p.name].coerce(p.value))
                    if p.name in self.by_name and p.type_ != Parameter.Type.NOT_SET else p
                    for p in parameters]

        def validate_then_commit(parameters):
            candidate = dict(values)
            changed = set()
            for p in parameters:
                if p.name not in self.by_name:
                    continue    # rclpy's own (use_sim_time) and anything undeclared
                try:
                    candidate[p.name] = self.by_name[p.name].validate(p.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=f'{p.name}: {exc}')
                changed.add(p.name)
            if not changed:
                return SetParametersResult(successful=True)
            try:
                if self.check is not None:
                    self.check(candidate)
                if apply is not None:
                    apply(candidate, frozenset(changed))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            values.update(candidate)
            return SetParametersResult(successful=True)

        node.add_pre_set_parameters_callback(coerce)
        node.add_on_set_parameters_callback(validate_then_commit)
        return values


# -- the command line and params files, checked before rclpy.init -------------------------

_VALUE_FLAGS = {'-e', '--enclave', '--log-level', '--log-config-file', '--log-file-name'}
_TRUE = {'y', 'Y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON'}
_FALSE = {'n', 'N', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF'}


def _rcl_scalar(text, quoted):
    """A YAML scalar typed as rcl's parser types it (quoted: string; then bool, int, double)."""
    if quoted:
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    try:
        return int(text, 0)
    except ValueError:
        pass
    special = {'.inf': math.inf, '.Inf': math.inf, '.INF': math.inf, '-.inf': -math.inf,
               '-.Inf': -math.inf, '-.INF': -math.inf, '.nan': math.nan, '.NaN': math.nan,
               '.NAN': math.nan}
    if text in special:
        return special[text]
    if '_' not in text:
        try:
            return float(text)
        except ValueError:
            pass
    return text


def _rcl_value(node):
    import yaml

    if isinstance(node, yaml.ScalarNode):
        return _rcl_scalar(node.value, node.style in ("'", '"', '|', '>'))
    if isinstance(node, yaml.SequenceNode):
        return [_rcl_value(item) for item in node.value]
    return {key.value: _rcl_value(value) for key, value in node.value}


def _flatten(mapping, prefix=''):
    for key, value in mapping.items():
        if isinstance(value, dict):
            yield from _flatten(value, f'{prefix}{key}.')
        else:
            yield f'{prefix}{key}', value


def load_params_file(path):
    """``[(node pattern, {parameter: value})]`` of a ROS 2 params file, in file order.

    Raises ``ParameterError`` of one line for a missing, unreadable or malformed file.
    """
    import yaml

    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ParameterError(f'params file {path}: no such file') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f'params file {path}: cannot read it ({exc})') from None
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ParameterError(f'params file {path}{where}: not valid YAML ({problem})') from None
    if root is None:
        return []
    data = _rcl_value(root)
    if not isinstance(data, dict):
        raise ParameterError(f'params file {path}: expected a mapping of node names')
    sections = []
    for pattern, section in data.items():
        if not isinstance(section, dict) or not isinstance(
                section.get('ros__parameters'), dict):
            raise ParameterError(f'params file {path}: section {pattern} has no '
                                 'ros__parameters mapping')
        sections.append((str(pattern), dict(_flatten(section['ros__parameters']))))
    return sections


def node_pattern_matches(pattern, full_name):
    """Whether a params-file key (``/**/psi_node``, ``/**``, ``/ns/*``) names ``full_name``."""
    want = [t for t in pattern.strip('/').split('/') if t]
    have = [t for t in full_name.strip('/').split('/') if t]

    def match(i, j):
        if i == len(want):
            return j == len(have)
        if want[i] == '**':
            return any(match(i + 1, k) for k in range(j, len(have) + 1))
        return j < len(have) and want[i] in ('*', have[j]) and match(i + 1, j + 1)

    return match(0, 0)


def _ros_arguments(argv):
    """The params files, ``-p`` overrides and remaps of a command line, in order."""
    items = []
    in_ros = False
    args = list(argv)
    i = 0
    while i < len(args):
        arg = args[i]
        nxt = args[i + 1] if i + 1 < len(args) else None
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--' and in_ros:
            in_ros = False
        elif in_ros and arg == '--params-file':
            items.append(('file', nxt))
            i += 1
        elif in_ros and arg in ('-p', '--param'):
            items.append(('param', nxt))
            i += 1
        elif in_ros and arg in ('-r', '--remap'):
            items.append(('remap', nxt))
            i += 1
        elif in_ros and arg in _VALUE_FLAGS:
            i += 1
        i += 1
    return items


def _override_value(rule):
    import yaml

    name, _, text = rule.partition(':=')
    try:
        node = yaml.compose(text)
    except yaml.YAMLError:
        node = None
    return name, (_rcl_value(node) if node is not None else text)


def check_arguments(argv, tables, namespace='/'):
    """Check the params files and ``-p`` overrides of ``argv`` against node tables.

    Each node's effective start-up values (resolved as rcl resolves them) are validated
    with the table's own checks.  Raises ``ParameterError`` of one line naming the file or
    the override, the node, the parameter and what it expects.
    """
    items = _ros_arguments(argv)
    for kind, value in items:
        if value is None or (kind in ('param', 'remap') and ':=' not in value):
            raise ParameterError(f'--ros-args: {"-p" if kind == "param" else "-r"} needs '
                                 f'NAME:=VALUE, got {value!r}')
        if kind == 'param' and not value.partition(':=')[2]:
            raise ParameterError(f'--ros-args: -p {value}: no value')
        if kind == 'remap':
            key, _, target = value.partition(':=')
            if key.split(':')[-1] == '__ns':
                namespace = target
    # rcl keeps one entry per node pattern, in the order each pattern first appears (files
    # and -p alike; a -p without a node is '/**'); a later value in an entry replaces an
    # earlier one, and the entries are applied in order, so a later entry wins.
    entries = {}
    for kind, value in items:
        if kind == 'file':
            for pattern, section in load_params_file(value):
                entry = entries.setdefault(pattern, {})
                entry.update({name: (v, f'{value} [{pattern}]') for name, v in section.items()})
        elif kind == 'param':
            name, v = _override_value(value)
            target, _, name = name.rpartition(':')
            entries.setdefault(target or '/**', {})[name] = (v, f'-p {value}')
    for table in tables:
        full_name = f'{namespace.rstrip("/")}/{table.node}'
        chosen = {}     # parameter -> (value, source)
        for pattern, entry in entries.items():
            if node_pattern_matches(pattern, full_name):
                chosen.update(entry)
        values = table.defaults()
        for name, (value, source) in chosen.items():
            if name in table.by_name:
                try:
                    values[name] = table.validate(name, value)
                except ParameterError as exc:
                    raise exc.at(source) from None
        table.check_values(values)


def check_params_files(paths, tables, namespace='/'):
    """``check_arguments`` for params files alone (the nodes run as processes of their own)."""
    argv = ['--ros-args']
    for path in paths:
        argv += ['--params-file', str(path)]
    check_arguments(argv, tables, namespace)
