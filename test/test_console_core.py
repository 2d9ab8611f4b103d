"""The console's pure parts: liveness of the page, the page's view model, the view stream."""

import math
import socket
import time

import pytest

from watercraft_control.core.link.shore_view import ShoreView
from watercraft_control.core.link.view_stream import encode_frame
from watercraft_control.core.link.view_stream import FrameParser
from watercraft_control.core.link.view_stream import KIND_DIAGNOSTICS
from watercraft_control.core.link.view_stream import KIND_JPEG
from watercraft_control.core.link.view_stream import proof
from watercraft_control.core.link.view_stream import VideoClient
from watercraft_control.core.link.view_stream import VideoProtocolError
from watercraft_control.core.link.view_stream import VideoServer
from watercraft_control.shore.console.liveness import ConsoleLiveness
from watercraft_control.shore.console.view_model import console_state
from watercraft_control.shore.console.view_model import drive_readiness
from watercraft_control.shore.console.view_model import obstacles_from_north

SECRET = bytes(range(32))


def wait_until(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


# -- liveness ---------------------------------------------------------------------------
def test_no_page_means_no_heartbeat():
    live = ConsoleLiveness()
    assert live.allowed(0.0) == (False, 'no console page open')


def test_a_pinging_visible_page_keeps_the_heartbeat():
    live = ConsoleLiveness(ping_timeout_s=1.5, hidden_timeout_s=2.0)
    for t in range(0, 50):
        live.ping(1, t * 0.1)
        assert live.allowed(t * 0.1 + 0.05)[0]


def test_a_silent_page_stops_the_heartbeat_after_the_ping_timeout():
    live = ConsoleLiveness(ping_timeout_s=1.5)
    live.ping(1, 10.0)
    assert live.allowed(11.4)[0]
    on, why = live.allowed(11.6)
    assert not on and 'silent' in why


def test_a_closed_page_stops_the_heartbeat_at_once():
    live = ConsoleLiveness()
    live.ping(1, 0.0)
    live.close(1)
    assert not live.allowed(0.01)[0]


def test_a_hidden_page_counts_only_until_the_hidden_timeout():
    live = ConsoleLiveness(ping_timeout_s=1.5, hidden_timeout_s=2.0)
    live.ping(1, 0.0, visible=True)
    live.ping(1, 1.0, visible=False)
    live.ping(1, 2.0, visible=False)
    assert live.allowed(2.9)[0]
    live.ping(1, 3.1, visible=False)
    on, why = live.allowed(3.1)
    assert not on and 'hidden' in why
    live.ping(1, 3.2, visible=True)          # shown again: live again
    assert live.allowed(3.2)[0]


def test_one_live_page_of_two_is_enough():
    live = ConsoleLiveness(ping_timeout_s=1.0)
    live.ping(1, 0.0)
    live.ping(2, 5.0)
    assert live.allowed(5.5)[0]
    live.close(2)
    assert not live.allowed(5.5)[0]


# -- view model -------------------------------------------------------------------------
def test_obstacles_from_north_adds_the_heading_and_drops_free_sectors():
    sectors = [(b, math.inf) for b in range(-30, 31, 2)]
    sectors[20] = (10.0, 25.0)
    sectors[0] = (-30.0, 8.0)
    items = obstacles_from_north(sectors, 100.0)
    assert [i['range_m'] for i in items] == [8.0, 25.0]
    assert items[1]['from_north_deg'] == 110.0
    assert items[0]['from_north_deg'] == 70.0
    assert obstacles_from_north([(10.0, 5.0)], None)[0]['from_north_deg'] is None


def test_neighbouring_sectors_at_one_range_are_one_obstacle():
    sectors = [(b, math.inf) for b in range(-30, 31, 2)]
    for i, b in enumerate(range(-30, 31, 2)):
        if 4 <= b <= 10:
            sectors[i] = (b, 39.0 + 0.1 * b)
        if 20 <= b <= 22:
            sectors[i] = (b, 12.0)          # a second, nearer obstacle beside it
    items = obstacles_from_north(sectors, 0.0)
    assert [(i['bearing_deg'], i['range_m']) for i in items] == [(21.0, 12.0), (7.0, 39.4)]


def test_console_state_marks_what_was_never_heard_as_stale():
    snap = ShoreView(1).snapshot(100.0)
    state = console_state(snap, False, 'no console page open', None, 0, [], None, 0)
    assert state['killed']['value'] is None and state['killed']['stale']
    assert state['heading_deg']['stale'] and state['image']['stale']
    assert not state['rearm_possible']
    assert state['heartbeat'] == {'on': False, 'reason': 'no console page open'}


def test_console_state_ages_the_diagnostics_by_both_clocks():
    snap = ShoreView(1).snapshot(0.0)
    diag = [{'name': 'watercraft: thrust_node', 'level': 'OK', 'message': 'ok', 'age_s': 0.5},
            {'name': 'watercraft: heading_node', 'level': 'ERROR', 'message': 'no compass',
             'age_s': 4.0}]
    state = console_state(snap, True, '', 0.1, 3, diag, 0.2, 1)
    ages = {d['name']: (d['age_s'], d['stale']) for d in state['diagnostics']}
    assert ages['watercraft: thrust_node'] == (0.7, False)
    assert ages['watercraft: heading_node'] == (4.2, True)


def _thrust(message, level='OK', stale=False):
    return [{'name': 'watercraft: thrust_node', 'level': level, 'message': message,
             'age_s': 0.3, 'stale': stale}]


def test_drive_is_ready_only_when_both_neutral_rules_are_past():
    waiting = 'waiting for a neutral command (zero thrust for 0.2 s) before moving again'
    assert drive_readiness(None, None, []) == (False, 'no boat')
    assert drive_readiness(True, 'killed', _thrust('killed'))[0] is False
    # the link's rule waits, whatever thrust_node said last
    assert drive_readiness(False, 'waiting for neutral', _thrust('ok')) == (
        False, 'waiting for neutral: release the keys (x)')
    # the link's rule is past, thrust_node's is not (its hold of neutral is not over)
    assert drive_readiness(False, 'open', _thrust(waiting)) == (
        False, 'waiting for neutral: release the keys (x)')
    # thrust_node still reports the kill it heard before the re-arm: not ready yet
    assert drive_readiness(False, 'open', _thrust('killed')) == (False, 'thrust_node: killed')
    assert drive_readiness(False, 'open', _thrust('stepper controller lost', 'ERROR'))[0] is False
    assert drive_readiness(False, 'open', _thrust('ok')) == (True, 'ready')
    assert drive_readiness(False, 'open', _thrust('2 command(s) refused', 'WARN'))[0] is True
    # a stale thrust_node report is not believed; the link's rule alone says open
    assert drive_readiness(False, 'open', _thrust('ok', stale=True)) == (
        True, 'ready (thrust_node not heard)')


def test_console_state_carries_the_drive_readiness():
    snap = ShoreView(1).snapshot(0.0)
    state = console_state(snap, True, '', 0.1, 3, [], None, 1)
    assert state['drive'] == {'ready': False, 'text': 'no boat'}


# -- view stream ------------------------------------------------------------------------
def test_frames_parse_back_across_any_split():
    wire = encode_frame(b'\xff\xd8jpeg', 12.5, 7) + encode_frame(b'{"statuses": []}', 13.0, 8,
                                                                 KIND_DIAGNOSTICS)
    for cut in range(len(wire) + 1):
        parser = FrameParser()
        frames = parser.feed(wire[:cut]) + parser.feed(wire[cut:])
        assert [(f.kind, f.data, f.stamp_s, f.seq) for f in frames] == [
            (KIND_JPEG, b'\xff\xd8jpeg', 12.5, 7),
            (KIND_DIAGNOSTICS, b'{"statuses": []}', 13.0, 8)]


def test_garbage_on_the_stream_is_a_protocol_error():
    with pytest.raises(VideoProtocolError):
        FrameParser().feed(b'GET / HTTP/1.1\r\nHost: x\r\n\r\n')


def test_the_proof_depends_on_the_key_and_the_nonce():
    assert proof(SECRET, b'a' * 16) != proof(SECRET, b'b' * 16)
    assert proof(SECRET, b'a' * 16) != proof(bytes(32), b'a' * 16)
    with pytest.raises(ValueError):
        proof(b'short', b'a' * 16)


def test_a_client_with_the_key_gets_the_latest_frames():
    server = VideoServer(SECRET, ('127.0.0.1', 0)).start()
    client = VideoClient(server.address, SECRET).start()
    try:
        assert wait_until(lambda: server.clients() == 1)
        for i in range(5):
            server.offer(b'jpeg %d' % i, float(i))
        server.offer(b'{"statuses": []}', 9.0, KIND_DIAGNOSTICS)
        assert wait_until(lambda: client.latest() is not None
                          and client.latest().data == b'jpeg 4')
        assert wait_until(lambda: client.latest(KIND_DIAGNOSTICS) is not None)
    finally:
        client.stop()
        server.stop()


def test_a_client_without_the_key_is_refused_and_gets_nothing():
    server = VideoServer(SECRET, ('127.0.0.1', 0)).start()
    client = VideoClient(server.address, bytes(32), retry_s=10.0).start()
    try:
        assert wait_until(lambda: server.refused >= 1)
        server.offer(b'secret picture', 1.0)
        time.sleep(0.2)
        assert server.clients() == 0
        assert client.latest() is None and client.frames == 0
    finally:
        client.stop()
        server.stop()


def test_a_raw_connection_that_sends_nothing_is_dropped_after_the_handshake_timeout():
    server = VideoServer(SECRET, ('127.0.0.1', 0)).start()
    sock = socket.create_connection(server.address)
    try:
        hello = sock.recv(64)
        assert hello.startswith(b'WCV1') and len(hello) == 20
        sock.settimeout(5.0)
        assert sock.recv(64) == b''          # closed by the boat, no frame sent
        assert server.refused == 1 and server.clients() == 0
    finally:
        sock.close()
        server.stop()


def test_a_slow_client_gets_the_newest_frame_not_a_queue():
    server = VideoServer(SECRET, ('127.0.0.1', 0)).start()
    sock = socket.create_connection(server.address)
    try:
        hello = sock.recv(20)
        sock.sendall(proof(SECRET, hello[4:]))
        assert wait_until(lambda: server.clients() == 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        big = b'x' * 200_000
        for i in range(40):                   # the client reads nothing meanwhile
            server.offer(big + b'%03d' % i, float(i))
        offered = server.frames_offered
        parser = FrameParser()
        frames = []
        sock.settimeout(2.0)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                data = sock.recv(1 << 20)
            except socket.timeout:
                break
            if not data:
                break
            frames += parser.feed(data)
            if frames and frames[-1].data.endswith(b'039'):
                break
        assert frames[-1].data.endswith(b'039')      # the newest arrived
        assert len(frames) < offered                 # and older ones were replaced
    finally:
        sock.close()
        server.stop()
