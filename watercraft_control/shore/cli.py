"""``watercraft shore``: the shore station on the shore laptop, over the signed MAVLink 2 link.

    watercraft shore keygen                      # write the key file (then copy it to the boat)
    watercraft shore --boat 192.168.1.20:14550   # heartbeat, kill, re-arm, relay, drive keys

Keys: k kill, r re-arm, o / c relay open / closed, w / s surge up / down, a / d turn left /
right, space or x neutral, h stop / resume the heartbeat (a drill: the boat kills itself),
q quit.  A status line follows every key and every two seconds.  ``--script`` gives timed
actions instead of keys, e.g. ``"1 rearm; 2 faster; 4 kill; 5 quit"``.
"""

import argparse
import sys
import threading
import time

from watercraft_control.tools.terminal_keys import terminal_keys
from watercraft_msgs_py.cli import plain_text

# Registration stays cheap (the command table imports this module): pymavlink is imported
# by the handlers.
DEFAULT_BOAT_PORT = 14550
DEFAULT_KEY_HELP = '$WATERCRAFT_LINK_KEY or ~/.config/watercraft/shore_link.key'

KEYS = {'k': 'kill', 'r': 'rearm', 'o': 'open', 'c': 'close', 'w': 'faster', 's': 'slower',
        'a': 'left', 'd': 'right', ' ': 'neutral', 'x': 'neutral', 'h': 'heartbeat',
        'q': 'quit'}
ACTIONS = tuple(sorted(set(KEYS.values())))
STEP = 0.2


def status_line(snap):
    """One line for the operator from a ShoreSnapshot."""
    def age(value):
        return 'never' if value is None else f'{value:.1f} s'

    if snap.armed is None:
        boat = 'NO BOAT HEARD'
    else:
        boat = 'armed' if snap.armed else 'KILLED'
    if snap.heartbeat_age_s is not None and snap.heartbeat_age_s > 2.0:
        boat = f'LINK DOWN (boat last heard {age(snap.heartbeat_age_s)} ago)'
    parts = [f'boat: {boat}']
    if snap.kill_causes and not snap.armed:
        parts.append('causes: ' + '; '.join(snap.kill_causes))
    if snap.heading_deg is not None:
        parts.append(f'heading {snap.heading_deg:5.1f}')
    if snap.detents[0] is not None:
        parts.append(f'detents {snap.detents[0]:+d}/{snap.detents[1]:+d}')
    relay = {None: 'not sensed', True: 'closed', False: 'OPEN'}[snap.relay_closed]
    parts.append(f'relay {relay}')
    drive = f'drive {snap.driving[0]:+.1f}/{snap.driving[1]:+.1f}'
    if snap.armed and snap.drive_gate == 'waiting for neutral':
        drive += ' (held: neutral first, press space)'
    parts.append(drive)
    loss = '?' if snap.loss is None else f'{100 * snap.loss:.0f} %'
    latency = '?' if snap.latency_s is None else f'{1000 * snap.latency_s:.0f} ms'
    parts.append(f'link loss {loss}, latency {latency}')
    return ' | '.join(parts)


class Operator:
    """The keys' effect on a station (pure state on top of ShoreStation's methods)."""

    def __init__(self, station, out=print):
        self.station = station
        self.out = out
        self.surge = 0.0
        self.yaw = 0.0
        self.heartbeat = True

    def do(self, action):
        s = self.station
        if action == 'kill':
            self.surge = self.yaw = 0.0
            s.kill()
            return 'kill sent'
        if action == 'rearm':
            self.surge = self.yaw = 0.0
            s.neutral()
            ok, message = s.rearm()
            return f'rearm {"accepted" if ok else "REFUSED"}: {message}'
        if action in ('open', 'close'):
            s.set_relay(action == 'close')
            return f'relay {"closed" if action == "close" else "OPEN"}'
        if action == 'heartbeat':
            self.heartbeat = not self.heartbeat
            s.set_heartbeat(self.heartbeat)
            return 'heartbeat on' if self.heartbeat else 'heartbeat STOPPED'
        if action == 'neutral':
            self.surge = self.yaw = 0.0
        elif action == 'faster':
            self.surge = min(1.0, round(self.surge + STEP, 3))
        elif action == 'slower':
            self.surge = max(-1.0, round(self.surge - STEP, 3))
        elif action == 'left':
            self.yaw = min(1.0, round(self.yaw + STEP, 3))
        elif action == 'right':
            self.yaw = max(-1.0, round(self.yaw - STEP, 3))
        elif action == 'quit':
            return 'quit'
        else:
            raise ValueError(f'unknown action {action!r}; known: {", ".join(ACTIONS)}')
        s.drive(self.surge, self.yaw)
        return f'drive surge {self.surge:+.1f}, yaw {self.yaw:+.1f}'


def parse_script(text):
    """``"1 rearm; 2 faster; 5 quit"`` -> ``[(1.0, 'rearm'), ...]`` sorted by time."""
    steps = []
    for part in filter(None, (p.strip() for p in text.replace('\n', ';').split(';'))):
        try:
            when, action = part.split()
            steps.append((float(when), action))
        except ValueError:
            raise ValueError(f'bad script step {part!r} (want "<seconds> <action>")') from None
        if action not in ACTIONS:
            raise ValueError(f'unknown action {action!r} in {part!r}; known: '
                             f'{", ".join(ACTIONS)}')
    return sorted(steps)


