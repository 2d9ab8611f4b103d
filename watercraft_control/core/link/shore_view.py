"""The shore's picture of the boat, from the boat's verified MAVLink messages (pure).

``ShoreView.on_message`` takes each accepted message with the shore's clock; ``snapshot``
returns an immutable ``ShoreSnapshot`` with the ages of everything at that moment.  Link
quality: loss from the gaps in the boat's MAVLink sequence numbers, latency as half the
TIMESYNC round trip, the age of the last message.

The boat reports kill causes and re-arm blockers in STATUSTEXT lines that start with
``KILLED:`` and ``REARM BLOCKED:`` (causes joined by '; '), ``ARMED`` when armed again;
``rearm refused:`` answers a refused arm command.
"""

from collections import deque
from dataclasses import dataclass
import math

from pymavlink.dialects.v20 import common as mavlink

from watercraft_control.core.link.boat import STATUSTEXT_CHARS
from watercraft_control.core.link.telemetry import DETENT_NAMES
from watercraft_control.core.link.telemetry import GATE_NAME
from watercraft_control.core.link.telemetry import GATE_STATES
from watercraft_control.core.link.telemetry import sectors_to_bearings

KILLED_PREFIX = 'KILLED: '
BLOCKED_PREFIX = 'REARM BLOCKED: '
ARMED_TEXT = 'ARMED'
REFUSED_PREFIX = 'rearm refused: '
STATUSTEXT_LOG = 200


@dataclass(frozen=True)
class ShoreSnapshot:
    """The boat as the shore sees it at ``time_s`` (ages in s; None = never heard).

    ``armed`` is None until the first HEARTBEAT; ``obstacle_sectors`` is a tuple of
    ``(bearing_deg clockwise from ahead, distance_m or inf)``; ``statustext`` a tuple of
    ``(age_s, severity, text)``, oldest first; ``drive_gate`` the boat's neutral-first
    state (``GATE_STATES``: 'killed', 'waiting for neutral', 'open'); ``loss`` the
    fraction of the boat's frames missing (sequence gaps) over the last window,
    ``latency_s`` half the last TIMESYNC round trip.
    """

    time_s: float
    armed: bool
    heartbeat_age_s: float
    kill_causes: tuple
    rearm_blockers: tuple
    heading_deg: float
    roll_deg: float
    pitch_deg: float
    attitude_age_s: float
    detents: tuple
    detents_age_s: float
    obstacle_sectors: tuple
    obstacles_age_s: float
    loss: float
    latency_s: float
    last_message_age_s: float
    frames_received: int
    frames_lost: int
    boat_refused_frames: int
    relay_closed: bool
    driving: tuple
    statustext: tuple
    drive_gate: str = None

    @property
    def killed(self):
        return None if self.armed is None else not self.armed


def _age(now_s, then_s):
    return None if then_s is None else max(0.0, now_s - then_s)


def _finite_deg(value):
    return math.degrees(value) if value is not None and math.isfinite(value) else None


