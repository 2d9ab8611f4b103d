"""The shore link's pure core: keys, signed frames refused or accepted, the neutral-first rule."""

import math
import os
import stat

from pymavlink.dialects.v20 import common as mavlink
import pytest

from watercraft_control.core.link.boat import BoatLinkConfig
from watercraft_control.core.link.boat import BoatProtocol
from watercraft_control.core.link.boat import DriveCommand
from watercraft_control.core.link.boat import DriveGate
from watercraft_control.core.link.boat import KillRequest
from watercraft_control.core.link.boat import RearmRequest
from watercraft_control.core.link.boat import RelayReport
from watercraft_control.core.link.boat import Reply
from watercraft_control.core.link.boat import ShoreHeartbeat
from watercraft_control.core.link.boat import statustext_messages
from watercraft_control.core.link.keys import KeyFileError
from watercraft_control.core.link.keys import LinkKey
from watercraft_control.core.link.keys import load_key
from watercraft_control.core.link.keys import secret_from_passphrase
from watercraft_control.core.link.keys import write_key_file
from watercraft_control.core.link.shore_view import ShoreView
from watercraft_control.core.link.signing import mavlink_timestamp
from watercraft_control.core.link.signing import SignedLink
from watercraft_control.core.link.signing import TimestampStore
from watercraft_control.core.link.telemetry import BoatStatus
from watercraft_control.core.link.telemetry import horizon_attitude
from watercraft_control.core.link.telemetry import scan_to_sectors
from watercraft_control.core.link.telemetry import sectors_to_bearings
from watercraft_control.core.link.telemetry import telemetry_messages

KEY = LinkKey('correct horse battery staple 2026')
OTHER_KEY = LinkKey('a visitor guessing the passphrase')


class Clock:
    def __init__(self, t=1.8e9):
        self.t = t

    def __call__(self):
        return self.t


def pair(clock=None, store=None):
    clock = clock or Clock()
    shore = SignedLink(KEY, 255, 190, link_id=1, wall_clock=clock)
    boat = SignedLink(KEY, 1, 1, store=store, wall_clock=clock)
    return shore, boat, clock


def heartbeat(link):
    return link.pack(link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                               mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))


# -- keys ------------------------------------------------------------------------------------

def test_key_is_sha256_of_passphrase_as_ground_stations_derive_it():
    import hashlib
    assert KEY.secret == hashlib.sha256(b'correct horse battery staple 2026').digest()
    assert secret_from_passphrase('x' * 16) != secret_from_passphrase('y' * 16)
    assert 'staple' not in repr(KEY)


