"""link_node in process with the real safety_node and the shore station over loopback UDP.

Signed frames arm, drive (neutral first) and kill; unsigned, forged and replayed ones do
nothing and are counted on /diagnostics.
"""

import socket
import time

from pymavlink.dialects.v20 import common as mavlink
import pytest
from rclpy.parameter import Parameter

from watercraft_control.core.link.keys import LinkKey
from watercraft_control.core.link.keys import load_key
from watercraft_control.core.link.keys import write_key_file
from watercraft_control.core.link.signing import SignedLink
from watercraft_control.shore.station import ShoreStation
from watercraft_control.sim.world import free_udp_port
from watercraft_msgs_py import topics
from watercraft_msgs_py.qos import COMMAND_QOS
from watercraft_msgs_py.qos import LATCHED_QOS
from watercraft_msgs_py.spin_thread import start_spin_thread
from watercraft_msgs_py.testing import wait_for

pytestmark = pytest.mark.graph


class Boat:
    """safety_node + link_node + a probe of cmd_vel and safety/kill, spun in a thread."""

    def __init__(self, context, key_file, port, patient_s=2.0):

        from geometry_msgs.msg import Twist
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        from std_msgs.msg import Bool
        from std_msgs.msg import Header

        from watercraft_control.nodes.link_node import LinkNode
        from watercraft_control.nodes.safety_node import SafetyNode

        self.safety = SafetyNode(context=context, parameter_overrides=[
            # Patient: these tests follow the link's path (a half-second stall of a loaded
            # machine lost the heartbeat, or stalled safety_node's own watchdog, and killed
            # the boat mid-test); the watchdogs' timing is tested in test_safety_node.py and
            # test_kill_chain.py.
            Parameter('heartbeat_timeout_s', value=patient_s),
            Parameter('stall_kill_s', value=patient_s),
            Parameter('rearm_holdoff_s', value=0.0)])
        self.link = LinkNode(context=context, parameter_overrides=[
            Parameter('key_file', value=str(key_file)),
            Parameter('bind_address', value='127.0.0.1'), Parameter('port', value=port),
            Parameter('diagnostics_period_s', value=0.2)])
        self.probe = rclpy.create_node('probe', context=context)
        self.cmd = []
        self.kill = []
        self.heartbeats = []
        self.probe.create_subscription(Twist, topics.CMD_VEL,
                                       lambda m: self.cmd.append(m.linear.x), COMMAND_QOS)
        self.probe.create_subscription(Bool, topics.SAFETY_KILL,
                                       lambda m: self.kill.append(m.data), LATCHED_QOS)
        self.probe.create_subscription(Header, topics.SAFETY_HEARTBEAT,
                                       lambda m: self.heartbeats.append(m), 10)
        self.executor = MultiThreadedExecutor(context=context)
        for node in (self.safety, self.link, self.probe):
            self.executor.add_node(node)
        self.thread = start_spin_thread(self.executor, context, 'link_test')

    def killed(self):
        return bool(self.kill) and self.kill[-1]

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.thread.join(2.0)
        for node in (self.link, self.safety, self.probe):
            node.destroy_node()


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / 'link.key'
    write_key_file(path)
    return path


@pytest.fixture
def boat(ros_context, key_file):
    port = free_udp_port()
    boat = Boat(ros_context, key_file, port)
    boat.port = port
    yield boat
    boat.close()


def station_for(boat, key_file, **kwargs):
    return ShoreStation(('127.0.0.1', boat.port), load_key(key_file), bind=('127.0.0.1', 0),
                        **kwargs).start()


def rearm(station, timeout_s=10.0):
    """RE-ARM as an operator does: again while the boat has not answered (the first
    request of a fresh graph may find the safety service not yet discovered)."""
    deadline = time.monotonic() + timeout_s
    while True:
        ok, message = station.rearm()
        if ok or 'no answer' not in message or time.monotonic() > deadline:
            return ok, message


