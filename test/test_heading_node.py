"""heading_node end to end over a pty, with the simulated compass (in process and as a process)."""

import math
import os
import shutil
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64
import yaml

from watercraft_control.core import serial_lines
from watercraft_control.nodes.heading_node import HeadingNode
from watercraft_control.sim.compass_sim import CompassSimulator
from watercraft_control.sim.compass_sim import ConstantHeading
from watercraft_control.sim.compass_sim import Faults
from watercraft_control.sim.compass_sim import SteadyTurn
from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ERROR
from watercraft_msgs_py.diagnostics import OK
from watercraft_msgs_py.diagnostics import WARN
from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
from watercraft_msgs_py.frames import quaternion_to_yaw
from watercraft_msgs_py.frames import wrap_pi
from watercraft_msgs_py.paths import find_share_file
from watercraft_msgs_py.qos import RELIABLE_SENSOR_QOS
from watercraft_msgs_py.testing import spin_until

NODE_NAME = 'watercraft: heading_node'


class Probe:
    """Subscribes to the node's outputs."""

    def __init__(self, executor, context, namespace=''):
        self.node = rclpy.create_node('heading_probe', context=context, namespace=namespace)
        self.headings, self.imus, self.diagnostics = [], [], []
        self.node.create_subscription(Float64, topics.HEADING_DEG,
                                      lambda m: self.headings.append(m.data),
                                      RELIABLE_SENSOR_QOS)
        self.node.create_subscription(Imu, topics.COMPASS_IMU, self.imus.append,
                                      RELIABLE_SENSOR_QOS)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                      self._diagnostics, 10)
        executor.add_node(self.node)

    def _diagnostics(self, msg):
        for status in msg.status:
            if status.name == NODE_NAME:
                self.diagnostics.append(
                    (status.level[0] if isinstance(status.level, bytes) else status.level,
                     status.message, {kv.key: kv.value for kv in status.values}))


def make_node(executor, port, **params):
    overrides = [Parameter('port', value=port)]
    overrides += [Parameter(name, value=value) for name, value in params.items()]
    node = HeadingNode(context=executor.context, parameter_overrides=overrides)
    executor.add_node(node)
    return node


@pytest.fixture
def sims():
    started = []
    yield started.append
    for sim in started:
        sim.stop()


def _state(node):
    return node._reader.state


def _wrapped_step_deg(a, b):
    return abs((b - a + 180.0) % 360.0 - 180.0)


def test_20hz_at_19200_every_sentence_published_with_wrap_in_both_outputs(
        executor, tmp_path, sims):
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           profile=SteadyTurn(355.0, 20.0), sentences=('HDG',))
    sims(sim)
    node = make_node(executor, sim.port, baud=19200)
    probe = Probe(executor, executor.context)
    spin_until(executor, lambda: _state(node) == serial_lines.OPEN, 5.0, 'port open')
    sim.start()
    # 20 deg/s from 355: 1.5 s covers 355 -> 25 through north.
    spin_until(executor, lambda: len(sim.sent) >= 30, 10.0, '30 sentences sent')
    # The simulator goes on; compare what it had sent with what was published by then.
    # (Stopping it would close the pty and might take unread bytes with it.)
    sent = [record.heading_deg for record in sim.sent]
    spin_until(executor, lambda: len(probe.imus) >= len(sent)
               and len(probe.headings) >= len(sent), 5.0, 'all published')
    probe.headings, probe.imus = probe.headings[:len(sent)], probe.imus[:len(sent)]
    assert probe.headings == pytest.approx(sent, abs=1e-9)   # no loss, no extra, in order
    assert node.published >= len(sent) and node.health()[1] == {}
    assert any(h > 355.0 for h in sent) and any(h < 5.0 for h in sent)
    assert all(0.0 <= h < 360.0 for h in probe.headings)
    # Steps across north stay one tick wide (1 deg), not 359 deg, in both outputs.
    assert max(_wrapped_step_deg(a, b) for a, b in zip(probe.headings, probe.headings[1:])) \
        == pytest.approx(1.0, abs=1e-6)
    yaws = [quaternion_to_yaw(m.orientation.x, m.orientation.y, m.orientation.z,
                              m.orientation.w) for m in probe.imus]
    for heading, yaw in zip(probe.headings, yaws):
        assert wrap_pi(yaw - heading_deg_to_enu_yaw(heading)) == pytest.approx(0.0, abs=1e-9)
        assert wrap_pi(yaw - (math.pi / 2 - math.radians(heading))) == \
            pytest.approx(0.0, abs=1e-9)
    assert max(abs(wrap_pi(b - a)) for a, b in zip(yaws, yaws[1:])) == \
        pytest.approx(math.radians(1.0), abs=1e-6)
    imu = probe.imus[0]
    assert imu.header.frame_id == topics.FRAME_COMPASS
    assert imu.angular_velocity_covariance[0] == -1.0
    assert imu.linear_acceleration_covariance[0] == -1.0
    assert imu.orientation_covariance[8] == pytest.approx(math.radians(1.0) ** 2)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in probe.imus]
    assert stamps == sorted(stamps) and stamps[0] > 0