def test_keygen_writes_0600_and_refuses_to_overwrite(tmp_path):
    path = tmp_path / 'sub' / 'link.key'
    key = write_key_file(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert load_key(path) == key
    with pytest.raises(KeyFileError, match='exists'):
        write_key_file(path)
    assert write_key_file(path, overwrite=True) != key


def test_key_file_readable_by_others_is_refused(tmp_path):
    path = tmp_path / 'link.key'
    write_key_file(path)
    os.chmod(path, 0o644)
    with pytest.raises(KeyFileError, match='chmod 600'):
        load_key(path)


def test_missing_or_empty_key_file_says_what_to_do(tmp_path):
    with pytest.raises(KeyFileError, match='keygen'):
        load_key(tmp_path / 'none.key')
    path = tmp_path / 'empty.key'
    path.write_text('# only a comment\n')
    os.chmod(path, 0o600)
    with pytest.raises(KeyFileError, match='no passphrase'):
        load_key(path)


# -- signing ---------------------------------------------------------------------------------

def test_signed_frame_accepted_and_its_replay_refused():
    shore, boat, _ = pair()
    frame = heartbeat(shore)
    assert [m.get_type() for m in boat.receive(frame)] == ['HEARTBEAT']
    assert boat.receive(frame) == []
    assert boat.dropped['replayed'] == 1
    assert [m.get_type() for m in boat.receive(heartbeat(shore))] == ['HEARTBEAT']


def test_unsigned_mavlink1_and_mavlink2_frames_refused():
    _, boat, _ = pair()
    plain = mavlink.MAVLink(None, 255, 190)
    msg = plain.heartbeat_encode(mavlink.MAV_TYPE_GCS, 0, 0, 0, 0)
    assert boat.receive(bytes(msg.pack(plain))) == []
    assert boat.receive(bytes(msg.pack(plain, force_mavlink1=True))) == []
    assert boat.dropped['unsigned'] == 2 and boat.accepted == 0


def test_wrong_key_refused_and_does_not_lock_out_the_real_sender():
    clock = Clock()
    shore, boat, _ = pair(clock)
    forger = SignedLink(OTHER_KEY, 255, 190, link_id=1, wall_clock=lambda: clock() + 3600)
    assert boat.receive(heartbeat(forger)) == []
    assert boat.dropped['bad_signature'] == 1
    # the forged frame's far-future timestamp must not make the real frames look replayed
    assert len(boat.receive(heartbeat(shore))) == 1


def test_altered_frame_refused():
    shore, boat, _ = pair()
    frame = bytearray(shore.pack(shore.mav.manual_control_encode(1, 0, 0, 500, 0, 0)))
    frame[10] ^= 0x01      # a payload bit: CRC no longer matches
    assert boat.receive(bytes(frame)) == []
    assert boat.dropped['malformed'] + boat.dropped['bad_signature'] == 1


def test_new_stream_a_minute_old_is_stale():
    clock = Clock()
    _, boat, _ = pair(clock)
    old = SignedLink(KEY, 255, 190, link_id=7, wall_clock=lambda: clock() - 120.0)
    assert boat.receive(heartbeat(old)) == []
    assert boat.dropped['stale'] == 1


def test_frames_held_back_are_stale_without_synchronised_clocks():
    clock = Clock()
    # the shore's clock is 30 s behind the boat's: fine while transit times stay steady
    shore = SignedLink(KEY, 255, 190, link_id=1, wall_clock=lambda: clock() - 30.0)
    boat = SignedLink(KEY, 1, 1, wall_clock=clock, max_delay_s=1.0)
    assert len(boat.receive(heartbeat(shore))) == 1
    clock.t += 0.1
    held = heartbeat(shore)     # an attacker blocks this frame ...
    clock.t += 5.0              # ... and releases it 5 s later
    assert boat.receive(held) == []
    assert boat.dropped['stale'] == 1
    assert len(boat.receive(heartbeat(shore))) == 1


def test_timestamps_persist_so_a_restart_cannot_be_replayed(tmp_path):
    store = TimestampStore(tmp_path / 'ts.json')
    clock = Clock()
    shore, boat, _ = pair(clock, store=store)
    arm = shore.pack(shore.mav.command_long_encode(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert len(boat.receive(arm)) == 1       # a command is saved before it is returned
    assert stat.S_IMODE(os.stat(store.path).st_mode) == 0o600
    restarted = SignedLink(KEY, 1, 1, store=store, wall_clock=clock)
    assert restarted.receive(arm) == []
    assert restarted.dropped['replayed'] == 1
    assert restarted.timestamp > boat.timestamp - 1
    assert len(restarted.receive(heartbeat(shore))) == 1


def test_corrupt_timestamp_file_is_an_error_not_a_reset(tmp_path):
    path = tmp_path / 'ts.json'
    path.write_text('{not json')
    with pytest.raises(ValueError, match='timestamp file'):
        SignedLink(KEY, 1, 1, store=TimestampStore(path))


def test_our_timestamp_follows_the_wall_clock():
    clock = Clock()
    link = SignedLink(KEY, 1, 1, wall_clock=clock)
    clock.t += 10.0
    link.pack(link.mav.heartbeat_encode(11, 0, 0, 0, 0))
    assert link.timestamp >= mavlink_timestamp(clock.t)


# -- the boat's protocol ---------------------------------------------------------------------

def decoded(link, msg):
    receiver = SignedLink(KEY, 9, 9, wall_clock=link.wall_clock)
    return receiver.receive(link.pack(msg))[0]


def protocol():
    shore, boat, clock = pair()
    return shore, boat, BoatProtocol(boat.mav, BoatLinkConfig(system_id=1))


def test_gcs_heartbeat_is_the_shore_heartbeat_other_types_are_not():
    shore, _, proto = protocol()
    m = shore.mav
    assert proto.handle(decoded(shore, m.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0))) \
        == [ShoreHeartbeat(255, 190)]
    assert proto.handle(decoded(shore, m.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, 3, 0,
                                                          0, 0))) == []


def test_arm_is_a_rearm_request_disarm_and_termination_are_kills():
    shore, _, proto = protocol()
    m = shore.mav
    arm = proto.handle(decoded(shore, m.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0,
                                                            0)))
    assert arm == [RearmRequest(255, 190, 400)]
    disarm = proto.handle(decoded(shore, m.command_long_encode(1, 0, 400, 0, 0, 0, 0, 0, 0, 0,
                                                               0)))
    assert isinstance(disarm[0], KillRequest)
    assert disarm[1].message.result == mavlink.MAV_RESULT_ACCEPTED
    term = proto.handle(decoded(shore, m.command_long_encode(1, 0, 185, 0, 1, 0, 0, 0, 0, 0,
                                                             0)))
    assert isinstance(term[0], KillRequest)


