"""The reconnecting line reader: absent device, lines handed over, loss, reattach, stop."""

import threading

import pytest
import serial

from watercraft_control.core import serial_lines
from watercraft_control.core.serial_lines import LineSplitter
from watercraft_control.core.serial_lines import SerialLineReader
from watercraft_control.sim.pty_device import PtyDevice
from watercraft_msgs_py.testing import wait_for


class Recorder:
    """Collects lines and states from the reader thread."""

    def __init__(self):
        self.lines = []
        self.states = []
        self.lock = threading.Lock()

    def on_line(self, line, stamp):
        with self.lock:
            self.lines.append((line, stamp))

    def on_state(self, state, detail):
        with self.lock:
            self.states.append((state, detail))

    def texts(self):
        with self.lock:
            return [line for line, _ in self.lines]

    def state_names(self):
        with self.lock:
            return [state for state, _ in self.states]


@pytest.fixture
def stop_readers():
    readers = []
    yield readers.append
    for reader in readers:
        reader.stop()


def test_line_splitter():
    splitter = LineSplitter(max_chars=10)
    assert splitter.feed(b'ab\r\ncd\n\nef') == ['ab', 'cd']
    assert splitter.feed(b'g\r') == ['efg']
    assert splitter.feed(b'0123456789ABC\r\nok\r\n') == ['ok']
    assert splitter.dropped == 1
    splitter.feed(b'partial')
    splitter.reset()
    assert splitter.feed(b'\r\n') == []


def test_lines_over_loop_are_handed_over_in_order(stop_readers):
    rec = Recorder()
    ports = []

    def open_loop():
        port = serial.serial_for_url('loop://', timeout=0.05)
        ports.append(port)
        return port

    reader = SerialLineReader(open_loop, rec.on_line, rec.on_state)
    stop_readers(reader)
    reader.start()
    wait_for(lambda: reader.state == serial_lines.OPEN, 2.0, description='open')
    ports[0].write(b'one\r\ntwo\r\nthr')
    ports[0].write(b'ee\r\n')
    wait_for(lambda: len(rec.texts()) == 3, 2.0, description='three lines')
    assert rec.texts() == ['one', 'two', 'three']
    stamps = [stamp for _, stamp in rec.lines]
    assert stamps == sorted(stamps)
    assert reader.stop() and reader.state == serial_lines.CLOSED
    assert rec.state_names() == [serial_lines.OPEN, serial_lines.CLOSED]


def test_absent_device_at_start_then_attach_with_backoff(stop_readers):
    rec = Recorder()
    attempts = []
    present = threading.Event()

    def open_port():
        attempts.append(1)
        if not present.is_set():
            raise serial.SerialException('[Errno 2] could not open port /dev/ttyUSB9')
        return serial.serial_for_url('loop://', timeout=0.05)

    reader = SerialLineReader(open_port, rec.on_line, rec.on_state, backoff_s=0.01,
                              max_backoff_s=0.05)
    stop_readers(reader)
    reader.start()
    wait_for(lambda: len(attempts) >= 4, 3.0, description='retries')
    assert reader.state == serial_lines.ABSENT
    assert 'could not open' in reader.detail
    # One ABSENT report however many retries: states are reported on change only.
    assert rec.state_names() == [serial_lines.ABSENT]
    present.set()
    wait_for(lambda: reader.state == serial_lines.OPEN, 2.0, description='attach')
    assert rec.state_names() == [serial_lines.ABSENT, serial_lines.OPEN]
    assert reader.opens == 1


class DyingPort:
    """Gives some bytes, then fails as a pulled USB adapter does."""

    def __init__(self, data, error):
        self.data = bytearray(data)
        self.error = error
        self.closed = False

    @property
    def in_waiting(self):
        return len(self.data)

    def read(self, size=1):
        if not self.data:
            raise self.error
        chunk = bytes(self.data[:size])
        del self.data[:size]
        return chunk

    def close(self):
        self.closed = True


