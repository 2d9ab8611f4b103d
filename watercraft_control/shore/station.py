"""The shore station: a MAVLink 2 ground station for the boat, with signing, as a Python API.

``ShoreStation`` owns a UDP socket and one thread.  It sends, every frame signed:

- HEARTBEAT (``MAV_TYPE_GCS``) at ``heartbeat_hz`` (10 Hz by default: the boat's
  ``heartbeat_timeout_s`` is 0.5 s), with the relay state as NAMED_VALUE_INT ``RELAY``
  when the shore senses it (``set_relay``);
- MANUAL_CONTROL at ``drive_hz`` (x = surge, r = yaw, neutral unless ``drive`` was asked);
- COMMAND_LONG ``MAV_CMD_COMPONENT_ARM_DISARM``: ``rearm()`` (arm) and ``kill()`` (disarm),
  repeated until the boat acknowledges them;
- TIMESYNC once a second, for the link's latency.

and keeps the boat's state (``ShoreView``) for ``state()``: a thread-safe, immutable
snapshot.  ``add_listener(callback)`` is called with every accepted message from the boat
(in the station's thread; keep it short), for consoles that show more (e.g. image frames).

Example::

    station = ShoreStation(('192.168.1.20', 14550), load_key(path)).start()
    station.set_relay(True)
    ok, why = station.rearm()
    station.drive(0.4, 0.0)         # surge 40 % ahead
    station.kill()
    station.stop()
"""

import math
import select
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from watercraft_control.core.link.boat import MANUAL_FULL_SCALE
from watercraft_control.core.link.boat import RELAY_VALUE_NAME
from watercraft_control.core.link.shore_view import REFUSED_PREFIX
from watercraft_control.core.link.shore_view import ShoreView
from watercraft_control.core.link.signing import SignedLink
from watercraft_control.core.link.signing import TimestampStore

DEFAULT_BOAT_PORT = 14550                               # as watercraft_control.shore.cli
SHORE_SYSTEM_ID = 255                                   # ground stations' usual id
SHORE_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER
KILL_RETRY_S = 0.05          # a kill is repeated fast until acknowledged
ARM_RETRY_S = 0.3            # an arm waits for the boat's service call before a repeat
TIMESYNC_PERIOD_S = 1.0


def parse_address(text, default_port=DEFAULT_BOAT_PORT):
    """``'host:port'`` or ``'host'`` -> ``(host, port)``; ValueError on a bad port."""
    host, _, port = str(text).rpartition(':')
    if not host:
        return str(text), int(default_port)
    port = int(port)
    if not 0 < port < 65536:
        raise ValueError(f'port {port} out of range in {text!r}')
    return host, port


class _PendingCommand:
    def __init__(self, command, param1, timeout_s):
        self.command = command
        self.param1 = float(param1)
        self.retry_s = ARM_RETRY_S if self.param1 >= 0.5 else KILL_RETRY_S
        self.deadline = time.monotonic() + timeout_s
        self.next_send = 0.0
        self.result = None
        self.text = ''
        self.done = threading.Event()