class ShoreView:
    """The boat's last reported state; not thread-safe (the station holds a lock).

    Parameters
    ----------
    boat_system_id : int
        Messages of other systems are ignored.
    loss_window : int
        Number of expected frames over which the loss fraction is computed.
    """

    def __init__(self, boat_system_id=1, loss_window=200):
        self.boat_system_id = int(boat_system_id)
        self.armed = None
        self.heartbeat_s = None
        self.kill_causes = ()
        self.rearm_blockers = ()
        self.heading_deg = None
        self.roll = self.pitch = None
        self.attitude_s = None
        self.detents = [None, None]
        self.detents_s = None
        self.drive_gate = None
        self.sectors = ()
        self.sectors_s = None
        self.last_message_s = None
        self.latency_s = None
        self.refused = 0
        self.statustext = deque(maxlen=STATUSTEXT_LOG)
        self.texts_total = 0
        self._chunks = {}
        self._last_seq = {}
        self._window = deque(maxlen=int(loss_window))   # 1 received, 0 lost, per frame
        self.frames_received = 0
        self.frames_lost = 0
        self.text_listeners = []

    # -- in ------------------------------------------------------------------------------
    def on_message(self, msg, now_s):
        """Take one accepted message from the boat at shore time ``now_s`` (s)."""
        if msg.get_srcSystem() != self.boat_system_id:
            return
        self.last_message_s = now_s
        self._count_sequence(msg)
        kind = msg.get_type()
        if kind == 'HEARTBEAT':
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat_s = now_s
        elif kind == 'ATTITUDE':
            self.roll, self.pitch = msg.roll, msg.pitch
            self.attitude_s = now_s
            if math.isfinite(msg.yaw):
                self.heading_deg = math.degrees(msg.yaw) % 360.0
        elif kind == 'VFR_HUD':
            if self.heading_deg is None:
                self.heading_deg = float(msg.heading)
        elif kind == 'NAMED_VALUE_INT':
            name = msg.name.decode('ascii', 'replace') if isinstance(msg.name, bytes) \
                else str(msg.name)
            name = name.rstrip('\x00')
            if name in DETENT_NAMES:
                self.detents[DETENT_NAMES.index(name)] = int(msg.value)
                self.detents_s = now_s
            elif name == GATE_NAME and 0 <= msg.value < len(GATE_STATES):
                self.drive_gate = GATE_STATES[msg.value]
        elif kind == 'OBSTACLE_DISTANCE':
            self.sectors = tuple(sectors_to_bearings({
                'distances': list(msg.distances), 'increment_f': msg.increment_f,
                'increment': msg.increment, 'angle_offset': msg.angle_offset,
                'max_distance': msg.max_distance}))
            self.sectors_s = now_s
        elif kind == 'SYS_STATUS':
            self.refused = int(msg.errors_comm)
        elif kind == 'STATUSTEXT':
            self._statustext(msg, now_s)

    def on_timesync_reply(self, sent_ns, now_ns):
        """A TIMESYNC answer to our request stamped ``sent_ns`` arrived at ``now_ns``."""
        rtt = (int(now_ns) - int(sent_ns)) * 1e-9
        if 0.0 <= rtt < 60.0:
            self.latency_s = 0.5 * rtt

    def _count_sequence(self, msg):
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        last = self._last_seq.get(key)
        self._last_seq[key] = seq
        self.frames_received += 1
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:       # a larger "gap" is a reordered or repeated frame
                self.frames_lost += gap
                self._window.extend([0] * min(gap, self._window.maxlen))
        self._window.append(1)

    def _statustext(self, msg, now_s):
        text = msg.text.decode('utf-8', 'replace') if isinstance(msg.text, bytes) \
            else str(msg.text)
        text = text.rstrip('\x00')
        text_id = getattr(msg, 'id', 0)
        if text_id:
            parts = self._chunks.setdefault(text_id, {})
            parts[getattr(msg, 'chunk_seq', 0)] = text
            if len(text) == STATUSTEXT_CHARS:
                return          # more chunks to come
            last = max(parts)
            complete = all(i in parts for i in range(last + 1))
            text = ''.join(parts.get(i, ' [...] ') for i in range(last + 1))
            del self._chunks[text_id]
            if not complete:
                # a chunk lost on the link: logged as such, not read for causes (the boat
                # repeats them)
                self.statustext.append((now_s, int(msg.severity), text))
                self.texts_total += 1
                return
        self.statustext.append((now_s, int(msg.severity), text))
        self.texts_total += 1
        if text.startswith(KILLED_PREFIX):
            self.kill_causes = tuple(c for c in text[len(KILLED_PREFIX):].split('; ') if c)
        elif text.startswith(BLOCKED_PREFIX):
            self.rearm_blockers = tuple(
                c for c in text[len(BLOCKED_PREFIX):].split('; ') if c and c != 'none')
        elif text.startswith(REFUSED_PREFIX):
            self.rearm_blockers = tuple(c for c in text[len(REFUSED_PREFIX):].split('; ') if c)
        elif text == ARMED_TEXT:
            self.kill_causes = ()
            self.rearm_blockers = ()
        for listener in self.text_listeners:
            listener(text)

    # -- out -----------------------------------------------------------------------------
    def snapshot(self, now_s, relay_closed=None, driving=(0.0, 0.0)):
        window = self._window
        loss = (1.0 - sum(window) / len(window)) if window else None
        return ShoreSnapshot(
            time_s=now_s, armed=self.armed, heartbeat_age_s=_age(now_s, self.heartbeat_s),
            kill_causes=self.kill_causes, rearm_blockers=self.rearm_blockers,
            heading_deg=self.heading_deg, roll_deg=_finite_deg(self.roll),
            pitch_deg=_finite_deg(self.pitch), attitude_age_s=_age(now_s, self.attitude_s),
            detents=tuple(self.detents), detents_age_s=_age(now_s, self.detents_s),
            obstacle_sectors=self.sectors, obstacles_age_s=_age(now_s, self.sectors_s),
            loss=loss, latency_s=self.latency_s,
            last_message_age_s=_age(now_s, self.last_message_s),
            frames_received=self.frames_received, frames_lost=self.frames_lost,
            boat_refused_frames=self.refused, relay_closed=relay_closed,
            driving=tuple(driving), drive_gate=self.drive_gate,
            statustext=tuple((now_s - t, sev, text) for t, sev, text in self.statustext))
