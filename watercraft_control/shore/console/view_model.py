"""What the console page shows: the shore's snapshot of the boat as JSON, with ages and staleness.

Pure.  Every value carries its age (seconds, None = never heard) and a ``stale`` flag when
older than its limit, so the page never shows an old value as if it were live.
"""

import math

# Beyond these ages (s) a value is shown as stale.
STALE_AFTER_S = {
    'heartbeat': 1.5,      # the boat sends HEARTBEAT with its telemetry, 5 Hz by default
    'attitude': 2.0,
    'detents': 2.0,
    'obstacles': 3.0,
    'image': 2.0,
    'diagnostics': 3.0,
    'link': 1.5,
}


def _num(value, digits=2):
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        return None
    return round(value, digits)


def _aged(value, age_s, kind):
    return {'value': value, 'age_s': _num(age_s),
            'stale': age_s is None or age_s > STALE_AFTER_S[kind]}


def obstacles_from_north(sectors, heading_deg, same_range=0.2):
    """Obstacles from the scan's sectors: ``{'bearing_deg', 'from_north_deg', 'range_m'}``.

    ``sectors``: ``(bearing_deg clockwise from ahead, distance_m or inf)``; free sectors
    (inf) are left out, and neighbouring sectors at about the same range (within
    ``same_range`` of each other, as one obstacle spans several sectors) are one obstacle,
    at their mean bearing and nearest range.  Nearest first; ``from_north_deg`` is None
    without a heading.
    """
    hits = sorted((float(b), float(d)) for b, d in sectors
                  if d is not None and math.isfinite(d))
    bearings = sorted(float(b) for b, _ in sectors)
    steps = [b - a for a, b in zip(bearings, bearings[1:]) if b > a]
    step = min(steps) if steps else 0.0
    groups = []
    for bearing, distance in hits:
        last = groups[-1] if groups else None
        if last is not None and step > 0 and bearing - last[-1][0] <= 1.5 * step \
                and abs(distance - last[-1][1]) <= same_range * max(distance, last[-1][1]):
            last.append((bearing, distance))
        else:
            groups.append([(bearing, distance)])
    items = []
    for group in groups:
        bearing = sum(b for b, _ in group) / len(group)
        distance = min(d for _, d in group)
        north = None if heading_deg is None else (heading_deg + bearing) % 360.0
        items.append({'bearing_deg': _num(bearing, 1), 'from_north_deg': _num(north, 1),
                      'range_m': _num(distance, 1)})
    return sorted(items, key=lambda item: item['range_m'])


def drive_readiness(killed, drive_gate, statuses):
    """Whether keyboard driving would move the boat now, as ``(ready, text)``.

    Two rules hold the boat at neutral after a re-arm: the link's (the first MANUAL_CONTROL
    after the re-arm must be neutral, telemetry's DRV_GATE) and thrust_node's (the command
    must stay neutral for its ``neutral_hold_s``; its diagnostic says so).  A key held down
    through either moves nothing, so the page says which one waits.
    """
    if killed is None:
        return False, 'no boat'
    if killed:
        return False, 'killed'
    if drive_gate == 'waiting for neutral':
        return False, 'waiting for neutral: release the keys (x)'
    thrust = next((d for d in statuses if 'thrust_node' in d['name'] and not d['stale']), None)
    if thrust is None:
        return drive_gate == 'open', ('ready (thrust_node not heard)' if drive_gate == 'open'
                                      else 'waiting for the boat')
    if 'neutral' in thrust['message']:
        return False, 'waiting for neutral: release the keys (x)'
    # at OK its message is its stop reason ('ok' when free to move); a warning (refused
    # commands counted) does not say why it stops, an error does
    if thrust['level'] not in ('OK', 'WARN') or (thrust['level'] == 'OK'
                                                 and thrust['message'] != 'ok'):
        return False, f'thrust_node: {thrust["message"]}'
    return True, 'ready'


def console_state(snapshot, heartbeat_on, heartbeat_reason, image_age_s, image_frames,
                  diagnostics, diagnostics_age_s, pages):
    """The page's state message (a JSON-ready dict) from a ShoreSnapshot and console facts.

    Parameters
    ----------
    snapshot : ShoreSnapshot
    heartbeat_on : bool
        Whether the shore heartbeat is being sent (the console's liveness).
    heartbeat_reason : str
        Why not, when it is not.
    image_age_s : float or None
        Age of the newest picture from the boat.
    image_frames : int
        Pictures received so far.
    diagnostics : list of dict
        The boat's diagnostics summary (``name``, ``level``, ``message``, ``age_s`` on the
        boat when sent).
    diagnostics_age_s : float or None
        Age of that summary on the shore.
    pages : int
        Console pages connected.
    """
    s = snapshot
    killed = None if s.armed is None else not s.armed
    statuses = []
    for item in diagnostics or ():
        age = item.get('age_s')
        total = None if age is None or diagnostics_age_s is None else age + diagnostics_age_s
        statuses.append({'name': item.get('name', ''), 'level': item.get('level', ''),
                         'message': item.get('message', ''), 'age_s': _num(total, 1),
                         'stale': total is None or total > STALE_AFTER_S['diagnostics']})
    return {
        'type': 'state',
        'killed': _aged(killed, s.heartbeat_age_s, 'heartbeat'),
        'kill_causes': list(s.kill_causes),
        'rearm_blockers': list(s.rearm_blockers),
        'rearm_possible': killed is not None and s.heartbeat_age_s is not None
        and s.heartbeat_age_s <= STALE_AFTER_S['heartbeat'] and not s.rearm_blockers
        and heartbeat_on,
        'heading_deg': _aged(_num(s.heading_deg, 1), s.attitude_age_s, 'attitude'),
        'roll_deg': _aged(_num(s.roll_deg, 1), s.attitude_age_s, 'attitude'),
        'pitch_deg': _aged(_num(s.pitch_deg, 1), s.attitude_age_s, 'attitude'),
        'detents': _aged(list(s.detents), s.detents_age_s, 'detents'),
        'obstacles': _aged(obstacles_from_north(s.obstacle_sectors, s.heading_deg),
                           s.obstacles_age_s, 'obstacles'),
        'link': {
            'loss': _num(s.loss, 3), 'latency_ms': _num(None if s.latency_s is None
                                                        else s.latency_s * 1000.0, 1),
            'last_message_age_s': _num(s.last_message_age_s),
            'stale': s.last_message_age_s is None
            or s.last_message_age_s > STALE_AFTER_S['link'],
            'frames_received': s.frames_received, 'frames_lost': s.frames_lost,
            'boat_refused_frames': s.boat_refused_frames,
        },
        'heartbeat': {'on': bool(heartbeat_on), 'reason': heartbeat_reason},
        'relay_closed': s.relay_closed,
        'driving': {'surge': _num(s.driving[0]), 'yaw': _num(s.driving[1])},
        'drive': dict(zip(('ready', 'text'), drive_readiness(killed, s.drive_gate, statuses))),
        'image': {'age_s': _num(image_age_s), 'frames': int(image_frames),
                  'stale': image_age_s is None or image_age_s > STALE_AFTER_S['image']},
        'diagnostics': statuses,
        'statustext': [{'age_s': _num(age, 1), 'severity': sev, 'text': text}
                       for age, sev, text in s.statustext[-12:]],
        'pages': pages,
    }
