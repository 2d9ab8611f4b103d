"""What the boat tells the shore: its state as standard MAVLink messages (pure).

- HEARTBEAT: ``MAV_TYPE_SURFACE_BOAT``, custom mode 0 (a rover's MANUAL: ground stations
  show it so), ``MAV_MODE_FLAG_SAFETY_ARMED`` while armed; system status STANDBY while
  killed, ACTIVE while armed.
- SYS_STATUS: ``drop_rate_comm`` = share of the shore's frames refused (0.01 %),
  ``errors_comm`` = frames refused, ``errors_count1..4`` = unsigned, bad signature, replayed,
  stale.
- ATTITUDE (roll and pitch from the horizon, yaw from the compass, FRD, rad) and VFR_HUD
  (heading in degrees, throttle = the mean commanded detent as a percentage of full ahead).
- NAMED_VALUE_INT ``DET_PORT`` / ``DET_STBD``: the detents commanded (-2..5);
  ``DRV_GATE``: the neutral-first rule's state (0 killed, 1 waiting for a neutral command
  after the re-arm, 2 open), so a station can tell its operator why the stick does nothing.
- OBSTACLE_DISTANCE: the obstacle scan as 72 sectors, clockwise from the leftmost bearing.
"""

from dataclasses import dataclass
from dataclasses import field
import math

from pymavlink.dialects.v20 import common as mavlink

OBSTACLE_SECTORS = 72
UNKNOWN_DISTANCE = 65535          # MAVLink: no reading for this sector
DETENT_NAMES = ('DET_PORT', 'DET_STBD')
GATE_NAME = 'DRV_GATE'
GATE_STATES = ('killed', 'waiting for neutral', 'open')
FULL_AHEAD_DETENT = 5


@dataclass
class BoatStatus:
    """The boat's state as the link node last heard it on its graph (None = unknown)."""

    killed: bool = True
    heading_deg: float = None
    roll_rad: float = None
    pitch_rad: float = None
    detents: tuple = None
    scan: dict = None               # obstacle_distance fields, from scan_to_sectors
    drive_gate: int = 0             # index in GATE_STATES
    link_counts: dict = field(default_factory=dict)


def horizon_attitude(points, fy, cy):
    """Roll and pitch (rad, FRD) of a camera looking ahead, from the horizon it sees.

    The horizon of a level camera is the row ``cy``; when the bow rises (positive pitch) it
    moves down the image by ``fy * tan(pitch)``; when the boat rolls to starboard (positive
    roll) the image turns counter-clockwise and the horizon rises to the right.  The dip of
    the horizon below the true horizontal (under 0.1 degree at a 1 m camera height) is
    neglected.

    Parameters
    ----------
    points : sequence of (x, y)
        The horizon, image points left to right (at least two).
    fy, cy : float
        Focal length (px) and principal point row of the camera.

    Returns
    -------
    (roll, pitch) : tuple of float, or None without a usable horizon.
    """
    if len(points) < 2 or not fy > 0:
        return None
    (x0, y0), (x1, y1) = points[0][:2], points[-1][:2]
    if x1 <= x0:
        return None
    roll = math.atan2(-(y1 - y0), x1 - x0)
    middle = 0.5 * (x0 + x1)
    y_mid = y0 + (y1 - y0) * (middle - x0) / (x1 - x0)
    pitch = math.atan2(y_mid - cy, fy)
    return roll, pitch


def scan_to_sectors(angle_min, angle_increment, ranges, range_max, sectors=OBSTACLE_SECTORS):
    """A LaserScan (REP 103: angles counter-clockwise) as OBSTACLE_DISTANCE fields.

    MAVLink's sectors run clockwise from ``angle_offset`` (degrees, 0 = ahead, FRD), so the
    scan's last (leftmost) bearing is the first sector.  Each sector holds the nearest
    range in cm; ``max_distance + 1`` where the scan says free (+inf), 65535 where unknown.
    """
    n = len(ranges)
    if n == 0 or not angle_increment > 0:
        return None
    angle_max = angle_min + angle_increment * (n - 1)
    span_deg = math.degrees(angle_max - angle_min) + math.degrees(angle_increment)
    increment = max(span_deg / sectors, 1e-3)
    finite = [r for r in ranges if math.isfinite(r) and r > 0]
    limit = range_max if math.isfinite(range_max) and range_max > 0 else max(finite or [1.0])
    max_cm = max(1, min(UNKNOWN_DISTANCE - 2, int(math.ceil(limit * 100))))
    distances = [UNKNOWN_DISTANCE] * sectors
    for i, r in enumerate(ranges):
        clockwise_deg = math.degrees(angle_max - (angle_min + angle_increment * i))
        sector = min(sectors - 1, int(clockwise_deg / increment))
        if math.isinf(r) and r > 0:
            cm = max_cm + 1
        elif math.isfinite(r) and r > 0:
            cm = max(1, min(max_cm, int(round(r * 100))))
        else:
            continue
        distances[sector] = min(distances[sector], cm)
    return {'distances': distances, 'increment_f': increment,
            'angle_offset': -math.degrees(angle_max), 'min_distance': 1,
            'max_distance': max_cm}


