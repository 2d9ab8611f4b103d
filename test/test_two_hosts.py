"""The shore link between two hosts: network namespaces ``boat`` and ``shore`` joined by a veth
pair (made and removed here, root only), the boat's real node processes in one, the shore
station, a visitor and MAVProxy in the other.  The stepper controller is a simulator whose
wire is watched: a motion is an AMOV away from off.
"""

import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time

from pymavlink.dialects.v20 import common as mavlink
import pytest

from watercraft_control.core.link.keys import LinkKey
from watercraft_control.core.link.signing import SignedLink
from watercraft_control.tools.link_rig import boat_env
from watercraft_control.tools.link_rig import BOAT_PORT
from watercraft_control.tools.link_rig import console_script
from watercraft_control.tools.link_rig import TwoHostRig
from watercraft_msgs_py.netns import netns_unavailable_reason
from watercraft_msgs_py.netns import NetnsPair

pytestmark = [pytest.mark.graph, pytest.mark.timeout(180)]

_REASON = netns_unavailable_reason()
if _REASON:
    pytestmark.append(pytest.mark.skip(reason=f'two-host tests skipped: {_REASON}'))

VISITOR = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'dds_visitor.py')
NS = '/watercraft'


def run_dds_visitor(pair, domain_id, seconds):
    """The DDS visitor in the shore namespace, discovering over the LAN (subnet range)."""
    env = boat_env(domain_id, tempfile.mkdtemp(prefix='watercraft_visitor_'))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    out = subprocess.run(pair.command(pair.shore, [sys.executable, VISITOR, seconds, NS]),
                         env=env, capture_output=True, text=True, timeout=60 + seconds)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_dds_stays_on_the_boat_unless_opted_in():
    with NetnsPair() as pair:
        domain_id = 150 + os.getpid() % 50
        for lan, expect in (('1', True), (None, False)):
            env = boat_env(domain_id, tempfile.mkdtemp(prefix='watercraft_dds_'))
            if lan:
                env['WATERCRAFT_DDS_LAN'] = lan
            proc = pair.popen(pair.boat, [console_script('safety_node')], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                found = run_dds_visitor(pair, domain_id, 6)
            finally:
                proc.send_signal(2)
                proc.wait(15)
            # with the opt-in the visitor finds the node (so the set-up can discover);
            # without it, the node's own default keeps its DDS traffic on the boat's loopback
            assert (f'{NS}/safety_node' in found['discovered']) is expect, found


def send_from_shore(rig, frames, repeats=1):
    with rig.pair.enter(rig.pair.shore):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((rig.pair.shore_address, 0))
    try:
        for _ in range(repeats):
            for frame in frames:
                sock.sendto(frame, (rig.pair.boat_address, BOAT_PORT))
    finally:
        sock.close()


def test_visitor_without_the_key_cannot_arm_keep_armed_or_drive():
    with TwoHostRig(station=False) as rig:
        # A real session's signed frames (what a visitor could capture on the LAN).
        session = SignedLink(rig.key, 255, 190, link_id=3)
        m = session.mav
        heartbeat = session.pack(m.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0))
        relay = session.pack(m.named_value_int_encode(0, b'RELAY', 1))
        arm = session.pack(m.command_long_encode(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        neutral = session.pack(m.manual_control_encode(1, 0, 0, 500, 0, 0))
        ahead = session.pack(m.manual_control_encode(1, 800, 0, 500, 0, 0))
        captured = [heartbeat, relay, arm, neutral, ahead]
        # The session itself, once: the boat accepts it and moves (the frames are potent).
        # It arms with the stick at neutral for a while (the boat moves only on a command
        # that follows a held neutral), then pushes it ahead; repeated until the graph is up.
        start = time.monotonic()
        deadline = start + 30.0
        tick = 0
        while not rig.motion_since(start):
            assert time.monotonic() < deadline, 'the genuine session never moved the boat'
            rig.check_running()
            stick = 800 if tick % 10 >= 6 else 0
            fresh = [session.pack(m.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0)),
                     session.pack(m.named_value_int_encode(0, b'RELAY', 1))]
            if tick % 10 == 0:
                fresh.append(session.pack(m.command_long_encode(1, 0, 400, 0, 1, 0, 0, 0, 0,
                                                                0, 0)))
            fresh.append(session.pack(m.manual_control_encode(1, stick, 0, 500, 0, 0)))
            send_from_shore(rig, fresh)
            tick += 1
            time.sleep(0.1)     # the session's own 10 Hz pace
        last_genuine = time.monotonic()
        # The session ends (the shore station died): the boat kills itself.
        rig.wait(lambda: rig.off_since(last_genuine), 5.0, 'off after the session ended')

        plain = mavlink.MAVLink(None, 255, 190)
        unsigned = [bytes(x.pack(plain)) for x in (
            plain.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0),
            plain.command_long_encode(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0),
            plain.manual_control_encode(1, 1000, 0, 500, 0, 0))]
        forger = SignedLink(LinkKey('everything but the key, guessed'), 255, 190, link_id=3)
        fm = forger.mav
        forged = [forger.pack(fm.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0)),
                  forger.pack(fm.command_long_encode(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
                  forger.pack(fm.manual_control_encode(1, 1000, 0, 500, 0, 0))]
        killed_at = time.monotonic()
        rearms_before = rig.log_text('link_node').count('rearm from the shore')
        assert rearms_before >= 1           # the genuine session's
        dds = {}
        visitor = threading.Thread(target=lambda: dds.update(
            run_dds_visitor(rig.pair, rig.domain_id, 4)))
        visitor.start()
        attack_end = time.monotonic() + 4.0
        while time.monotonic() < attack_end:
            send_from_shore(rig, unsigned + forged + captured)
            time.sleep(0.02)
        visitor.join(90)
        assert rig.moves_since(killed_at) == [], 'a visitor moved the boat'
        assert dds and f'{NS}/safety_node' not in dds['discovered'], dds
        assert not dds['rearm_answered']
        # every refusal is counted and visible: the boat's SYS_STATUS to a keyed station,
        # and the boat is still killed
        station = rig.shore_station()
        try:
            snap = station.wait_for(lambda s: s.armed is not None and s.boat_refused_frames, 10)
            assert snap is not None and snap.armed is False
        finally:
            station.stop()
        # no re-arm request got through during the attack
        assert rig.log_text('link_node').count('rearm from the shore') == rearms_before


def test_mavproxy_ground_station_sees_the_boat_arms_and_disarms_it():
    # MAVProxy's heartbeat is 1 Hz: the README's setting for such a ground station
    with TwoHostRig(heartbeat_timeout_s=3.0, station=False) as rig:
        home = tempfile.mkdtemp(prefix='watercraft_mavproxy_')
        os.makedirs(os.path.join(home, '.mavproxy'))
        master = f'udpout:{rig.pair.boat_address}:{BOAT_PORT}'
        # MAVProxy's own key store: "<device> <passphrase>", key = SHA-256(passphrase)
        with open(os.path.join(home, '.mavproxy', 'signing.keys'), 'w') as keys:
            keys.write(f'{master} {rig.key.passphrase}\n')
        proc = rig.pair.popen(
            rig.pair.shore, [console_script('mavproxy.py'), f'--master={master}',
                             '--source-system=255', '--nowait',
                             '--default-modules=signing,relay,arm,mode'],
            env=dict(os.environ, HOME=home), cwd=home, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines = []
        threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()

        def said(text, since=0):
            if text in ('ARMED', 'DISARMED'):   # MAVProxy's own lines, not part of one
                return any(line.strip().split('> ')[-1] == text for line in lines[since:])
            return any(text in line for line in lines[since:])

        def send_until(command, text, timeout_s=20.0):
            since = len(lines)
            deadline = time.monotonic() + timeout_s
            while not said(text, since):
                assert proc.poll() is None, ''.join(lines[-30:])
                assert time.monotonic() < deadline, f'{command}: no {text!r}\n' + \
                    ''.join(lines[-30:])
                proc.stdin.write(command + '\n')
                proc.stdin.flush()
                try:        # an answer lost on the link: the command is sent again
                    rig.wait(lambda: said(text, since), 1.5, text)
                except TimeoutError:
                    pass

        try:
            rig.wait(lambda: said('online system 1'), 30.0, 'the boat in MAVProxy')
            rig.wait(lambda: said('Mode MANUAL'), 10.0, 'the mode')
            send_until('relay set 0 1', 'DO_SET_RELAY: ACCEPTED')
            send_until('arm throttle', 'ARMED')
            # the heading as MAVProxy shows it (0 until the compass has been read; the
            # simulated compass turns from 40 degrees)

            def headings():
                return [int(line.split('heading :')[1].split(',')[0]) for line in lines
                        if 'VFR_HUD {' in line]

            deadline = time.monotonic() + 20.0
            while not any(0 < h < 360 for h in headings()):
                assert time.monotonic() < deadline, f'no heading: {headings()}'
                send_until('status VFR_HUD', 'VFR_HUD {')
            since = len(lines)
            send_until('disarm', 'DISARMED')
            rig.wait(lambda: said('AP: KILLED: trigger', since), 10.0, 'the kill cause')
        finally:
            proc.kill()
            proc.wait(10)
        assert 'rearm from the shore: armed' in rig.log_text('link_node')


def test_cut_link_kills_and_the_boat_stays_killed_when_it_returns():
    with TwoHostRig() as rig:
        rig.impair(loss_pct=5, delay_ms=50, jitter_ms=20)
        rig.arm_and_drive()
        t0 = time.monotonic()
        rig.station.kill()
        rig.wait(lambda: rig.off_since(t0), 5.0, 'both off after a kill from the shore')
        rig.arm_and_drive()
        station = rig.station
        cut_at = time.monotonic()
        rig.pair.cut()
        rig.wait(lambda: rig.off_since(cut_at), 5.0, 'both off after the cut')
        rig.pair.restore()
        back = time.monotonic()
        # the link is back (boat heard again), the stick still pushed: the boat stays killed
        assert station.wait_for(lambda s: s.last_message_age_s is not None
                                and s.last_message_age_s < 0.3 and s.time_s > back + 2.0,
                                20.0)
        assert station.state().armed is False
        assert rig.moves_since(back) == []
        assert station.wait_for(lambda s: any('heartbeat' in c for c in s.kill_causes), 10.0)
        # until a re-arm, and then neutral first
        rig.arm_and_drive()
