"""The simulated compass: stream contents, fault outcomes, recorded fixtures, pty, CLI."""

import json
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import time

import pytest
import serial

from watercraft_control.core import compass
from watercraft_control.core import nmea
from watercraft_control.sim import compass_sim
from watercraft_control.sim.compass_sim import CompassSimulator
from watercraft_control.sim.compass_sim import CompassStream
from watercraft_control.sim.compass_sim import ConstantHeading
from watercraft_control.sim.compass_sim import Faults
from watercraft_control.sim.compass_sim import RecordedProfile
from watercraft_control.sim.compass_sim import SteadyTurn
from watercraft_msgs_py.testing import wait_for

DATA = Path(__file__).parent / 'data' / 'compass'
ALL_FAULTS = Faults(bad_checksum=0.05, truncated=0.05, garbage=0.05, binary=0.05,
                    overlong=0.05, dropout=0.05, disconnect_every_s=2.0, disconnect_for_s=0.3)


def _decode_in_random_chunks(data, seed):
    rng = random.Random(seed)
    decoder = nmea.HeadingDecoder()
    out, position = [], 0
    while position < len(data):
        step = rng.randint(1, 97)
        out += decoder.feed(data[position:position + step])
        position += step
    decoder.reset()     # end of the recording: a cut line left open is counted as truncated
    return decoder, out


# ----------------------------------------------------------------------------- profiles

def test_profiles():
    assert ConstantHeading(370.0)(5.0) == pytest.approx(10.0)
    turn = SteadyTurn(350.0, 4.0)
    assert turn(0.0) == pytest.approx(350.0)
    assert turn(5.0) == pytest.approx(10.0)                  # through north
    assert SteadyTurn(10.0, -4.0)(5.0) == pytest.approx(350.0)


def test_recorded_profile_interpolates_the_short_way_and_loops():
    profile = RecordedProfile(DATA / 'turn_profile.txt')
    assert profile(0.0) == pytest.approx(350.0)
    assert profile(3.0) == pytest.approx(359.0)              # 356 -> 2 through north
    assert profile(3.5) == pytest.approx(0.5)
    assert profile(9.0) == pytest.approx(1.0)                # 4 -> 358 backwards
    assert profile(10.0 + 3.0) == pytest.approx(359.0)       # loops
    held = RecordedProfile(DATA / 'turn_profile.txt', loop=False)
    assert held(50.0) == pytest.approx(358.0)


@pytest.mark.parametrize('text, message', [
    ('', 'no heading rows'), ('0 1 2\n', 'expected'), ('1 10\n0 20\n', 'increase')])
def test_recorded_profile_refuses_bad_files(tmp_path, text, message):
    path = tmp_path / 'bad.txt'
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        RecordedProfile(path)


# ----------------------------------------------------------------------------- stream

def test_fault_free_stream_says_what_the_profile_says():
    stream = CompassStream(SteadyTurn(355.0, 10.0), rate_hz=10.0,
                           sentences=('HDG', 'HDM', 'HDT'), talker='HE',
                           deviation_deg=2.0, variation_deg=-5.0)
    decoder = nmea.HeadingDecoder()
    for index in range(20):
        tick = stream.tick(index)
        sentences = decoder.feed(b''.join(tick.chunks))
        assert [s.sentence_id for s in sentences] == ['HDG', 'HDM', 'HDT']
        assert all(s.talker == 'HE' for s in sentences)
        true = SteadyTurn(355.0, 10.0)(index / 10.0)
        for sentence in sentences:
            for reference, want in (('true', true), ('magnetic', true + 5.0)):
                got = compass.corrected_heading_deg(sentence, reference, -5.0)
                assert abs((got - want + 180.0) % 360.0 - 180.0) <= 0.05 + 1e-9
        assert sentences[0].deviation_deg == 2.0 and sentences[0].variation_deg == -5.0
    assert decoder.counts == {}


def test_unprogrammed_and_short_hdg_forms():
    plain = CompassStream(ConstantHeading(12.0)).tick(0).chunks[0]
    assert plain == nmea.format_sentence('HCHDG,12.0,,,,')
    short = CompassStream(ConstantHeading(12.0), short_hdg=True).tick(0).chunks[0]
    assert short == nmea.format_sentence('HCHDG,12.0,')


