"""Graph test: a bag's commands and headings through the real control node processes.

The compass simulator plays the bag's heading profile (from its sidecar) on a pty read by
heading_node; the bag's cmd_vel is played into thrust_node, which drives the stepper
simulator; the shore station keeps the heartbeat and re-arms. Checked: every
published heading within 0.5 degrees of the sentence the compass sent, and the detents
those of the pure controller fed the same commands (the node adds only timing).
"""

from collections import Counter
import json
import math
from pathlib import Path
import re
import time
import warnings

import pytest
from thrust_operator import NeutralFirst

from watercraft_control.core.mixer import mix_skid_steer
from watercraft_control.core.mixer import twist_to_throttle_steering
from watercraft_control.core.thrust_logic import ThrustConfig
from watercraft_control.core.thrust_logic import ThrustController
from watercraft_control.nodes.thrust_node import PARAMETERS as THRUST_PARAMETERS
from watercraft_control.sim.compass_sim import RecordedProfile
from watercraft_control.sim.world import SimWorld
from watercraft_msgs_py.procs import NodeProcess
from watercraft_msgs_py.procs import wait_for_node
from watercraft_msgs_py.testing import spin_until

BAG = Path(__file__).resolve().parent.parent / 'bags' / 'turn_crossing'
NS = '/watercraft'
# The operator's neutral command stops when the player starts; the player's start-up (it
# waits for its subscriber) must not count as a command timeout, which would close the
# neutral-first gate again before the bag's first command.
CMD_TIMEOUT_S = 3.0
# This test follows the commands' path, not the watchdogs (test_safety_node.py and
# test_kill_chain.py time those).  On a starved machine a half-second stall lost the shore
# heartbeat and the stepper controller's replies mid-bag: the boat was killed and, neutral
# first, rightly never moved again on the bag's commands.  So the watchdogs are patient here.
PATIENT_S = 2.0
EXTRA_ARGS = {
    'thrust_node': ['-p', f'cmd_timeout_s:={CMD_TIMEOUT_S}', '-p', f'kill_timeout_s:={PATIENT_S}',
                    '-p', 'reply_timeout_s:=0.3'],
    'safety_node': ['-p', f'heartbeat_timeout_s:={PATIENT_S}', '-p', f'stall_kill_s:={PATIENT_S}'],
}


def model_detents(commands, t_end_s, step_s=0.01):
    """Detents the pure controller gives for ``commands`` [(t_s, linear_x, angular_z)]."""
    p = THRUST_PARAMETERS.defaults()
    controller = ThrustController(ThrustConfig(
        detent_interval_s=p['detent_interval_s'], reverse_delay_s=p['reverse_delay_s'],
        cmd_timeout_s=CMD_TIMEOUT_S, kill_timeout_s=PATIENT_S,
        hysteresis=p['hysteresis']))
    controller.on_positions_established(-2.0)
    controller.on_kill_state(-1.0, False)
    # the probe's neutral command (10 Hz) until the bag's first command, as in the test
    neutral = [(round(-0.9 + 0.1 * i, 3), 0.0, 0.0) for i in range(9)]
    out, pending, t = [], neutral + list(commands), -1.0
    while t <= t_end_s:
        controller.on_kill_state(t, False)  # the safety node republishes every 0.1 s
        while pending and pending[0][0] <= t:
            _, vx, wz = pending.pop(0)
            throttle, steering = twist_to_throttle_steering(
                vx, wz, p['max_surge_speed'], p['max_yaw_rate'])
            mix = mix_skid_steer(throttle, steering, p['steering_throttle_mix'],
                                 p['thrust_asymmetry'])
            controller.on_command(t, mix.port, mix.starboard)
        out.append(tuple(controller.update(t)))
        t += step_s
    return out


# A stall of the machine long enough for a watchdog to stop the boat voids an attempt
# (the bag is 2 s long); what thrust_node logs then, one line per change of its reason.
ATTEMPTS = 3
STALL_CAUSES = ('killed', 'stepper controller lost', 'command older than',
                'positions not established')


