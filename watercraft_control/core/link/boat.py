"""The boat's side of the shore link: verified MAVLink messages in, what the boat should do out.

Pure: no sockets, no rclpy.  ``BoatProtocol.handle`` turns one accepted (signed) message
into actions the link node carries out on the boat's graph:

- HEARTBEAT from a ground station (``MAV_TYPE_GCS``) -> ``ShoreHeartbeat``;
- ``MAV_CMD_COMPONENT_ARM_DISARM``: arm -> ``RearmRequest`` (answered later with
  ``rearm_result``: COMMAND_ACK accepted or denied and a STATUSTEXT naming the blockers),
  disarm -> ``KillRequest`` (the ACK's ``result_param2`` repeats param1: 1 arm, 0 disarm);
  ``MAV_CMD_DO_FLIGHTTERMINATION`` -> ``KillRequest``;
- MANUAL_CONTROL (x = surge, r = yaw, each -1000..1000; r positive turns right as in
  MAVLink, so the REP 103 yaw is -r) -> ``DriveCommand`` through the ``DriveGate``;
- the shore relay: NAMED_VALUE_INT ``RELAY`` (0 open, 1 closed) or ``MAV_CMD_DO_SET_RELAY``
  (instance 0) -> ``RelayReport``;
- TIMESYNC requests are answered (the shore measures the round trip with them).

Commands for another system id are ignored, as MAVLink routing has it.
"""

from dataclasses import dataclass
import math

from pymavlink.dialects.v20 import common as mavlink

MANUAL_FULL_SCALE = 1000.0
STATUSTEXT_CHARS = 50
RELAY_VALUE_NAME = 'RELAY'


@dataclass(frozen=True)
class BoatLinkConfig:
    """The boat's MAVLink identity and the drive rule's dead band.

    Attributes
    ----------
    system_id : int
        The boat's MAVLink system id (1..255).
    component_id : int
        Its component id (the autopilot's, 1).
    neutral_band : float
        A MANUAL_CONTROL whose surge and yaw are both within this fraction of full scale
        is neutral (a stick at rest is rarely exactly 0).
    """

    system_id: int = 1
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    neutral_band: float = 0.05

    def __post_init__(self):
        if not 1 <= int(self.system_id) <= 255:
            raise ValueError(f'system_id must be 1..255, got {self.system_id!r}')
        if not 0.0 <= float(self.neutral_band) < 1.0:
            raise ValueError(f'neutral_band must be in [0, 1), got {self.neutral_band!r}')


@dataclass(frozen=True)
class ShoreHeartbeat:
    system_id: int
    component_id: int


@dataclass(frozen=True)
class RearmRequest:
    system_id: int
    component_id: int
    command: int


@dataclass(frozen=True)
class KillRequest:
    reason: str


@dataclass(frozen=True)
class DriveCommand:
    """Normalised surge and yaw (REP 103: positive yaw turns left), each in [-1, 1].

    ``held`` is '' when the command passes as given, else why it is held at neutral.
    """

    surge: float
    yaw: float
    held: str = ''


@dataclass(frozen=True)
class RelayReport:
    closed: bool


@dataclass(frozen=True)
class Reply:
    """A message to send back to the shore at once (COMMAND_ACK, TIMESYNC)."""

    message: object


class DriveGate:
    """The neutral-first rule of shore driving.

    After any kill nothing moves until, once re-armed, a neutral command has been
    received; only a later non-neutral command moves.  So a stick held over from before a
    kill (or pushed while the boat was killed) never moves the boat at the re-arm.
    """

    KILLED = 'killed'
    WAIT_NEUTRAL = 'waiting for a neutral command after the re-arm'
    OPEN = 'open'

    def __init__(self, neutral_band=0.05):
        self.neutral_band = float(neutral_band)
        self.state = self.KILLED
        self.held = 0

    def on_kill_state(self, killed):
        """The boat's kill state as heard (True = killed)."""
        if killed:
            self.state = self.KILLED
        elif self.state == self.KILLED:
            self.state = self.WAIT_NEUTRAL

    @property
    def code(self):
        """0 killed, 1 waiting for neutral, 2 open (telemetry's DRV_GATE)."""
        return (self.KILLED, self.WAIT_NEUTRAL, self.OPEN).index(self.state)

    def is_neutral(self, surge, yaw):
        return abs(surge) <= self.neutral_band and abs(yaw) <= self.neutral_band

    def filter(self, surge, yaw):
        """The DriveCommand to forward for a requested (surge, yaw)."""
        neutral = self.is_neutral(surge, yaw)
        if self.state == self.WAIT_NEUTRAL and neutral:
            self.state = self.OPEN
        if self.state != self.OPEN:
            if not neutral:
                self.held += 1
            return DriveCommand(0.0, 0.0, self.state)
        if neutral:
            return DriveCommand(0.0, 0.0)
        return DriveCommand(surge, yaw)