@pytest.mark.parametrize('error', [
    serial.SerialException('device reports readiness to read but returned no data'),
    OSError(5, 'Input/output error'),
])
def test_lost_device_is_reported_and_reopened(error, stop_readers):
    rec = Recorder()
    ports = []

    def open_port():
        port = DyingPort(b'a\r\nb\r\npart', error) if not ports else \
            serial.serial_for_url('loop://', timeout=0.05)
        ports.append(port)
        return port

    reader = SerialLineReader(open_port, rec.on_line, rec.on_state, backoff_s=0.01)
    stop_readers(reader)
    reader.start()
    wait_for(lambda: reader.opens == 2 and reader.state == serial_lines.OPEN, 2.0,
             description='reopened')
    assert rec.texts() == ['a', 'b']          # the partial line died with the device
    assert rec.state_names()[:3] == [serial_lines.OPEN, serial_lines.LOST, serial_lines.OPEN]
    lost_detail = rec.states[1][1]
    assert type(error).__name__ in lost_detail and str(error.args[-1]) in lost_detail
    assert ports[0].closed and reader.losses == 1
    ports[1].write(b'c\r\n')
    wait_for(lambda: rec.texts() == ['a', 'b', 'c'], 2.0, description='line after reopen')


def test_callback_errors_do_not_end_the_reader(stop_readers):
    port = serial.serial_for_url('loop://', timeout=0.05)
    seen = []

    def on_line(line, stamp):
        seen.append(line)
        if line == 'boom':
            raise RuntimeError('owner bug')

    reader = SerialLineReader(lambda: port, on_line, lambda s, d: 1 / 0)
    stop_readers(reader)
    reader.start()
    wait_for(lambda: reader.state == serial_lines.OPEN, 2.0, description='open')
    port.write(b'boom\r\nafter\r\n')
    wait_for(lambda: seen == ['boom', 'after'], 2.0, description='both lines')
    assert reader.callback_errors >= 2 and reader.running


def test_pty_unplug_and_replug_behind_the_same_link(tmp_path, stop_readers):
    rec = Recorder()
    device = PtyDevice(link=str(tmp_path / 'compass'), baud=19200)
    try:
        reader = SerialLineReader(serial_lines.serial_opener(device.port, 19200, 0.05),
                                  rec.on_line, rec.on_state, backoff_s=0.05,
                                  max_backoff_s=0.2)
        stop_readers(reader)
        reader.start()
        wait_for(lambda: reader.state == serial_lines.OPEN, 3.0, description='open')
        device.write(b'$first\r\n')
        wait_for(lambda: rec.texts() == ['$first'], 2.0, description='first line')
        device.unplug()
        wait_for(lambda: serial_lines.LOST in rec.state_names(), 2.0, description='lost')
        wait_for(lambda: reader.state == serial_lines.ABSENT, 2.0, description='absent')
        device.plug()
        wait_for(lambda: reader.state == serial_lines.OPEN, 2.0, description='reattached')
        device.write(b'$second\r\n')
        wait_for(lambda: rec.texts() == ['$first', '$second'], 2.0, description='second')
        assert reader.opens == 2 and reader.losses == 1
    finally:
        device.unplug()


def test_serial_opener_opens_a_pty_8n1(tmp_path):
    device = PtyDevice(link=str(tmp_path / 'p'))
    try:
        port = serial_lines.serial_opener(device.port, 19200, 0.1)()
        try:
            assert (port.baudrate, port.bytesize, port.parity, port.stopbits) == \
                (19200, 8, 'N', 1)
            assert port.timeout == 0.1
        finally:
            port.close()
    finally:
        device.unplug()
    with pytest.raises(serial.SerialException):
        serial_lines.serial_opener(str(tmp_path / 'missing'), 4800)()


def test_stop_before_open_and_twice_is_harmless():
    reader = SerialLineReader(lambda: (_ for _ in ()).throw(OSError('absent')),
                              lambda line, stamp: None, backoff_s=0.01)
    assert reader.stop()
    reader = SerialLineReader(lambda: (_ for _ in ()).throw(OSError('absent')),
                              lambda line, stamp: None, backoff_s=5.0)
    reader.start()
    wait_for(lambda: reader.state == serial_lines.ABSENT, 2.0, description='absent')
    assert reader.stop(timeout_s=2.0)       # the 5 s backoff wait is interrupted
    assert reader.stop()
    assert reader.state == serial_lines.CLOSED