def run_operator(station, steps=None, stream=None, out=print, status_period_s=2.0):
    """Drive ``station`` from a script or from keys.

    Returns ``'quit'`` after q (or a script's quit), ``'end'`` when the keys or the script
    ran out.
    """
    operator = Operator(station, out)
    done = threading.Event()
    ended = 'end'

    def status():
        while not done.wait(status_period_s):
            out(status_line(station.state()))

    threading.Thread(target=status, daemon=True, name='shore-status').start()
    try:
        if steps is not None:
            start = time.monotonic()
            for when, action in steps:
                delay = start + when - time.monotonic()
                if delay > 0:
                    done.wait(delay)
                out(f'{time.monotonic() - start:6.2f} s {action:8s} -> {operator.do(action)}')
                if action == 'quit':
                    ended = 'quit'
                    break
        else:
            out(__doc__.split('\n\n')[2].replace('\n', ' '))
            for key in terminal_keys(stream or sys.stdin):
                action = KEYS.get(key.lower())
                if action is None:
                    continue
                result = operator.do(action)
                if action == 'quit':
                    ended = 'quit'
                    break
                out(result)
                out(status_line(station.state()))
    finally:
        done.set()
        station.neutral()
    out(status_line(station.state()))
    return ended


def keygen_command(args):
    from watercraft_control.core.link.keys import default_key_path
    from watercraft_control.core.link.keys import KeyFileError
    from watercraft_control.core.link.keys import write_key_file
    from watercraft_msgs_py.cli import CommandError

    path = args.key_file or default_key_path()
    try:
        key = write_key_file(path, overwrite=args.force)
    except KeyFileError as exc:
        raise CommandError(str(exc)) from None
    print(f'wrote {path} (mode 0600, key fingerprint {key.fingerprint}); copy it to the same '
          'path on the boat laptop, e.g. scp -p, and keep it 0600 there')
    return 0


def station_command(args):
    from watercraft_control.core.link.keys import default_key_path
    from watercraft_control.core.link.keys import KeyFileError
    from watercraft_control.core.link.keys import load_key
    from watercraft_control.shore.station import parse_address
    from watercraft_control.shore.station import ShoreStation
    from watercraft_msgs_py.cli import CommandError

    try:
        key = load_key(args.key_file or default_key_path())
        boat = parse_address(args.boat, DEFAULT_BOAT_PORT)
        steps = parse_script(args.script) if args.script else None
    except (KeyFileError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    relay = {'closed': True, 'open': False, 'none': None}[args.relay]
    station = ShoreStation(boat, key, bind=(args.bind, args.port),
                           boat_system_id=args.system_id, heartbeat_hz=args.rate,
                           relay_closed=relay,
                           timestamp_file=str(args.key_file or default_key_path())
                           + '.shore-timestamps')
    if args.console:
        station.set_heartbeat(False)        # until a console page is open
    try:
        station.start()
    except OSError as exc:
        raise CommandError(f'cannot open UDP {args.bind}:{args.port}: {exc.strerror}') from None
    if args.console:
        from watercraft_control.shore.console.app import run_console
        try:
            return run_console(station, key, args.view_host or boat[0], args.view_port,
                               args.console_port)
        finally:
            station.stop()
    print(f'shore station -> boat {boat[0]}:{boat[1]} (system {args.system_id}), key '
          f'{key.fingerprint}, heartbeat {args.rate:g} Hz', flush=True)
    try:
        run_operator(station, steps=steps, out=lambda line: print(line, flush=True))
    except KeyboardInterrupt:
        pass
    finally:
        station.stop()
    return 0


def register(subparsers):
    parser = subparsers.add_parser(
        'shore', help='the shore station over the signed MAVLink 2 link (keygen: the key file)',
        description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--boat', default=f'127.0.0.1:{DEFAULT_BOAT_PORT}',
                        help='the boat link node host:port (default: %(default)s)')
    parser.add_argument('--key-file', help=f'the passphrase file (default: {DEFAULT_KEY_HELP})')
    parser.add_argument('--system-id', type=int, default=1, help="the boat's MAVLink system id")
    parser.add_argument('--rate', type=float, default=10.0, help='heartbeat Hz (default 10)')
    parser.add_argument('--relay', choices=('closed', 'open', 'none'), default='none',
                        help='relay state to report (none: the shore does not sense it)')
    parser.add_argument('--bind', default='0.0.0.0', help='local address (default: any)')
    parser.add_argument('--port', type=int, default=0, help='local UDP port (default: any)')
    parser.add_argument('--script', help='timed actions instead of keys, e.g. '
                        '"1 rearm; 2 faster; 4 kill; 5 quit"')
    parser.add_argument('--console', action='store_true',
                        help='serve the operator console in a browser on this machine '
                        '(127.0.0.1) instead of keys in the terminal')
    parser.add_argument('--console-port', type=int, default=8080,
                        help='console HTTP port on 127.0.0.1 (default: %(default)s)')
    parser.add_argument('--view-port', type=int, default=14560,
                        help="the boat's view stream TCP port (picture and diagnostics; "
                        '0: none; default: %(default)s)')
    parser.add_argument('--view-host', help="the boat's view stream host (default: the "
                        '--boat host)')
    parser.set_defaults(handler=station_command)
    sub = parser.add_subparsers(dest='shore_command', metavar='keygen')
    keygen = sub.add_parser('keygen', help='write a new key file (mode 0600)')
    keygen.add_argument('--key-file', help=f'where (default: {DEFAULT_KEY_HELP})')
    keygen.add_argument('--force', action='store_true', help='replace an existing key file')
    keygen.set_defaults(handler=keygen_command)
