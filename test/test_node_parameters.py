"""The one parameter idiom of every node: tables, start-up refusal, one-line errors."""

import os
import shutil
import subprocess
import sys

import pytest
from rclpy.parameter import Parameter
import yaml

from watercraft_msgs_py.params import ALLOW_RUNTIME_CHANGES
from watercraft_msgs_py.params import check_arguments
from watercraft_msgs_py.params import check_params_files
from watercraft_msgs_py.params import GUARDED
from watercraft_msgs_py.params import node_pattern_matches
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import ParameterError
from watercraft_msgs_py.params import STARTUP
from watercraft_vision.tools.node_table import load_node_class
from watercraft_vision.tools.node_table import NODES

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(REPO, 'config', 'watercraft.yaml')


def table(name):
    return load_node_class(name).PARAMETERS


@pytest.mark.parametrize('name', sorted(NODES))
def test_every_node_has_a_table_matching_the_shipped_config(name):
    params = table(name)
    assert params.node == name
    config = yaml.safe_load(open(CONFIG))
    assert config[f'/**/{name}']['ros__parameters'] == params.defaults()
    for spec in params.params:
        assert spec.description, spec.name
        if spec.kind in (int, float):
            descriptor = spec.descriptor(read_only=True)
            assert descriptor.floating_point_range or descriptor.integer_range
    guarded = any(p.change == GUARDED for p in params.params)
    assert (ALLOW_RUNTIME_CHANGES in params.by_name) == guarded
    if guarded:
        assert params.by_name[ALLOW_RUNTIME_CHANGES].change == STARTUP


def test_ports_baud_and_files_are_read_only():
    for name in ('heading_node', 'thrust_node', 'safety_node'):
        for spec in table(name).params:
            if spec.name in ('port', 'baud', 'relay_port', 'calibration_file'):
                assert spec.change == STARTUP, (name, spec.name)


def test_a_param_refuses_wrong_types_and_ranges_and_says_what_it_expects():
    spec = Param('cmd_timeout_s', 0.5, 'timeout', low=0.0, high=10.0, low_open=True)
    assert spec.validate(2) == 2.0 and isinstance(spec.validate(2), float)
    for bad in ('fast', -1.0, 0.0, 11.0, float('nan'), True):
        with pytest.raises(ValueError, match=r'expected float in \(0, 10\]'):
            spec.validate(bad)
    count = Param('bins', 0, 'bins', low=0, high=4096)
    with pytest.raises(ValueError, match=r"expected integer in \[0, 4096\], got 'x'"):
        count.validate('x')
    with pytest.raises(ValueError):
        count.validate(1.0)
    with pytest.raises(ValueError, match='a range'):
        Param('unbounded', 1.0, 'no range')
    with pytest.raises(ValueError):
        Param('bad_default', 5, 'out of its own range', low=0, high=1)


@pytest.mark.parametrize('node, name, value, expected', [
    ('thrust_node', 'cmd_timeout_s', 'fast', 'float in (0, 10]'),
    ('thrust_node', 'cmd_timeout_s', -1.0, 'float in (0, 10]'),
    ('thrust_node', 'max_surge_speed', 0.0, 'float in (0, 20]'),
    ('thrust_node', 'baud', 'abc', 'integer in [50, 4000000]'),
    ('obstacle_node', 'bins', 'x', 'integer in [0, 4096]'),
    ('psi_node', 'wavelength_nm', 'blue', 'float in [0, 695]'),
    ('safety_node', 'heartbeat_timeout_s', -1.0, 'float in (0, 60]'),
    ('heading_node', 'heading_reference', 'grid', 'magnetic or true'),
])
def test_a_bad_start_up_value_refuses_the_node_in_process(ros_context, node, name, value,
                                                          expected):
    cls = load_node_class(node)
    overrides = [Parameter(name, value=value)]
    if node in ('thrust_node', 'heading_node'):
        overrides.append(Parameter('port', value='/nonexistent/tty'))
    with pytest.raises(ParameterError) as raised:
        cls(context=ros_context, parameter_overrides=overrides)
    text = str(raised.value)
    assert '\n' not in text
    assert node in text and name in text and expected in text and repr(value) in text


def test_descriptors_are_read_only_by_change_class_and_opt_in(ros_context):
    cls = load_node_class('obstacle_node')
    for allow in (False, True):
        node = cls(context=ros_context,
                   parameter_overrides=[Parameter(ALLOW_RUNTIME_CHANGES, value=allow)])
        try:
            assert node.describe_parameter('frame_buffer').read_only
            assert node.describe_parameter(ALLOW_RUNTIME_CHANGES).read_only
            height = node.describe_parameter('camera_height_m')
            assert height.read_only is not allow
            assert height.floating_point_range[0].to_value == 100.0
            assert node.describe_parameter('bins').integer_range[0].to_value == 4096
        finally:
            node.destroy_node()