def test_device_lost_is_an_error_naming_the_fault_and_recovery_within_2s(
        executor, tmp_path, sims):
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           profile=ConstantHeading(42.0))
    sims(sim)
    node = make_node(executor, sim.port, baud=19200)
    probe = Probe(executor, executor.context)
    sim.start()
    spin_until(executor, lambda: len(probe.headings) >= 5, 5.0, 'headings')
    spin_until(executor, lambda: probe.diagnostics and probe.diagnostics[-1][0] == OK, 3.0,
               'OK diagnostics')
    sim.unplug()
    spin_until(executor, lambda: probe.diagnostics and probe.diagnostics[-1][0] == ERROR, 3.0,
               'ERROR diagnostics')
    level, message, values = probe.diagnostics[-1]
    assert 'device lost' in message and 'SerialException' in message
    assert values['device_state'] in (serial_lines.LOST, serial_lines.ABSENT)
    assert values['losses'] == '1' and 'SerialException' in values['last_fault']
    # Away for longer than the reconnect backoff needs to reach its maximum.
    spin_until(executor, lambda: node._reader.state == serial_lines.ABSENT, 3.0, 'absent')
    away_until = time.monotonic() + 1.5
    spin_until(executor, lambda: time.monotonic() >= away_until, 3.0, 'away')
    count = len(probe.headings)
    sim.plug()
    returned = time.monotonic()
    spin_until(executor, lambda: len(probe.headings) > count, 2.0, 'heading within 2 s')
    recovery_s = time.monotonic() - returned
    print(f'recovered {recovery_s:.3f} s after the device returned')
    spin_until(executor, lambda: probe.diagnostics[-1][0] == OK, 3.0, 'OK again')
    assert probe.diagnostics[-1][2]['opens'] == '2'


def test_node_starts_without_the_device_and_attaches_when_it_appears(executor, tmp_path,
                                                                     sims):
    link = str(tmp_path / 'later' / 'compass')
    node = make_node(executor, link, baud=19200, heading_reference='true',
                     magnetic_variation_deg=-3.0)
    probe = Probe(executor, executor.context)
    spin_until(executor, lambda: probe.diagnostics, 3.0, 'diagnostics while absent')
    level, message, values = probe.diagnostics[-1]
    assert level == ERROR and 'device absent' in message and link in message
    assert values['device_state'] == serial_lines.ABSENT
    assert values['last_sentence_age_s'] == 'never'
    sim = CompassSimulator(link=link, baud=19200, rate_hz=20.0,
                           profile=ConstantHeading(100.0), sentences=('HDM',))
    sims(sim)
    sim.start()
    spin_until(executor, lambda: len(probe.headings) >= 3, 5.0, 'attached and publishing')
    # HDM 100.0 (the simulator programs no variation) -> true with the parameter, -3.
    assert probe.headings[-1] == pytest.approx(97.0)
    assert node.health()[0].level == OK