def _axis(value):
    value = float(value) / MANUAL_FULL_SCALE
    if not math.isfinite(value):
        return 0.0
    return max(-1.0, min(1.0, value))


def statustext_messages(mav, severity, text, text_id=0):
    """STATUSTEXT messages carrying ``text`` (MAVLink 2 chunks of 50 characters).

    ``text_id`` (1..65535) joins the chunks of a long text; 0 for a single chunk.
    """
    data = text.encode('utf-8', errors='replace')
    chunks = [data[i:i + STATUSTEXT_CHARS] for i in range(0, len(data), STATUSTEXT_CHARS)]
    chunks = chunks or [b'']
    if len(chunks) == 1:
        return [mav.statustext_encode(severity, chunks[0])]
    if len(chunks[-1]) == STATUSTEXT_CHARS:
        chunks.append(b'')      # a short last chunk ends the text for the receiver
    return [mav.statustext_encode(severity, chunk, id=text_id, chunk_seq=seq)
            for seq, chunk in enumerate(chunks)]


class BoatProtocol:
    """Accepted messages from the shore -> actions (see the module docstring).

    Parameters
    ----------
    mav : pymavlink MAVLink
        Used only to encode replies (the SignedLink's ``mav``).
    config : BoatLinkConfig
    """

    def __init__(self, mav, config=None):
        self.mav = mav
        self.config = config or BoatLinkConfig()
        self.gate = DriveGate(self.config.neutral_band)
        self.ignored = 0
        self._text_id = 0

    def _for_us(self, system_id, component_id=None):
        if int(system_id) != self.config.system_id:
            return False
        return component_id is None or int(component_id) in (0, self.config.component_id)

    def _ack(self, msg, command, result):
        # result_param2 echoes the request's param1 (1 arm, 0 disarm): an ACK carries no
        # request id, and a late ACK of a repeated disarm must not read as the arm's
        return Reply(self.mav.command_ack_encode(
            command, result, result_param2=int(round(msg.param1)),
            target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent()))

    def handle(self, msg, now_ns=0):
        """Actions for one accepted message; ``now_ns`` is this host's clock (TIMESYNC)."""
        kind = msg.get_type()
        if kind == 'HEARTBEAT':
            if msg.type == mavlink.MAV_TYPE_GCS:
                return [ShoreHeartbeat(msg.get_srcSystem(), msg.get_srcComponent())]
        elif kind == 'COMMAND_LONG':
            if self._for_us(msg.target_system, msg.target_component):
                return self._command(msg)
        elif kind == 'MANUAL_CONTROL':
            if self._for_us(msg.target):
                return [self.gate.filter(_axis(msg.x), -_axis(msg.r))]
        elif kind == 'NAMED_VALUE_INT':
            name = msg.name.decode('ascii', 'replace') if isinstance(msg.name, bytes) \
                else str(msg.name)
            if name.rstrip('\x00') == RELAY_VALUE_NAME:
                return [RelayReport(bool(msg.value))]
        elif kind == 'TIMESYNC':
            if msg.tc1 == 0:
                return [Reply(self.mav.timesync_encode(int(now_ns), msg.ts1))]
        self.ignored += 1
        return []

    def _command(self, msg):
        command = msg.command
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                return [RearmRequest(msg.get_srcSystem(), msg.get_srcComponent(), command)]
            return [KillRequest('disarm from the shore'),
                    self._ack(msg, command, mavlink.MAV_RESULT_ACCEPTED)]
        if command == mavlink.MAV_CMD_DO_FLIGHTTERMINATION:
            if msg.param1 >= 0.5:
                return [KillRequest('termination from the shore'),
                        self._ack(msg, command, mavlink.MAV_RESULT_ACCEPTED)]
            # the kill is latched: only an arm command clears it
            return [self._ack(msg, command, mavlink.MAV_RESULT_DENIED)]
        if command == mavlink.MAV_CMD_DO_SET_RELAY and int(round(msg.param1)) == 0:
            return [RelayReport(msg.param2 >= 0.5),
                    self._ack(msg, command, mavlink.MAV_RESULT_ACCEPTED)]
        self.ignored += 1
        return [self._ack(msg, command, mavlink.MAV_RESULT_UNSUPPORTED)]

    def rearm_result(self, request, ok, message):
        """COMMAND_ACK (accepted or denied) and a STATUSTEXT with the outcome's words."""
        result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        ack = self.mav.command_ack_encode(request.command, result, result_param2=1,
                                          target_system=request.system_id,
                                          target_component=request.component_id)
        severity = mavlink.MAV_SEVERITY_INFO if ok else mavlink.MAV_SEVERITY_WARNING
        return [ack] + self.statustext(severity, message)

    def statustext(self, severity, text):
        """STATUSTEXT message(s) for ``text``, with a fresh chunk id when it is long."""
        self._text_id = self._text_id % 65535 + 1
        return statustext_messages(self.mav, severity, text, self._text_id)
