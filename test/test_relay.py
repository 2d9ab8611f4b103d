"""Relay sensing: modem-status pins on a fake port and on pyserial's loop://, lost ports."""

import threading

import pytest
import serial

from watercraft_control.core.relay import check_pin
from watercraft_control.core.relay import open_relay_port
from watercraft_control.core.relay import read_relay
from watercraft_control.core.relay import RelayMonitor
from watercraft_control.core.relay import RelayTopicInput
from watercraft_msgs_py.testing import wait_for


class FakePort:
    """A port with modem-status attributes; ``lost`` makes every read raise as a pulled cable."""

    def __init__(self, cts=False, dsr=False, cd=False):
        self._lines = {'cts': cts, 'dsr': dsr, 'cd': cd}
        self.lost = False
        self.closed = False

    def set(self, pin, value):
        self._lines[pin] = value

    def _read(self, pin):
        if self.lost:
            raise serial.SerialException('device reports readiness to read but returned no data')
        return self._lines[pin]

    cts = property(lambda self: self._read('cts'))
    dsr = property(lambda self: self._read('dsr'))
    cd = property(lambda self: self._read('cd'))

    def close(self):
        self.closed = True


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.mark.parametrize('pin', ['cts', 'dsr', 'cd'])
def test_read_relay_each_pin(pin):
    port = FakePort()
    assert read_relay(port, pin) is False
    port.set(pin, True)
    assert read_relay(port, pin) is True
    assert read_relay(port, pin, invert=True) is False


def test_read_relay_reads_only_its_pin():
    port = FakePort(cts=True)
    assert read_relay(port, 'dsr') is False


def test_check_pin_names():
    assert check_pin('CTS') == 'cts'
    assert check_pin('dcd') == 'cd'
    with pytest.raises(ValueError, match='relay_pin'):
        check_pin('ri')


def test_monitor_reports_first_reading_and_changes_only():
    port = FakePort(cts=True)
    changes = []
    monitor = RelayMonitor(lambda: port, 'cts', on_change=lambda c, r: changes.append(c))
    assert monitor.poll() is True
    assert monitor.poll() is True
    port.set('cts', False)
    assert monitor.poll() is False
    port.set('cts', True)
    assert monitor.poll() is True
    assert changes == [True, False, True]


def test_lost_port_reads_open_and_reopens_after_period():
    clock = FakeClock()
    ports = [FakePort(dsr=True), FakePort(dsr=True)]
    opened = []

    def open_port():
        if not ports:
            raise serial.SerialException('could not open port /dev/ttyUSB9')
        opened.append(ports.pop(0))
        return opened[-1]

    monitor = RelayMonitor(open_port, 'dsr', reopen_period_s=1.0, clock=clock)
    assert monitor.poll() is True
    opened[0].lost = True
    assert monitor.poll() is False
    assert opened[0].closed
    assert 'lost' in monitor.reason
    clock.t = 0.5
    assert monitor.poll() is False          # not yet due for a reopen
    assert len(opened) == 1
    clock.t = 1.0
    assert monitor.poll() is True           # the adapter came back
    assert len(opened) == 2 and monitor.port_open


def test_port_that_cannot_open_reads_open():
    def open_port():
        raise serial.SerialException('[Errno 2] No such file or directory')

    changes = []
    monitor = RelayMonitor(open_port, 'cd', on_change=lambda c, r: changes.append((c, r)))
    assert monitor.poll() is False
    assert changes and changes[0][0] is False and 'cannot be opened' in changes[0][1]
    assert monitor.errors == 1


def test_loop_url_cts_follows_rts():
    # pyserial's loop:// wires RTS to CTS and DTR to DSR, like the relay's sense loop.
    port = open_relay_port('loop://')
    try:
        assert read_relay(port, 'cts') is True
        assert read_relay(port, 'dsr') is True
        port.rts = False                   # the relay contact opens the loop
        assert read_relay(port, 'cts') is False
        assert read_relay(port, 'dsr') is True
    finally:
        port.close()


def test_monitor_thread_calls_back_on_change():
    port = FakePort(cts=True)
    seen = []
    event = threading.Event()

    def on_change(closed, reason):
        seen.append(closed)
        if closed is False:
            event.set()

    monitor = RelayMonitor(lambda: port, 'cts', on_change=on_change, poll_period_s=0.005)
    monitor.start()
    try:
        wait_for(lambda: seen == [True], 2.0, description='first reading')
        port.set('cts', False)
        assert event.wait(2.0)
        assert seen == [True, False]
    finally:
        monitor.stop()
    assert port.closed


def test_monitor_survives_a_failing_callback():
    port = FakePort(cts=True)
    calls = []

    def on_change(closed, reason):
        calls.append(closed)
        raise RuntimeError('bad callback')

    monitor = RelayMonitor(lambda: port, 'cts', on_change=on_change, poll_period_s=0.005)
    monitor.start()
    try:
        wait_for(lambda: calls, 2.0)
        port.set('cts', False)
        wait_for(lambda: len(calls) == 2, 2.0, description='second change after a failure')
    finally:
        monitor.stop()
    assert 'bad callback' in monitor.last_error


def test_topic_input_unknown_then_latest():
    relay = RelayTopicInput()
    assert relay.state(0.0) is None
    assert relay.on_message(0.0, True) is True
    assert relay.state(100.0) is True       # no timeout: latched state holds
    assert relay.on_message(1.0, False) is False


def test_topic_input_stale_reads_open():
    relay = RelayTopicInput(timeout_s=0.5)
    relay.on_message(0.0, True)
    assert relay.state(0.5) is True
    assert relay.state(0.51) is False
    assert relay.stale(0.51)


def test_topic_input_bad_timeout():
    with pytest.raises(ValueError):
        RelayTopicInput(timeout_s=-1.0)
