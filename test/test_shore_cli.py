"""`watercraft shore`: script parsing, the operator's keys on a station, the status line;
the UDP relay that stands in for netem."""

import socket

import pytest

from watercraft_control.core.link.shore_view import ShoreView
from watercraft_control.shore.cli import Operator
from watercraft_control.shore.cli import parse_script
from watercraft_control.shore.cli import status_line
from watercraft_msgs_py.testing import wait_for
from watercraft_msgs_py.udp_impairment import UdpImpairment


class RecordingStation:
    """The ShoreStation methods the operator calls, recorded."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        def call(*args):
            self.calls.append((name,) + args)
            return (False, 'rearm refused: shore relay open') if name == 'rearm' else None
        return call


def test_script_parsing():
    assert parse_script('2 kill; 0.5 rearm\n1 faster') == [(0.5, 'rearm'), (1.0, 'faster'),
                                                          (2.0, 'kill')]
    with pytest.raises(ValueError, match='unknown action'):
        parse_script('1 warp')
    with pytest.raises(ValueError, match='bad script step'):
        parse_script('soon kill')


def test_operator_keys_step_clamp_and_go_neutral_on_kill_and_rearm():
    station = RecordingStation()
    op = Operator(station)
    for _ in range(7):
        op.do('faster')
    assert station.calls[-1] == ('drive', 1.0, 0.0)
    op.do('left')
    assert station.calls[-1] == ('drive', 1.0, 0.2)
    assert op.do('kill') == 'kill sent'
    assert ('kill',) in station.calls and (op.surge, op.yaw) == (0.0, 0.0)
    assert 'REFUSED' in op.do('rearm') and 'relay open' in op.do('rearm')
    assert station.calls[-2] == ('neutral',)        # neutral before asking to re-arm
    assert op.do('heartbeat') == 'heartbeat STOPPED'
    assert station.calls[-1] == ('set_heartbeat', False)


def test_status_line_says_link_down_and_why_killed():
    view = ShoreView()
    snap = view.snapshot(10.0)
    assert 'NO BOAT HEARD' in status_line(snap)
    view.heartbeat_s, view.armed = 1.0, False
    view.kill_causes = ('heartbeat: shore heartbeat lost (0.61 s old > 0.50 s)',)
    line = status_line(view.snapshot(10.0))
    assert 'LINK DOWN' in line and 'heartbeat lost' in line


def test_udp_relay_loses_delays_and_keeps_order():
    import threading

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(('127.0.0.1', 0))
    sink.settimeout(0.2)
    got = []
    done = threading.Event()

    def read():
        while not done.is_set():
            try:
                got.append(int.from_bytes(sink.recv(16), 'big'))
            except socket.timeout:
                pass

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    relay = UdpImpairment(('127.0.0.1', 0), sink.getsockname(), loss=0.2, delay_s=0.01,
                          jitter_s=0.01, seed=1).start()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(500):
            sender.sendto(i.to_bytes(2, 'big'), relay.address)
            # one at a time into the relay (a burst would overflow its socket buffer)
            wait_for(lambda i=i: relay.received > i, 5.0, description='datagram taken')
        wait_for(lambda: len(got) == relay.forwarded and relay.forwarded + relay.dropped
                 == 500, 10.0, description='every datagram delivered or lost')
        assert got == sorted(got)                       # no overtaking
        assert 0.12 < relay.dropped / 500 < 0.28
    finally:
        done.set()
        reader.join(2.0)
        relay.stop()
        sender.close()
        sink.close()