def test_commands_for_another_system_are_ignored():
    shore, _, proto = protocol()
    m = shore.mav
    assert proto.handle(decoded(shore, m.command_long_encode(2, 0, 400, 0, 1, 0, 0, 0, 0, 0,
                                                             0))) == []
    assert proto.handle(decoded(shore, m.manual_control_encode(2, 1000, 0, 500, 0, 0))) == []


def test_refused_rearm_is_a_denied_ack_and_a_statustext_naming_the_blockers():
    shore, _, proto = protocol()
    request = RearmRequest(255, 190, 400)
    why = 'rearm refused: shore relay open (no power on motors and stepper controllers)'
    out = proto.rearm_result(request, False, why)
    assert out[0].result == mavlink.MAV_RESULT_DENIED
    view = ShoreView(boat_system_id=1)
    boat = SignedLink(KEY, 1, 1)
    station = SignedLink(KEY, 255, 190)
    for msg in out[1:]:
        for got in station.receive(boat.pack(msg)):
            view.on_message(got, 0.0)
    assert view.statustext[-1][2] == why
    assert view.rearm_blockers == (why[len('rearm refused: '):],)


def test_loss_is_counted_from_sequence_gaps():
    boat = SignedLink(KEY, 1, 1)
    station = SignedLink(KEY, 255, 190)
    view = ShoreView(boat_system_id=1)
    for i in range(300):            # across the 8-bit sequence wrap
        frame = boat.pack(boat.mav.heartbeat_encode(11, 0, 0, 0, 0))
        if i % 10 == 5:
            continue                # 10 % lost on the way
        for got in station.receive(frame):
            view.on_message(got, float(i))
    assert view.frames_lost == 30
    assert view.snapshot(300.0).loss == pytest.approx(0.1, abs=0.02)


def test_long_statustext_is_chunked_and_joined_again():
    boat = SignedLink(KEY, 1, 1)
    station = SignedLink(KEY, 255, 190)
    text = 'KILLED: ' + '; '.join(f'cause number {i} with words' for i in range(6))
    view = ShoreView(boat_system_id=1)
    for msg in statustext_messages(boat.mav, 4, text, text_id=3):
        for got in station.receive(boat.pack(msg)):
            view.on_message(got, 1.0)
    assert view.statustext[-1][2] == text
    assert len(view.kill_causes) == 6


def test_statustext_with_a_lost_chunk_is_marked_and_not_read_for_causes():
    boat = SignedLink(KEY, 1, 1)
    station = SignedLink(KEY, 255, 190)
    text = 'KILLED: ' + '; '.join(f'cause number {i} with words' for i in range(6))
    view = ShoreView(boat_system_id=1)
    for msg in statustext_messages(boat.mav, 4, text, text_id=3)[:1] + \
            statustext_messages(boat.mav, 4, text, text_id=3)[2:]:
        for got in station.receive(boat.pack(msg)):
            view.on_message(got, 1.0)
    assert '[...]' in view.statustext[-1][2]
    assert view.kill_causes == ()


def test_relay_reports_by_named_value_and_by_set_relay_command():
    shore, _, proto = protocol()
    m = shore.mav
    assert proto.handle(decoded(shore, m.named_value_int_encode(0, b'RELAY', 1))) \
        == [RelayReport(True)]
    out = proto.handle(decoded(shore, m.command_long_encode(1, 0, 181, 0, 0, 0, 0, 0, 0, 0,
                                                            0)))
    assert out[0] == RelayReport(False)


def test_timesync_is_answered_with_our_clock():
    shore, _, proto = protocol()
    (reply,) = proto.handle(decoded(shore, shore.mav.timesync_encode(0, 12345)), now_ns=999)
    assert isinstance(reply, Reply)
    assert (reply.message.tc1, reply.message.ts1) == (999, 12345)


# -- the neutral-first rule ------------------------------------------------------------------

