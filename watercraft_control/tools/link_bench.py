"""Shore-link bench over an impaired two-host link: soak, kill latency, cut link (root only).

    python -m watercraft_control.tools.link_bench --minutes 10 --kills 30 --cuts 5

The boat's real nodes run in namespace ``boat``, the shore station in ``shore``
(``TwoHostRig``); the link loses ``--loss`` % of the datagrams each way and delays them by
``--delay`` +- ``--jitter`` ms (tc netem, or a UDP relay where the kernel has no netem).
Times are from the station's call (or the cut) to the simulated stepper controller
receiving AMOV to off on both axes (the bytes on its wire).

- kill: the station's ``kill()``; target both off within 150 ms;
- cut: ``ip link set <boat end> down``; target both off within heartbeat_timeout_s + 100
  ms, and the boat still killed (no motion) after the link is back, until a re-arm;
- soak: armed and driving for ``--minutes``; target no kill that no one asked for.
"""

import argparse
import json
import statistics
import time

from watercraft_control.tools.link_rig import TwoHostRig

KILL_TARGET_MS = 150.0


def _summary(values, target):
    if not values:
        return {'trials': 0}
    return {'trials': len(values), 'median_ms': round(statistics.median(values), 1),
            'worst_ms': round(max(values), 1), 'target_ms': target,
            'over_target': sum(1 for v in values if v > target)}


def kill_trials(rig, trials):
    out = []
    for _ in range(trials):
        rig.arm_and_drive()
        t0 = time.monotonic()
        rig.station.kill()
        t1 = rig.wait(lambda t0=t0: rig.off_since(t0), 5.0, 'both off after the kill')
        out.append((t1 - t0) * 1000.0)
    return out


def cut_trials(rig, trials):
    latencies, moved_after = [], 0
    for _ in range(trials):
        rig.arm_and_drive()
        t0 = time.monotonic()
        rig.pair.cut()
        t1 = rig.wait(lambda t0=t0: rig.off_since(t0), 5.0, 'both off after the cut')
        latencies.append((t1 - t0) * 1000.0)
        time.sleep(0.5)                       # the link stays down a while
        rig.pair.restore()
        back = time.monotonic()
        rig.station.wait_for(lambda s: s.last_message_age_s is not None
                             and s.last_message_age_s < 0.3 and s.time_s > back + 2.0, 20.0)
        if rig.moves_since(back) or rig.station.state().armed:
            moved_after += 1
    return latencies, moved_after


def soak(rig, minutes, progress=None):
    """Armed and driving for ``minutes``; returns the kills no one asked for."""
    rig.arm_and_drive()
    end = time.monotonic() + 60.0 * minutes
    unasked = []
    surge = 0.6
    next_change = time.monotonic() + 10.0
    while time.monotonic() < end:
        snap = rig.station.state()
        if snap.armed is False:
            rig.station.wait_for(lambda s: s.kill_causes, 5.0)
            unasked.append({'at_s': round(60.0 * minutes - (end - time.monotonic()), 1),
                            'causes': list(rig.station.state().kill_causes)})
            rig.arm_and_drive(surge)
        if time.monotonic() >= next_change:
            surge = 0.3 if surge == 0.6 else 0.6
            rig.station.drive(surge, 0.1)
            next_change += 10.0
            if progress:
                progress(f'{60.0 * minutes - (end - time.monotonic()):6.0f} s: armed, '
                         f'{len(unasked)} unasked kill(s), loss {snap.loss}, latency '
                         f'{snap.latency_s}')
        time.sleep(0.05)
    counts = rig.station.counts()
    return unasked, counts


def run_link_bench(minutes=10.0, kills=30, cuts=5, loss=5.0, delay=50.0, jitter=20.0,
                   heartbeat_timeout_s=0.5, progress=print):
    with TwoHostRig(heartbeat_timeout_s=heartbeat_timeout_s) as rig:
        link = rig.impair(loss, delay, jitter)
        progress(f'link: {link}')
        kill = kill_trials(rig, kills)
        progress(f'kill: {_summary(kill, KILL_TARGET_MS)}')
        cut, moved = cut_trials(rig, cuts)
        cut_target = heartbeat_timeout_s * 1000.0 + 100.0
        progress(f'cut: {_summary(cut, cut_target)}, moved or armed after the link returned: '
                 f'{moved}')
        unasked, counts = soak(rig, minutes, progress) if minutes > 0 else ([], {})
        return {
            'kills_while_arming': rig.kills_while_arming,
            'link': link, 'heartbeat_timeout_s': heartbeat_timeout_s,
            'kill_from_shore': _summary(kill, KILL_TARGET_MS),
            'cut_link': dict(_summary(cut, cut_target), moved_or_armed_after_return=moved),
            'soak': {'minutes': minutes, 'unasked_kills': len(unasked), 'kills': unasked,
                     'station_frames': counts},
        }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--minutes', type=float, default=10.0, help='soak length (0: none)')
    parser.add_argument('--kills', type=int, default=30)
    parser.add_argument('--cuts', type=int, default=5)
    parser.add_argument('--loss', type=float, default=5.0, help='%% each way')
    parser.add_argument('--delay', type=float, default=50.0, help='ms each way')
    parser.add_argument('--jitter', type=float, default=20.0, help='ms (standard deviation)')
    parser.add_argument('--heartbeat-timeout', type=float, default=0.5)
    parser.add_argument('--json', help='also write the figures to this file')
    args = parser.parse_args(argv)
    result = run_link_bench(args.minutes, args.kills, args.cuts, args.loss, args.delay,
                            args.jitter, args.heartbeat_timeout,
                            progress=lambda line: print(line, flush=True))
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, 'w') as stream:
            json.dump(result, stream, indent=2)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