def test_cross_parameter_check_refuses_at_start_up(ros_context):
    cls = load_node_class('obstacle_node')
    with pytest.raises(ParameterError, match='persistence_k'):
        cls(context=ros_context, parameter_overrides=[Parameter('persistence_k', value=4)])


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_params_files_are_checked_before_rclpy_init(tmp_path):
    tables = [table('thrust_node'), table('psi_node')]
    check_params_files([CONFIG], tables, '/watercraft')
    with pytest.raises(ParameterError, match=r'params file .*missing.yaml: no such file'):
        check_params_files([str(tmp_path / 'missing.yaml')], tables)
    bad = write(tmp_path, 'bad.yaml', '/**/thrust_node:\n  ros__parameters:\n    baud: [1\n')
    with pytest.raises(ParameterError, match=r'bad.yaml line \d+: not valid YAML'):
        check_params_files([bad], tables)
    flat = write(tmp_path, 'flat.yaml', 'baud: 9600\n')
    with pytest.raises(ParameterError, match='no ros__parameters'):
        check_params_files([flat], tables)
    typed = write(tmp_path, 'typed.yaml',
                  '/**/psi_node:\n  ros__parameters:\n    wavelength_nm: "blue"\n')
    with pytest.raises(ParameterError) as raised:
        check_params_files([CONFIG, typed], tables, '/watercraft')
    text = str(raised.value)
    assert text.startswith(f'{typed} [/**/psi_node]: psi_node: parameter wavelength_nm')
    assert 'expected float in [0, 695]' in text
    # A later file that corrects the value wins, as in rcl.
    fixed = write(tmp_path, 'fixed.yaml',
                  '/**/psi_node:\n  ros__parameters:\n    wavelength_nm: 500.0\n')
    check_params_files([typed, fixed], tables, '/watercraft')


def test_overrides_are_checked_and_named(tmp_path):
    tables = [table('thrust_node')]
    with pytest.raises(ParameterError, match=r'^-p baud:=abc: thrust_node: parameter baud'):
        check_arguments(['x', '--ros-args', '-p', 'baud:=abc'], tables)
    # an integer for a float, and a node-specific override for another node, are fine
    check_arguments(['x', '--ros-args', '-p', 'cmd_timeout_s:=1', '-p', 'psi_node:baud:=x'],
                    tables)
    with pytest.raises(ParameterError, match='no value'):
        check_arguments(['x', '--ros-args', '-p', 'baud:='], tables)
    zero = write(tmp_path, 'zero.yaml',
                 '/**:\n  ros__parameters:\n    max_surge_speed: 0\n')
    with pytest.raises(ParameterError, match=r'zero.yaml \[/\*\*\]: .*max_surge_speed'):
        check_params_files([zero], tables)


def test_precedence_is_rcl_s_a_node_section_beats_a_plain_override():
    # rcl applies one entry per node pattern in the order each first appears, and a plain
    # -p joins the '/**' entry: the shipped file's '/**' comes before its node sections, so
    # they win over -p (as the README says), and the -p value is never used.
    tables = [table('thrust_node')]
    check_arguments(['x', '--ros-args', '--params-file', CONFIG, '-p', 'max_surge_speed:=0'],
                    tables, '/watercraft')
    with pytest.raises(ParameterError, match='max_surge_speed'):
        check_arguments(['x', '--ros-args', '-p', 'max_surge_speed:=0'], tables, '/watercraft')


def test_node_patterns_match_as_rcl_does():
    assert node_pattern_matches('/**', '/watercraft/psi_node')
    assert node_pattern_matches('/**/psi_node', '/watercraft/psi_node')
    assert node_pattern_matches('/**/psi_node', '/psi_node')
    assert node_pattern_matches('/watercraft/*', '/watercraft/psi_node')
    assert not node_pattern_matches('/**/psi_node', '/watercraft/horizon_node')
    assert not node_pattern_matches('/boat1/psi_node', '/watercraft/psi_node')


def console(name):
    exe = shutil.which(name, path=os.path.dirname(sys.executable))
    assert exe, f'the {name} console script is not installed in this environment'
    return exe


def run_refused(argv, timeout_s=60.0):
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    return proc.returncode, lines, proc.stdout


@pytest.mark.graph
def test_console_script_refuses_a_wrong_override_with_one_line():
    status, lines, _ = run_refused([console('thrust_node'), '--ros-args', '-p', 'baud:=abc'])
    assert status == 2
    assert len(lines) == 1, lines
    assert lines[0] == ('thrust_node: error: -p baud:=abc: thrust_node: parameter baud: '
                        "expected integer in [50, 4000000], got 'abc'")


@pytest.mark.graph
def test_console_script_refuses_a_malformed_params_file_with_one_line(tmp_path):
    bad = write(tmp_path, 'bad.yaml', '/**/psi_node:\n  ros__parameters:\n    x: [1\n')
    status, lines, _ = run_refused([console('psi_node'), '--ros-args', '--params-file', bad])
    assert status == 2
    assert len(lines) == 1, lines
    assert lines[0].startswith(f'psi_node: error: params file {bad} line ')


@pytest.mark.graph
def test_watercraft_run_refuses_a_wrong_type_in_a_params_file(tmp_path):
    typed = write(tmp_path, 'typed.yaml',
                  '/**/psi_node:\n  ros__parameters:\n    wavelength_nm: "blue"\n')
    status, lines, out = run_refused([console('watercraft'), 'run', '--sim', 'psi_node',
                                      '--params-file', typed])
    assert status == 2
    assert len(lines) == 1, lines
    assert 'wavelength_nm' in lines[0] and typed in lines[0]
    assert 'expected float in [0, 695]' in lines[0]
    assert out == ''     # refused before the simulators were started


@pytest.mark.graph
def test_watercraft_replay_refuses_a_bad_params_file_before_starting_nodes(tmp_path):
    bag = os.path.join(REPO, 'bags', 'calm_clear')
    if not os.path.isdir(bag):
        pytest.skip('bags/calm_clear is not in this checkout')
    typed = write(tmp_path, 'typed.yaml',
                  '/**/obstacle_node:\n  ros__parameters:\n    bins: "x"\n')
    out_dir = tmp_path / 'replay_out'
    status, lines, _ = run_refused([console('watercraft'), 'replay', bag, '--out', str(out_dir),
                                    '--params-file', typed])
    assert status == 2
    assert len(lines) == 1, lines
    assert 'bins' in lines[0] and typed in lines[0] and 'expected integer' in lines[0]
    assert not out_dir.exists()