def test_no_motion_after_a_kill_until_neutral_after_the_rearm():
    gate = DriveGate(neutral_band=0.05)
    assert gate.filter(0.5, 0.0).surge == 0.0           # killed at start
    gate.on_kill_state(False)                            # re-armed
    held = gate.filter(0.5, 0.0)                         # stick still pushed: held
    assert (held.surge, held.held) == (0.0, DriveGate.WAIT_NEUTRAL)
    assert gate.filter(0.02, -0.01) == DriveCommand(0.0, 0.0)   # neutral (dead band)
    assert gate.filter(0.5, 0.2) == DriveCommand(0.5, 0.2)      # a later command moves
    gate.on_kill_state(True)
    assert gate.filter(0.5, 0.2).surge == 0.0
    gate.on_kill_state(False)
    assert gate.filter(0.5, 0.2).held                    # again neutral first
    assert gate.held == 4                                # every non-neutral one held


def test_neutral_before_the_rearm_does_not_count():
    gate = DriveGate()
    gate.filter(0.0, 0.0)                                # neutral while killed
    gate.on_kill_state(False)
    assert gate.filter(0.6, 0.0).held                    # needs a neutral after the re-arm


def test_manual_control_maps_x_to_surge_and_r_to_rep103_yaw():
    shore, _, proto = protocol()
    proto.gate.on_kill_state(False)
    proto.handle(decoded(shore, shore.mav.manual_control_encode(1, 0, 0, 500, 0, 0)))
    (cmd,) = proto.handle(decoded(shore, shore.mav.manual_control_encode(1, 400, 0, 500, 250,
                                                                         0)))
    assert cmd == DriveCommand(0.4, -0.25)


# -- telemetry -------------------------------------------------------------------------------

def test_heartbeat_carries_the_armed_flag_and_the_boat_type():
    boat = SignedLink(KEY, 1, 1)
    msgs = telemetry_messages(boat.mav, BoatStatus(killed=False, heading_deg=270.0,
                                                   detents=(2, 3)), boot_ms=5)
    hb = msgs[0]
    assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    attitude = next(m for m in msgs if m.get_type() == 'ATTITUDE')
    assert attitude.yaw == pytest.approx(-math.pi / 2)
    killed = telemetry_messages(boat.mav, BoatStatus(killed=True), 5)[0]
    assert not killed.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_telemetry_astern_packs_and_shows_zero_throttle():
    # Regression: astern detents gave a negative VFR_HUD throttle (a uint16), and packing
    # it raised struct.error in the link node's telemetry timer, which ended the node.
    boat = SignedLink(KEY, 1, 1)
    for detents in ((-2, -2), (-1, 0), (5, 5)):
        msgs = telemetry_messages(boat.mav, BoatStatus(killed=False, heading_deg=10.0,
                                                       detents=detents), boot_ms=5)
        hud = next(m for m in msgs if m.get_type() == 'VFR_HUD')
        assert 0 <= hud.throttle <= 100
        assert all(boat.pack(m) for m in msgs)
    assert hud.throttle == 100


def test_horizon_attitude_signs():
    level = horizon_attitude([(0, 240), (639, 240)], fy=500, cy=240)
    assert level == pytest.approx((0.0, 0.0))
    roll, _ = horizon_attitude([(0, 260), (639, 220)], fy=500, cy=240)
    assert roll > 0          # rolled to starboard: the horizon rises to the right
    _, pitch = horizon_attitude([(0, 290), (639, 290)], fy=500, cy=240)
    assert pitch == pytest.approx(math.atan(50 / 500))
    assert horizon_attitude([(5, 1)], fy=500, cy=240) is None


def test_scan_becomes_clockwise_sectors_and_back():
    # 61 bearings from +30 deg (left) to -30 deg (right); an obstacle 12 m at 20 deg right
    n = 61
    angle_min, inc = math.radians(-30), math.radians(1)
    ranges = [math.inf] * n
    ranges[10] = 12.0        # angle -20 deg = 20 deg clockwise from ahead
    fields = scan_to_sectors(angle_min, inc, ranges, range_max=100.0)
    bearings = sectors_to_bearings(fields)
    near = [(b, d) for b, d in bearings if math.isfinite(d)]
    assert len(near) == 1
    assert near[0][0] == pytest.approx(20.0, abs=1.0)
    assert near[0][1] == pytest.approx(12.0)
    assert bearings[0][0] < -29 and all(math.isinf(d) for b, d in bearings if b < 0)