def test_heading_rounding_to_360_is_sent_as_0():
    [chunk] = CompassStream(ConstantHeading(359.97), sentences=('HDT',)).tick(0).chunks
    assert chunk == nmea.format_sentence('HCHDT,0.0,T')


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_every_fault_kind_has_exactly_the_predicted_outcome(tmp_path, seed):
    stream = CompassStream(SteadyTurn(300.0, 7.0), rate_hz=10.0,
                           sentences=('HDG', 'HDT', 'HDM'), faults=ALL_FAULTS, seed=seed)
    expected = compass_sim.record_stream(stream, 150, tmp_path / 's.nmea',
                                         tmp_path / 's.json')
    assert set(expected['faults']) == set(compass_sim.FAULT_KINDS) | {'disconnect'}
    decoder, out = _decode_in_random_chunks((tmp_path / 's.nmea').read_bytes(), seed)
    assert [[s.sentence_id, s.heading_deg] for s in out] == \
        [entry[:2] for entry in expected['valid']]
    assert decoder.counts == expected['rejects']
    assert json.loads((tmp_path / 's.json').read_text()) == expected


def test_same_seed_same_stream():
    def make():
        stream = CompassStream(ConstantHeading(1.0), faults=ALL_FAULTS, seed=42)
        return [stream.tick(i).chunks for i in range(100)]
    assert make() == make()


def test_bad_stream_settings_are_refused():
    with pytest.raises(ValueError, match='unknown sentence'):
        CompassStream(ConstantHeading(0), sentences=('RMC',))
    with pytest.raises(ValueError, match='talker'):
        CompassStream(ConstantHeading(0), talker='h1')
    with pytest.raises(ValueError, match='baud'):
        CompassSimulator(baud=4800, rate_hz=20.0, sentences=('HDG', 'HDT'))


# ----------------------------------------------------------------------------- fixtures

@pytest.mark.parametrize('name', ['faults', 'kvh_short'])
def test_recorded_stream_yields_exactly_the_valid_headings(name):
    data = (DATA / f'{name}.nmea').read_bytes()
    expected = json.loads((DATA / f'{name}_expected.json').read_text())
    decoder, out = _decode_in_random_chunks(data, 7)
    assert [[s.sentence_id, s.heading_deg] for s in out] == \
        [entry[:2] for entry in expected['valid']]
    assert decoder.counts == expected['rejects']
    # And the headings mean the profile's: within the 0.1 degree of the printed field.
    for sentence, (_, _, true) in zip(out, expected['valid']):
        got = compass.corrected_heading_deg(sentence, 'true', expected['variation_deg'] or 0.0)
        assert abs((got - true + 180.0) % 360.0 - 180.0) <= 0.05 + 1e-6


def test_main_fixture_holds_every_fault_kind():
    expected = json.loads((DATA / 'faults_expected.json').read_text())
    assert set(expected['faults']) == set(compass_sim.FAULT_KINDS) | {'disconnect'}
    assert all(count >= 2 for count in expected['faults'].values())
    kinds = {nmea.GARBAGE, nmea.TOO_LONG, nmea.TRUNCATED, nmea.BINARY, nmea.BAD_CHECKSUM,
             nmea.MISSING_CHECKSUM}
    assert set(expected['rejects']) == kinds
    ids = {entry[0] for entry in expected['valid']}
    assert ids == {'HDG', 'HDM', 'HDT'}


# ----------------------------------------------------------------------------- the pty

def _read_lines(port, count, timeout_s):
    framer = nmea.NmeaFramer()
    lines, deadline = [], time.monotonic() + timeout_s
    while len(lines) < count and time.monotonic() < deadline:
        lines += framer.feed(port.read(max(1, port.in_waiting)))
    return lines


def test_simulator_on_a_pty_paces_at_rate_and_baud(tmp_path):
    link = str(tmp_path / 'dev' / 'compass')
    with CompassSimulator(link=link, baud=4800, rate_hz=10.0, profile=ConstantHeading(90.0),
                          sentences=('HDT',)) as sim:
        assert os.path.islink(link) and sim.port == link
        with serial.Serial(link, 4800, timeout=0.1) as port:
            port.reset_input_buffer()
            start = time.monotonic()
            lines = _read_lines(port, 6, 5.0)
            elapsed = time.monotonic() - start
    assert lines[-5:] == ['$HCHDT,90.0,T*' + f'{nmea.checksum("HCHDT,90.0,T"):02X}'] * 5
    # Paced, never faster than the rate: 5 more ticks take at least 0.5 s.
    assert elapsed >= 0.45
    assert not os.path.lexists(link)          # stop() removes the device and its link
    assert all(r.sentence_id == 'HDT' and r.heading_deg == 90.0 for r in sim.sent)


def test_simulator_unplug_and_plug(tmp_path):
    link = str(tmp_path / 'compass')
    with CompassSimulator(link=link, baud=19200, rate_hz=20.0) as sim:
        wait_for(lambda: len(sim.sent) >= 2, 3.0, description='sending')
        sim.unplug()
        assert not os.path.lexists(link) and not sim.plugged
        sent = len(sim.sent)
        ticks = sim.ticks
        wait_for(lambda: sim.ticks >= ticks + 3, 3.0, description='ticks while away')
        assert len(sim.sent) == sent                  # nothing reaches a missing device
        sim.plug()
        assert os.path.islink(link)
        wait_for(lambda: len(sim.sent) > sent, 3.0, description='sending again')
        assert sim.disconnects == 1