def sectors_to_bearings(fields):
    """OBSTACLE_DISTANCE fields -> [(bearing_deg clockwise from ahead, distance_m or inf)].

    Sectors without a reading are left out; free sectors have distance ``inf``.
    """
    out = []
    increment = fields['increment_f'] or float(fields.get('increment', 0))
    for i, cm in enumerate(fields['distances']):
        if cm == UNKNOWN_DISTANCE:
            continue
        bearing = fields['angle_offset'] + (i + 0.5) * increment
        out.append((bearing, math.inf if cm > fields['max_distance'] else cm / 100.0))
    return out


def heartbeat(mav, killed):
    base_mode = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                 | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
    if not killed:
        base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    state = mavlink.MAV_STATE_STANDBY if killed else mavlink.MAV_STATE_ACTIVE
    return mav.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC,
                                base_mode, 0, state)


def sys_status(mav, counts):
    accepted = int(counts.get('accepted', 0))
    refused = [int(counts.get(f'dropped_{r}', 0))
               for r in ('unsigned', 'bad_signature', 'replayed', 'stale')]
    total_refused = sum(int(v) for k, v in counts.items() if k.startswith('dropped_'))
    seen = accepted + total_refused
    drop_rate = int(round(10000 * total_refused / seen)) if seen else 0
    clip = [min(65535, v) for v in refused]
    return mav.sys_status_encode(0, 0, 0, 0, 65535, -1, -1, min(10000, drop_rate),
                                 min(65535, total_refused), *clip)


def telemetry_messages(mav, status, boot_ms):
    """The periodic telemetry of ``status`` (BoatStatus) as pymavlink messages."""
    msgs = [heartbeat(mav, status.killed), sys_status(mav, status.link_counts)]
    yaw = math.nan
    if status.heading_deg is not None and math.isfinite(status.heading_deg):
        yaw = math.remainder(math.radians(status.heading_deg), 2.0 * math.pi)
    roll = status.roll_rad if status.roll_rad is not None else math.nan
    pitch = status.pitch_rad if status.pitch_rad is not None else math.nan
    msgs.append(mav.attitude_encode(int(boot_ms) & 0xFFFFFFFF, roll, pitch, yaw,
                                    math.nan, math.nan, math.nan))
    throttle = 0
    if status.detents is not None:
        # VFR_HUD's throttle is 0..100 % (uint16): astern shows as 0 there (the detents,
        # sent as they are below, tell astern apart).
        throttle = int(round(100.0 * sum(status.detents) / (2 * FULL_AHEAD_DETENT)))
        throttle = max(0, min(100, throttle))
    heading = int(round(status.heading_deg)) % 360 if math.isfinite(yaw) else 0
    msgs.append(mav.vfr_hud_encode(0.0, 0.0, heading, throttle, 0.0, 0.0))
    if status.detents is not None:
        for name, value in zip(DETENT_NAMES, status.detents):
            msgs.append(mav.named_value_int_encode(int(boot_ms) & 0xFFFFFFFF,
                                                   name.encode('ascii'), int(value)))
    msgs.append(mav.named_value_int_encode(int(boot_ms) & 0xFFFFFFFF, GATE_NAME.encode('ascii'),
                                           int(status.drive_gate)))
    if status.scan is not None:
        s = status.scan
        msgs.append(mav.obstacle_distance_encode(
            int(boot_ms) * 1000, mavlink.MAV_DISTANCE_SENSOR_UNKNOWN, s['distances'],
            max(1, min(255, int(round(s['increment_f'])))), s['min_distance'],
            s['max_distance'], s['increment_f'], s['angle_offset'],
            mavlink.MAV_FRAME_BODY_FRD))
    return msgs