def test_faulty_stream_publishes_exactly_the_valid_sentences_and_counts_errors(
        executor, tmp_path, sims):
    faults = Faults(bad_checksum=0.1, truncated=0.1, garbage=0.1, binary=0.1, overlong=0.1,
                    dropout=0.05)
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           profile=SteadyTurn(10.0, -5.0), sentences=('HDT',),
                           faults=faults, seed=11)
    sims(sim)
    node = make_node(executor, sim.port, baud=19200, heading_reference='true')
    probe = Probe(executor, executor.context)
    spin_until(executor, lambda: _state(node) == serial_lines.OPEN, 5.0, 'open')
    sim.start()
    spin_until(executor, lambda: sim.ticks >= 60, 10.0, '60 ticks')
    sent = [r.heading_deg for r in sim.sent]
    assert 20 < len(sent) < 60
    spin_until(executor, lambda: len(probe.headings) >= len(sent), 3.0, 'published')
    assert probe.headings[:len(sent)] == pytest.approx(sent, abs=1e-9)
    report, counts = node.health()
    for kind in ('bad_checksum', 'too_long', 'binary', 'garbage'):
        assert counts.get(kind, 0) > 0, counts
        assert f'errors.{kind}' in report.values
    spin_until(executor, lambda: any(level == WARN and 'rejected input' in message
                                     for level, message, _ in probe.diagnostics)
               or any(level == ERROR for level, _, _ in probe.diagnostics), 3.0,
               'diagnostics about rejected input or the device gone')


def test_sentences_parameter_keeps_one_heading_per_cycle(executor, tmp_path, sims):
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           profile=ConstantHeading(200.0), sentences=('HDG', 'HDT'),
                           variation_deg=4.0)
    sims(sim)
    node = make_node(executor, sim.port, baud=19200, sentences='HDT',
                     heading_reference='magnetic', magnetic_variation_deg=4.0)
    probe = Probe(executor, executor.context)
    sim.start()
    spin_until(executor, lambda: len(probe.headings) >= 10, 5.0, 'headings')
    assert probe.headings == pytest.approx([196.0] * len(probe.headings))  # HDT 200 true
    spin_until(executor, lambda: node._ignored >= 10, 2.0, 'HDG ignored')
    assert node.health()[0].values['ignored'] >= 10


def test_only_rejected_input_is_an_error_that_says_what_arrives(executor, tmp_path, sims):
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           faults=Faults(binary=1.0), seed=3)
    sims(sim)
    make_node(executor, sim.port, baud=19200, timeout_s=0.5)
    probe = Probe(executor, executor.context)
    sim.start()
    spin_until(executor, lambda: any(level == ERROR and 'no valid heading' in message
                                     and 'binary +' in message
                                     for level, message, _ in probe.diagnostics), 5.0,
               'ERROR naming the rejected input')
    assert probe.headings == []
    assert int(probe.diagnostics[-1][2]['errors.binary']) > 0


def test_silent_device_goes_stale_and_old_sentences_are_not_published(executor, tmp_path,
                                                                      sims):
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           faults=Faults(dropout=1.0))
    sims(sim)
    node = make_node(executor, sim.port, baud=19200, timeout_s=0.3)
    probe = Probe(executor, executor.context)
    sim.start()
    spin_until(executor, lambda: _state(node) == serial_lines.OPEN, 5.0, 'open')
    spin_until(executor, lambda: probe.diagnostics and probe.diagnostics[-1][0] == ERROR,
               4.0, 'stale ERROR')
    assert 'no valid heading for' in probe.diagnostics[-1][1]
    # A sentence that waited longer than timeout_s (e.g. a blocked executor) is dropped.
    from watercraft_control.core.nmea import HeadingSentence

    now_s = node.get_clock().now().nanoseconds * 1e-9
    node._sentence_received(HeadingSentence('HC', 'HDT', 12.0), now_s - 1.0)
    node._sentence_received(HeadingSentence('HC', 'HDT', 13.0), now_s)
    spin_until(executor, lambda: probe.headings, 2.0, 'the fresh one')
    spin_until(executor, lambda: node.health()[1].get('stale') == 1, 1.0, 'stale counted')
    assert probe.headings == [13.0]


def test_parameters_are_read_only_while_running_unless_allowed(executor, tmp_path):
    node = make_node(executor, str(tmp_path / 'none'))
    result = node.set_parameters([Parameter('heading_reference', value='true')])[0]
    assert not result.successful and 'read-only' in result.reason
    assert node._reference == 'magnetic'