def test_nobody_reading_does_not_block_or_store_seconds_of_old_sentences(tmp_path):
    link = str(tmp_path / 'compass')
    with CompassSimulator(link=link, baud=38400, rate_hz=100.0, sentences=('HDT',),
                          profile=SteadyTurn(0.0, 10.0)) as sim:
        wait_for(lambda: sim.ticks >= 250, 10.0, description='2.5 s of output')
        with serial.Serial(link, 38400, timeout=0) as port:
            backlog = port.read(1 << 20)
    # At most about one second's worth (baud / 10 bytes) plus a tick is kept unread.
    assert len(backlog) <= 38400 / 10 + 64
    assert not sim._thread.is_alive()


def test_scheduled_disconnects_on_the_pty(tmp_path):
    link = str(tmp_path / 'compass')
    faults = Faults(disconnect_every_s=0.3, disconnect_for_s=0.2)
    with CompassSimulator(link=link, baud=19200, rate_hz=20.0, faults=faults) as sim:
        wait_for(lambda: sim.disconnects >= 2, 5.0, description='two disconnects')
        assert sim.faults_sent['disconnect'] >= 2


# ----------------------------------------------------------------------------- CLI

def _watercraft():
    exe = shutil.which('watercraft', path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, '-m', 'watercraft_vision.tools.cli']


def test_cli_record_writes_stream_and_expected(tmp_path):
    from watercraft_vision.tools.cli import main

    out, exp = tmp_path / 'x.nmea', tmp_path / 'x.json'
    status = main(['sim', 'compass', '--record', str(out), '--expected', str(exp),
                   '--sentences', 'hdt,HDM', '--heading', '10', '--rate', '5',
                   '--duration', '2', '--bad-checksum', '0.5', '--seed', '1'])
    assert status == 0
    expected = json.loads(exp.read_text())
    decoder, sentences = _decode_in_random_chunks(out.read_bytes(), 0)
    assert len(sentences) == len(expected['valid']) > 0
    assert decoder.counts == expected['rejects'] and expected['rejects']['bad_checksum'] > 0


def test_cli_refuses_bad_settings(capsys):
    from watercraft_vision.tools.cli import main

    assert main(['sim', 'compass', '--sentences', 'XYZ', '--record', os.devnull]) == 2
    assert 'unknown sentence' in capsys.readouterr().err
    assert main(['sim', 'compass', '--garbage', '0.8', '--dropout', '0.8']) == 2


@pytest.mark.slow
def test_cli_compass_on_a_pty_until_sigint(tmp_path):
    link = str(tmp_path / 'compass')
    proc = subprocess.Popen(
        _watercraft() + ['sim', 'compass', '--link', link, '--baud', '19200', '--rate', '20',
                         '--sentences', 'HDG,HDT', '--heading', '123.4', '--variation', '-2'],
        stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: os.path.islink(link) or proc.poll() is not None, 20.0,
                 description='pty link')
        with serial.Serial(link, 19200, timeout=0.1) as port:
            lines = _read_lines(port, 6, 5.0)
        parsed = [nmea.parse_sentence(line) for line in lines[1:]]
        assert {s.sentence_id for s in parsed} == {'HDG', 'HDT'}
        for sentence in parsed:
            assert compass.corrected_heading_deg(sentence, 'true') == pytest.approx(123.4)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert 'valid sentences' in err
    assert not os.path.lexists(link)


def test_fixture_is_what_the_simulator_makes_today(tmp_path):
    """The command in test/data/compass/README.md remakes faults.nmea byte for byte."""
    from watercraft_vision.tools.cli import main

    out, exp = tmp_path / 'f.nmea', tmp_path / 'f.json'
    assert main(['sim', 'compass', '--record', str(out), '--expected', str(exp),
                 '--sentences', 'HDG,HDT,HDM', '--profile', str(DATA / 'turn_profile.txt'),
                 '--rate', '10', '--duration', '10', '--seed', '7', '--bad-checksum', '0.05',
                 '--truncated', '0.06', '--garbage', '0.05', '--binary', '0.05',
                 '--overlong', '0.05', '--dropout', '0.05', '--disconnect-every', '3.5',
                 '--disconnect-for', '0.5', '--variation', '-12.2',
                 '--deviation', '1.5']) == 0
    assert out.read_bytes() == (DATA / 'faults.nmea').read_bytes()
    assert json.loads(exp.read_text()) == json.loads((DATA / 'faults_expected.json').read_text())