@pytest.mark.graph
def test_bag_headings_and_commands_through_the_control_nodes(ros_context, executor, tmp_path):
    from geometry_msgs.msg import Twist
    import rclpy
    from std_msgs.msg import Float64
    from std_msgs.msg import Int8MultiArray

    from watercraft_msgs_py.bag.play import BagPlayer

    truth = json.loads((BAG.parent / f'{BAG.name}.truth.json').read_text())
    t0 = truth['compass'][0]['stamp_ns']
    profile_file = tmp_path / 'headings.txt'
    profile_file.write_text(''.join(f'{(c["stamp_ns"] - t0) / 1e9:.3f} {c["heading_deg"]:.4f}\n'
                                    for c in truth['compass']))
    commands = [((c['stamp_ns'] - truth['cmd_vel'][0]['stamp_ns']) / 1e9, c['linear_x'],
                 c['angular_z']) for c in truth['cmd_vel']]

    def thrust_said():
        # thrust_node's lines: one per change of why it holds the switches, and its errors
        log = tmp_path / 'thrust_node.stderr.log'
        return [line for line in (log.read_text() if log.exists() else '').splitlines(
            keepends=True) if 'thrust_node]' in line]

    def cmd_vel_readers(node):
        # every subscription on cmd_vel (0 until thrust_node's is among them)
        infos = node.get_subscriptions_info_by_topic(f'{NS}/cmd_vel')
        return len(infos) if any(i.node_name == 'thrust_node' for i in infos) else 0

    def logged_at(line):
        # a ROS log line's wall-clock stamp: [INFO] [1798080200.157048951] [name]: ...
        stamp = re.search(r'\[(\d+\.\d+)\]', line)
        return float(stamp.group(1)) if stamp else math.inf

    # the shore station arms over the link but does not drive: the bag's cmd_vel does
    with SimWorld(camera=False, compass_profile=RecordedProfile(profile_file, loop=True),
                  shore_drives=False) as world:
        procs = [NodeProcess([name, '--ros-args', '-r', f'__ns:={NS}', '--params-file',
                              world.params_file] + EXTRA_ARGS.get(name, []), name=name,
                             log_dir=tmp_path).start()
                 for name in ('heading_node', 'thrust_node', 'safety_node', 'link_node')]
        try:
            node = rclpy.create_node('control_probe', namespace=NS, context=ros_context)
            executor.add_node(node)
            headings, detents = [], []
            node.create_subscription(Float64, 'compass/heading_deg',
                                     lambda m: headings.append((time.monotonic(), m.data)), 50)
            node.create_subscription(Int8MultiArray, 'thrust/detents',
                                     lambda m: detents.append((time.monotonic(),
                                                               tuple(m.data))), 50)
            for proc in procs:
                wait_for_node(node, proc.name, namespace=NS, timeout_s=30, processes=procs)
            spin_until(executor, lambda: len(headings) >= 5, 20, 'headings')
            # neutral first: zero until thrust_node reports that it may move, and on
            # until the bag's first command is out (no command timeout in between)
            operator = NeutralFirst(node)
            neutral = node.create_publisher(Twist, 'cmd_vel', 10)
            hand_off = [False]                    # the operator's hand off the stick
            node.create_timer(0.1, lambda: hand_off[0] or neutral.publish(Twist()))
            for attempt in range(1, ATTEMPTS + 1):
                deadline = time.monotonic() + 20
                while not world.shore.rearm()[0]:
                    assert time.monotonic() < deadline, 'the boat could not be re-armed'
                    executor.spin_once(timeout_sec=0.2)
                hand_off[0], operator.reason = False, None
                spin_until(executor, lambda: operator.may_move, 20, 'thrust_node may move')
                # The player publishes from this probe, whose participant thrust_node has
                # known since the start.  A player in a context of its own is a new
                # participant, which each side discovers on its own: the player seeing
                # thrust_node's subscription says nothing of when thrust_node hears the
                # player, and the bag lasts 2 s.  It waits for every subscription on
                # cmd_vel, thrust_node's among them: waiting for fewer let it start as soon
                # as another matched, and the bag's first second went unheard by a
                # thrust_node still discovering the player (volatile topic).
                spin_until(executor, lambda: cmd_vel_readers(node), 20,
                           "thrust_node's cmd_vel subscription")
                readers = cmd_vel_readers(node)
                player = BagPlayer(node, BAG, topics=[f'{NS}/cmd_vel'],
                                   wait_for_subscribers=readers)
                hand_off[0] = True
                said_before = len(thrust_said())
                detents.clear()
                player.start()
                spin_until(executor, player.done.is_set, 30, 'bag played')
                assert player.wait(0), 'the player did not end'      # raises its error
                bag_end_s = time.time()
                spin_until(executor, lambda: detents and detents[-1][1] == (0, 0),
                           CMD_TIMEOUT_S + 5, 'off after the commands stopped')
                player.close()
                if any(d != (0, 0) for _, d in detents):
                    break
                # nothing moved: void only when thrust_node says a watchdog stopped it while
                # the bag played (its command timeout after the bag is no such stop)
                said = [line for line in thrust_said()[said_before:]
                        if logged_at(line) <= bag_end_s]
                stops = [line for line in said if any(cause in line for cause in STALL_CAUSES)]
                assert stops, f'the bag moved nothing, and thrust_node said only: {said}'
                warnings.warn(f'attempt {attempt} of the bag moved nothing, stopped by a '
                              f'watchdog on this starved machine: {stops}')
        finally:
            codes = {proc.name: proc.stop() for proc in procs}
        sent = list(world.compass.sent)

    assert all(code == 0 for code in codes.values()), codes
    # headings: the published ones are, in order, the sentences the compass sent (within
    # 0.5 degrees; NMEA carries 0.1): none invented, none out of order.  Sentences written
    # before heading_node attached wait in the pty and are read late, so match in order.
    checked, index = 0, 0
    for received, value in headings:
        while index < len(sent) and abs((value - sent[index].heading_deg + 180.0) % 360.0
                                        - 180.0) > 0.5:
            index += 1
        assert index < len(sent), f'heading {value} was never sent (or out of order)'
        assert sent[index].time_s <= received + 0.5, 'published before it was sent'
        checked += 1
    assert checked >= 10
    assert 0.0 <= min(v for _, v in headings) and max(v for _, v in headings) < 360.0

    # detents: the same states as the pure controller, held the same way; off at the end
    expected = model_detents(commands, commands[-1][0] + 1.0)
    thrust_log = ''.join(thrust_said())
    # its log says why it held the switches, a line per change: killed at the start, the
    # re-arm's neutral first, free to move, and the command timeout after the bag
    for said in ('held at off: killed', 'held at off: waiting for a neutral command',
                 'free to move', f'held at off: command older than {CMD_TIMEOUT_S:g} s'):
        assert said in thrust_log, (said, thrust_log)
    assert detents, f'no thrust/detents during the bag; thrust_node said:\n{thrust_log}'
    seen = [d for _, d in detents]
    moving = [d for d in expected if d != (0, 0)]
    assert moving, 'the bag commands motion'
    expected_held = Counter(moving).most_common(1)[0][0]
    held = Counter(d for d in seen if d != (0, 0)).most_common(2)
    assert expected_held in [state for state, _ in held], (held, expected_held, thrust_log)
    extremes = lambda states, i, f: f(s[i] for s in states)  # noqa: E731
    for i in (0, 1):
        assert extremes(seen, i, max) <= extremes(expected, i, max)
        assert extremes(seen, i, min) >= extremes(expected, i, min)
    assert seen[-1] == (0, 0), 'commands stopped: the switches go back to off'
    assert not math.isnan(sum(sum(s) for s in seen))