def test_parameters_are_validated_and_applied(executor, tmp_path):
    node = make_node(executor, str(tmp_path / 'none'), allow_runtime_changes=True)
    result = node.set_parameters([Parameter('heading_reference', value='grid')])[0]
    assert not result.successful and 'magnetic or true' in result.reason
    result = node.set_parameters([Parameter('timeout_s', value=-1.0)])[0]
    assert not result.successful
    assert node.set_parameters([Parameter('heading_reference', value='true'),
                                Parameter('magnetic_variation_deg', value=4.0)])[0].successful
    assert node._reference == 'true' and node._variation == 4.0
    assert not node.set_parameters([Parameter('port', value='/dev/x')])[0].successful
    # `-p heading_reference:=true` and unquoted YAML `true` arrive as a bool.
    assert node.set_parameters([Parameter('heading_reference', value=True)])[0].successful
    assert node._reference == 'true'
    assert not node.set_parameters([Parameter('heading_reference', value=False)])[0].successful
    assert node.set_parameters([Parameter('heading_reference', value='Magnetic')])[0].successful
    assert node._reference == 'magnetic'
    for name in ('port', 'baud', 'timeout_s', 'heading_reference', 'magnetic_variation_deg'):
        assert node.describe_parameter(name).description
    assert node.get_parameter('baud').value == 4800
    assert not node.set_parameters([Parameter('sentences', value='HDT,RMC')])[0].successful
    assert node.set_parameters([Parameter('sentences', value='hdt')])[0].successful
    assert node._sentences == {'HDT'}
    with pytest.raises(ValueError, match='magnetic or true'):
        HeadingNode(context=executor.context,
                    parameter_overrides=[Parameter('heading_reference', value='grid'),
                                         Parameter('port', value=str(tmp_path / 'n'))])


@pytest.mark.slow
@pytest.mark.graph
def test_console_script_process_publishes_and_stops_on_sigint(executor, tmp_path, sims):
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           profile=ConstantHeading(359.5), sentences=('HDT',))
    sims(sim)
    sim.start()
    exe = shutil.which('heading_node', path=os.path.dirname(sys.executable))
    assert exe, 'the heading_node console script is not installed in this environment'
    # The console script runs in the default namespace, as `ros2 run` would.
    probe = Probe(executor, executor.context, namespace=topics.DEFAULT_NAMESPACE)
    # The shipped defaults, then the boat's own file: a node-specific section beats `-p`
    # (a `/**` override), so a port is set in a later params file, as on the boat.
    shipped = find_share_file('config', 'watercraft.yaml')
    boat = tmp_path / 'boat.yaml'
    boat.write_text(yaml.safe_dump({'/**/heading_node': {'ros__parameters': {
        'port': sim.port, 'baud': 19200, 'heading_reference': 'true'}}}))
    proc = subprocess.Popen([exe, '--ros-args', '--params-file', str(shipped),
                             '--params-file', str(boat)],
                            stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: len(probe.headings) >= 10 or proc.poll() is not None,
                   30.0, 'headings from the process')
        assert proc.poll() is None, proc.stderr.read()
        assert set(probe.headings) == {359.5}
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    assert 'open at 19200 baud' in err


@pytest.mark.slow
def test_every_sentence_arrives_and_the_device_reattaches(executor, tmp_path, sims):
    """Each sentence sent on the pty becomes one heading; after each unplug the headings come
    back once the device returns (within the wait's deadline)."""
    sim = CompassSimulator(link=str(tmp_path / 'compass'), baud=19200, rate_hz=20.0,
                           profile=SteadyTurn(0.0, 10.0), sentences=('HDT',))
    sims(sim)
    node = make_node(executor, sim.port, baud=19200)
    received = []
    probe = Probe(executor, executor.context)
    probe.node.create_subscription(Float64, topics.HEADING_DEG,
                                   lambda m: received.append(time.monotonic()),
                                   RELIABLE_SENSOR_QOS)
    spin_until(executor, lambda: _state(node) == serial_lines.OPEN, 5.0, 'open')
    sim.start()
    spin_until(executor, lambda: len(sim.sent) >= 60, 10.0, '60 sent')
    sent = list(sim.sent)
    spin_until(executor, lambda: len(received) >= len(sent), 5.0, 'received')
    latencies = sorted(r - s.time_s for r, s in zip(received, sent))
    recoveries = []
    for _ in range(3):
        sim.unplug()
        spin_until(executor, lambda: _state(node) == serial_lines.ABSENT, 3.0, 'absent')
        count = len(received)
        sim.plug()
        returned = time.monotonic()
        spin_until(executor, lambda: len(received) > count, 5.0, 'back')
        recoveries.append(received[count] - returned)
    assert len(latencies) == len(sent)
    assert len(recoveries) == 3 and all(r >= 0 for r in recoveries)