def test_shore_station_arms_drives_neutral_first_and_kills(boat, key_file):
    station = station_for(boat, key_file, relay_closed=True)
    try:
        assert station.wait_for(lambda s: s.armed is False, 10.0), 'no boat heartbeat'
        station.drive(0.5, 0.0)                 # stick pushed before the re-arm
        ok, message = rearm(station)
        assert ok, message
        assert station.wait_for(lambda s: s.armed, 5.0)
        # several pushed commands after the re-arm, all held at zero: the stick was never
        # neutral since the re-arm
        armed_at = len(boat.cmd)
        wait_for(lambda: len(boat.cmd) >= armed_at + 5, 5.0, description='cmd_vel')
        assert max(boat.cmd) == 0.0
        station.neutral()
        station.drive(0.5, 0.0)
        wait_for(lambda: boat.cmd and boat.cmd[-1] > 0.7, 5.0, description='motion command')
        station.kill()
        wait_for(boat.killed, 5.0, description='kill from the shore')
        assert station.wait_for(lambda s: s.armed is False, 5.0)
        assert station.wait_for(lambda s: any('trigger' in c for c in s.kill_causes), 5.0)
        assert boat.cmd[-1] == 0.0
        snap = station.state()
        assert snap.latency_s is not None and snap.latency_s < 0.5
        assert snap.last_message_age_s < 1.0
    finally:
        station.stop()


def test_refused_rearm_names_the_blockers(boat, key_file):
    station = station_for(boat, key_file, relay_closed=False)
    try:
        assert station.wait_for(lambda s: s.armed is False, 10.0)
        ok, message = rearm(station)        # refused, once the boat answers at all
        assert not ok
        assert 'relay open' in message
        assert any('relay open' in b for b in station.state().rearm_blockers)
    finally:
        station.stop()


def test_station_stopped_means_heartbeat_lost_means_killed(boat, key_file):
    station = station_for(boat, key_file, relay_closed=True)
    try:
        assert station.wait_for(lambda s: s.armed is False, 10.0)
        before = len(boat.kill)
        assert rearm(station)[0]
        # armed at some moment after the re-arm (a starved machine may already have let a
        # heartbeat lapse and killed it again: the last value is not the question)
        wait_for(lambda: False in boat.kill[before:], 5.0, description='armed')
    finally:
        station.stop()
    wait_for(boat.killed, 6.0, description='kill after the shore went silent')


def test_unsigned_forged_and_replayed_frames_do_nothing_and_are_counted(boat, key_file):
    target = ('127.0.0.1', boat.port)
    visitor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plain = mavlink.MAVLink(None, 255, 190)
    forger = SignedLink(LinkKey('not the key but long enough'), 255, 190, link_id=1)
    real = SignedLink(load_key(key_file), 255, 190, link_id=1)
    captured = real.pack(real.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, 0, 0, 0, 0))
    visitor.sendto(captured, target)
    wait_for(lambda: boat.heartbeats, 5.0, description='the one real heartbeat')
    try:
        for _ in range(20):
            for link_msg in (
                    plain.heartbeat_encode(mavlink.MAV_TYPE_GCS, 0, 0, 0, 0),
                    plain.command_long_encode(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0),
                    plain.manual_control_encode(1, 1000, 0, 500, 0, 0)):
                visitor.sendto(bytes(link_msg.pack(plain)), target)
            visitor.sendto(forger.pack(forger.mav.command_long_encode(
                1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0)), target)
            visitor.sendto(captured, target)
        node = boat.link
        wait_for(lambda: node.link.dropped['unsigned'] >= 60 and node.link.dropped[
            'bad_signature'] >= 20 and node.link.dropped['replayed'] >= 20, 5.0,
            description='every bad frame counted')
        values = node.health().values
        assert values['dropped_unsigned'] >= 60
        assert node.health().level >= 1
        assert len(boat.heartbeats) == 1
        assert boat.cmd == []
        assert node.requests['rearm'] == 0
        assert all(boat.kill)
    finally:
        visitor.close()