class ShoreStation:
    """The shore's end of the link (see the module docstring).

    Parameters
    ----------
    boat : (str, int)
        The boat's address and port.
    key : LinkKey
        The shared secret.
    bind : (str, int)
        Local address and port (port 0: any).
    boat_system_id : int
        The boat's MAVLink system id.
    system_id, component_id, link_id : int
        This station's MAVLink ids and signing link id.
    heartbeat_hz, drive_hz : float
        Rates of the heartbeat and of MANUAL_CONTROL.
    timestamp_file : str, optional
        Where the signing timestamps persist (None: memory only).
    relay_closed : bool, optional
        The sensed relay state to report from the start (None: not reported).
    drives : bool
        Send MANUAL_CONTROL (False: a station that only watches, arms and kills, while
        something on the boat commands the motion).
    """

    def __init__(self, boat, key, bind=('0.0.0.0', 0), boat_system_id=1,
                 system_id=SHORE_SYSTEM_ID, component_id=SHORE_COMPONENT_ID, link_id=1,
                 heartbeat_hz=10.0, drive_hz=10.0, timestamp_file=None, relay_closed=None,
                 drives=True):
        for name, rate in (('heartbeat_hz', heartbeat_hz), ('drive_hz', drive_hz)):
            if not math.isfinite(rate) or rate <= 0:
                raise ValueError(f'{name} must be > 0, got {rate!r}')
        self.boat = (str(boat[0]), int(boat[1]))
        self.bind = bind
        self.boat_system_id = int(boat_system_id)
        self.heartbeat_period_s = 1.0 / float(heartbeat_hz)
        self.drive_period_s = 1.0 / float(drive_hz)
        store = TimestampStore(timestamp_file) if timestamp_file else None
        self.link = SignedLink(key, system_id, component_id, link_id=link_id, store=store)
        self.view = ShoreView(boat_system_id)
        self._lock = threading.RLock()
        self._relay = relay_closed
        self.drives = bool(drives)
        self._drive = (0.0, 0.0)
        self._heartbeat_on = True
        self._pending = []
        self._listeners = []
        self._timesync_sent = {}
        self._awaiting_text = None
        self._sock = None
        self._thread = None
        self._running = threading.Event()
        self._wake_r = self._wake_w = None
        self.sent = 0
        self.send_errors = 0

    # -- life cycle ----------------------------------------------------------------------
    def start(self):
        """Open the socket and start the thread; returns self."""
        if self._thread is not None:
            return self
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(self.bind)
        sock.setblocking(False)
        self._sock = sock
        self._wake_r, self._wake_w = socket.socketpair()
        self._running.set()
        self._thread = threading.Thread(target=self._run, name='shore-station', daemon=True)
        self._thread.start()
        return self

    def stop(self):
        """Send neutral once, stop the thread, close the socket (the boat then loses the
        heartbeat and kills itself after its timeout)."""
        if self._thread is None:
            return
        with self._lock:
            self._drive = (0.0, 0.0)
            self._send_manual()
        self._running.clear()
        self._wake()
        self._thread.join(2.0)
        self._thread = None
        self._sock.close()
        self._wake_r.close()
        self._wake_w.close()
        self.link.flush()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def local_address(self):
        return self._sock.getsockname() if self._sock is not None else None

    # -- commands ------------------------------------------------------------------------
    def kill(self, wait_s=0.0):
        """Kill the boat: neutral at once, disarm sent until acknowledged (up to 2 s).

        Returns True if the boat acknowledged within ``wait_s`` (0: do not wait).
        """
        with self._lock:
            self._drive = (0.0, 0.0)
            self._send_manual()
            pending = self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 2.0)
        return pending.done.wait(wait_s) and pending.result == mavlink.MAV_RESULT_ACCEPTED \
            if wait_s > 0 else False

    def rearm(self, timeout_s=3.0):
        """Ask the boat to re-arm; returns ``(ok, message)`` (the blockers when refused)."""
        with self._lock:
            pending = self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout_s)
        if not pending.done.wait(timeout_s):
            return False, f'no answer from the boat within {timeout_s:.1f} s'
        # the boat's STATUSTEXT with the words follows the ACK: wait briefly for it
        deadline = time.monotonic() + 0.5
        while not pending.text and time.monotonic() < deadline:
            time.sleep(0.01)
        ok = pending.result == mavlink.MAV_RESULT_ACCEPTED
        return ok, pending.text or ('armed' if ok else 'rearm refused')

    def set_relay(self, closed):
        """Report the relay as sensed on shore (True = closed); sent at once and with every
        heartbeat."""
        with self._lock:
            self._relay = bool(closed)
            self._send_relay()

    def drive(self, surge, yaw):
        """Drive: ``surge`` and ``yaw`` in [-1, 1] (yaw positive turns left, REP 103)."""
        surge, yaw = float(surge), float(yaw)
        if not (math.isfinite(surge) and math.isfinite(yaw)):
            raise ValueError(f'drive({surge!r}, {yaw!r}): values must be finite')
        with self._lock:
            self._drive = (max(-1.0, min(1.0, surge)), max(-1.0, min(1.0, yaw)))
            self._send_manual()

    def neutral(self):
        self.drive(0.0, 0.0)

    def set_heartbeat(self, on):
        """Stop (False) or resume the heartbeat, as a cut link would (for tests and drills)."""
        with self._lock:
            self._heartbeat_on = bool(on)

    def add_listener(self, callback):
        """Call ``callback(msg)`` with every accepted message from the boat."""
        with self._lock:
            self._listeners.append(callback)

    def state(self):
        """A ShoreSnapshot of the boat's state now (thread-safe)."""
        with self._lock:
            return self.view.snapshot(time.monotonic(), relay_closed=self._relay,
                                      driving=self._drive)

    def counts(self):
        with self._lock:
            values = self.link.counts()
            values.update(sent=self.sent, send_errors=self.send_errors)
            return values

    def wait_for(self, predicate, timeout_s):
        """Wait until ``predicate(state())`` is true; returns the snapshot or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            snap = self.state()
            if predicate(snap):
                return snap
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.01)

    # -- sending (callers hold the lock) -------------------------------------------------
    def _send(self, msg):
        if self._sock is None:
            return
        try:
            self._sock.sendto(self.link.pack(msg), self.boat)
            self.sent += 1
        except OSError:
            # a down interface or unreachable host: the link is lost, the boat kills itself
            self.send_errors += 1

    def _command(self, command, param1, timeout_s):
        pending = _PendingCommand(command, param1, timeout_s)
        self._pending = [p for p in self._pending if p.command != command] + [pending]
        self._send_command(pending)
        self._wake()
        return pending

    def _send_command(self, pending):
        pending.next_send = time.monotonic() + pending.retry_s
        mav = self.link.mav
        self._send(mav.command_long_encode(self.boat_system_id, 0, pending.command, 0,
                                           pending.param1, 0, 0, 0, 0, 0, 0))

    def _send_manual(self):
        if not self.drives:
            return
        surge, yaw = self._drive
        self._send(self.link.mav.manual_control_encode(
            self.boat_system_id, int(round(surge * MANUAL_FULL_SCALE)), 0, 500,
            int(round(-yaw * MANUAL_FULL_SCALE)), 0))

    def _send_relay(self):
        if self._relay is not None:
            self._send(self.link.mav.named_value_int_encode(
                int(time.monotonic() * 1000) & 0xFFFFFFFF, RELAY_VALUE_NAME.encode('ascii'),
                int(self._relay)))

    def _send_heartbeat(self):
        self._send(self.link.mav.heartbeat_encode(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
        self._send_relay()

    def _send_timesync(self):
        now_ns = time.monotonic_ns()
        self._timesync_sent[now_ns] = True
        if len(self._timesync_sent) > 16:
            self._timesync_sent.pop(next(iter(self._timesync_sent)))
        self._send(self.link.mav.timesync_encode(0, now_ns))

    def _wake(self):
        if self._wake_w is not None:
            try:
                self._wake_w.send(b'x')
            except OSError:
                pass

    # -- the thread ----------------------------------------------------------------------
    def _run(self):
        next_heartbeat = next_drive = next_timesync = time.monotonic()
        while self._running.is_set():
            now = time.monotonic()
            with self._lock:
                if now >= next_heartbeat:
                    if self._heartbeat_on:
                        self._send_heartbeat()
                    next_heartbeat += self.heartbeat_period_s
                    if next_heartbeat < now:
                        next_heartbeat = now + self.heartbeat_period_s
                if now >= next_drive:
                    if self._heartbeat_on:
                        self._send_manual()
                    next_drive = max(next_drive + self.drive_period_s, now)
                if now >= next_timesync:
                    self._send_timesync()
                    next_timesync = now + TIMESYNC_PERIOD_S
                wake_at = min(next_heartbeat, next_drive, next_timesync)
                for pending in list(self._pending):
                    if pending.done.is_set():
                        self._pending.remove(pending)
                    elif now >= pending.deadline:
                        pending.done.set()
                        self._pending.remove(pending)
                    elif now >= pending.next_send:
                        self._send_command(pending)
                    if pending in self._pending:
                        wake_at = min(wake_at, pending.next_send)
            timeout = max(0.0, wake_at - time.monotonic())
            try:
                ready, _, _ = select.select([self._sock, self._wake_r], [], [], timeout)
            except (OSError, ValueError):
                return
            if self._wake_r in ready:
                try:
                    self._wake_r.recv(64)
                except OSError:
                    pass
            if self._sock in ready:
                self._drain()

    def _drain(self):
        while True:
            try:
                data, _ = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            now, now_ns = time.monotonic(), time.monotonic_ns()
            with self._lock:
                msgs = self.link.receive(data)
                for msg in msgs:
                    self._handle(msg, now, now_ns)
                listeners = list(self._listeners)
            for msg in msgs:
                for listener in listeners:
                    try:
                        listener(msg)
                    except Exception as exc:  # noqa: BLE001 - a console bug must not stop us
                        print(f'shore station: listener failed: {exc}', flush=True)

    def _handle(self, msg, now, now_ns):
        kind = msg.get_type()
        if kind == 'COMMAND_ACK':
            for pending in self._pending:
                if (pending.command == msg.command and not pending.done.is_set()
                        and msg.result_param2 == int(round(pending.param1))):
                    pending.result = msg.result
                    pending.done.set()
                    self._awaiting_text = pending
        elif kind == 'TIMESYNC' and msg.tc1 != 0 and msg.ts1 in self._timesync_sent:
            self._timesync_sent.pop(msg.ts1, None)
            self.view.on_timesync_reply(msg.ts1, now_ns)
        elif kind == 'STATUSTEXT':
            awaiting = self._awaiting_text
            texts = self.view.texts_total
            self.view.on_message(msg, now)
            complete = self.view.texts_total != texts
            if awaiting is not None and complete:
                text = self.view.statustext[-1][2]
                if text.startswith(REFUSED_PREFIX) or text.startswith('armed') \
                        or text.startswith('already armed'):
                    awaiting.text = text
                    self._awaiting_text = None
            return
        self.view.on_message(msg, now)
