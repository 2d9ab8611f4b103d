"""Two hosts on one machine for the shore link: the boat's nodes in one namespace, the shore
station in another, a veth link between them (tc netem on it), the devices simulated.

``TwoHostRig`` (root only) starts, in namespace ``boat``, the real ``safety_node``,
``thrust_node``, ``link_node`` and ``heading_node`` processes with the environment a user
would give them (no ``ROS_AUTOMATIC_DISCOVERY_RANGE``: the nodes' own default keeps DDS on
the boat), the stepper controllers and the compass as simulators on ptys in this process
(the wire is watched there: a motion is an ``AMOV`` away from off for both axes), and a
``ShoreStation`` whose socket lives in namespace ``shore``.  Used by the two-host tests and
by ``link_bench`` (soak and kill latency).
"""

import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import tempfile
import time

import yaml

from watercraft_control.core.calibration import dump_calibration
from watercraft_control.core.link.keys import write_key_file
from watercraft_control.core.switch_drive import off_counts_on_wire
from watercraft_control.shore.station import ShoreStation
from watercraft_control.sim.compass_sim import CompassSimulator
from watercraft_control.sim.compass_sim import SteadyTurn
from watercraft_control.sim.stepper_sim import StepperSimulator
from watercraft_msgs_py.netns import NetemUnavailable
from watercraft_msgs_py.netns import NetnsPair
from watercraft_msgs_py.ros_env import DISCOVERY_RANGE
from watercraft_msgs_py.ros_env import isolated_ros_env
from watercraft_msgs_py.udp_impairment import UdpImpairment

BOAT_PORT = 14550
NEUTRAL_HOLD_MARGIN_S = 0.4     # thrust_node's neutral_hold_s (0.2 s) and a margin
BOAT_NODES = ('safety_node', 'thrust_node', 'link_node', 'heading_node')


def console_script(name):
    candidate = os.path.join(os.path.dirname(sys.executable), name)
    return candidate if os.path.exists(candidate) else name


def boat_env(domain_id, log_dir):
    """The node processes' environment: this run's domain, and neither a discovery range
    nor the loopback-only Fast DDS profile (so only the nodes' own default keeps DDS home)."""
    env = isolated_ros_env(domain_id=domain_id, log_dir=log_dir)
    for name in (DISCOVERY_RANGE, 'WATERCRAFT_DDS_LAN', 'FASTRTPS_DEFAULT_PROFILES_FILE'):
        env.pop(name, None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


class TwoHostRig:
    """See the module docstring.

    Parameters
    ----------
    heartbeat_timeout_s : float
        safety_node's heartbeat timeout.
    boat_params : dict, optional
        Extra ``{node: {param: value}}`` for the boat's nodes.
    station : bool
        Start the shore station (False: a test brings its own ground station).
    log_dir : str, optional
        Where the node logs go (default: a temporary folder).
    """

    def __init__(self, heartbeat_timeout_s=0.5, boat_params=None, station=True, log_dir=None):
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.boat_params = boat_params or {}
        self.with_station = station
        self.dir = Path(tempfile.mkdtemp(prefix='watercraft_link_rig_'))
        self.log_dir = Path(log_dir or self.dir)
        self.pair = None
        self.procs = {}
        self.station = None
        self.stepper = self.compass = None
        self.key_file = self.dir / 'shore_link.key'
        self.domain_id = random.SystemRandom().randint(101, 200)
        self.relay = None
        self.impairment = 'none'
        self.kills_while_arming = []

    # -- set-up --------------------------------------------------------------------------
    def __enter__(self):
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        self.pair = NetnsPair().__enter__()
        self.key = write_key_file(self.key_file)
        self.stepper = StepperSimulator(link=str(self.dir / 'steppers'), tick_s=0.01).start()
        self.compass = CompassSimulator(link=str(self.dir / 'compass'), baud=4800,
                                        rate_hz=10.0, profile=SteadyTurn(40.0, 1.0)).start()
        calibration = self.dir / 'rotary_switches.yaml'
        calibration.write_text(dump_calibration(self.stepper.truth, header='simulator truth'))
        # as on the wire: thrust_node runs with the default count offset
        self.off = off_counts_on_wire(self.stepper.truth)
        params = {
            'safety_node': {'heartbeat_timeout_s': self.heartbeat_timeout_s},
            'thrust_node': {'port': self.stepper.port, 'calibration_file': str(calibration)},
            'link_node': {'key_file': str(self.key_file), 'port': BOAT_PORT,
                          'diagnostics_period_s': 0.5},
            'heading_node': {'port': self.compass.port, 'baud': 4800},
        }
        for node, extra in self.boat_params.items():
            params.setdefault(node, {}).update(extra)
        self.params_file = params_file = self.dir / 'params.yaml'
        params_file.write_text(yaml.safe_dump(
            {f'/**/{node}': {'ros__parameters': values} for node, values in params.items()}))
        self.env = env = boat_env(self.domain_id, str(self.log_dir))
        for name in BOAT_NODES:
            self.spawn_boat(name, [console_script(name), '--ros-args', '--params-file',
                                   str(params_file)], env)
        if self.with_station:
            self.station = self.shore_station()
        return self

    def spawn_boat(self, name, argv, env):
        log = open(self.log_dir / f'{name}.log', 'w')
        self.procs[name] = (self.pair.popen(self.pair.boat, argv, env=env, stdout=log,
                                            stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL), log)
        return self.procs[name][0]

    def impair(self, loss_pct, delay_ms, jitter_ms):
        """Loss, delay and jitter on the link: tc netem on the veth, or, on a kernel without
        netem, a UDP relay in namespace ``shore`` that the station then talks through."""
        try:
            self.pair.netem(loss_pct, delay_ms, jitter_ms)
            self.impairment = f'tc netem: {loss_pct} % loss, {delay_ms} +- {jitter_ms} ms'
            return self.impairment
        except NetemUnavailable:
            pass
        relay = UdpImpairment((self.pair.shore_address, 0), (self.pair.boat_address, BOAT_PORT),
                              loss=loss_pct / 100.0, delay_s=delay_ms / 1000.0,
                              jitter_s=jitter_ms / 1000.0)
        with self.pair.enter(self.pair.shore):
            relay.start()
        self.relay = relay
        if self.station is not None:
            self.station.stop()
            self.station = self.shore_station()
        self.impairment = (f'UDP relay in the shore namespace (no netem in this kernel): '
                           f'{loss_pct} % loss, {delay_ms} +- {jitter_ms} ms each way')
        return self.impairment

    def link_target(self):
        """Where a shore station sends: the impairment relay when there is one, else the
        boat's link node."""
        return self.relay.address if self.relay else (self.pair.boat_address, BOAT_PORT)

    def shore_station(self, **kwargs):
        """A started ShoreStation in namespace ``shore``, aimed at the boat (through the
        impairment relay when there is one)."""
        kwargs.setdefault('relay_closed', True)
        station = ShoreStation(self.link_target(), self.key, bind=(self.pair.shore_address, 0),
                               **kwargs)
        with self.pair.enter(self.pair.shore):
            station.start()
        return station

    def stop(self):
        """Stop the station, the node processes (SIGINT, by PID), the simulators, the
        namespaces."""
        if self.station is not None:
            self.station.stop()
            self.station = None
        if self.relay is not None:
            self.relay.stop()
            self.relay = None
        for name in list(self.procs):
            self.end_process(name)
        for device in (self.stepper, self.compass):
            if device is not None:
                device.stop()
        self.stepper = self.compass = None
        if self.pair is not None:
            self.pair.destroy()
            self.pair = None

    def end_process(self, name):
        proc, log = self.procs.pop(name)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.terminate()
                proc.wait(10.0)
        log.close()
        return proc.returncode

    def log_text(self, name):
        return (self.log_dir / f'{name}.log').read_text(errors='replace')

    def check_running(self):
        for name, (proc, _) in self.procs.items():
            if proc.poll() is not None:
                raise RuntimeError(f'{name} exited ({proc.returncode}):\n'
                                   + '\n'.join(self.log_text(name).splitlines()[-15:]))

    # -- the wire ------------------------------------------------------------------------
    def _both(self, since_s, moving):
        times = []
        for axis, off in self.off.items():
            prefix = f'@{axis} AMOV '

            def wanted(line, prefix=prefix, off=off):
                return line.startswith(prefix) and (line[len(prefix):] != str(off)) == moving

            t = self.stepper.first_time(wanted, since_s)
            if t is None:
                return None
            times.append(t)
        return max(times)

    def motion_since(self, since_s):
        """When both axes had been commanded away from off after ``since_s`` (or None)."""
        return self._both(since_s, True)

    def off_since(self, since_s):
        """When both axes had been commanded to off after ``since_s`` (or None)."""
        return self._both(since_s, False)

    def moves_since(self, since_s):
        """Every AMOV away from off on either axis after ``since_s``."""
        off = {f'@{axis} AMOV {steps}' for axis, steps in self.off.items()}
        return [line for line in self.stepper.received_lines(since_s)
                if ' AMOV ' in line and line not in off]

    def wait(self, predicate, timeout_s, what):
        deadline = time.monotonic() + timeout_s
        while True:
            value = predicate()
            if value:
                return value
            self.check_running()
            if time.monotonic() >= deadline:
                raise TimeoutError(f'{what} not seen within {timeout_s:.1f} s')
            time.sleep(0.005)

    # -- steps ---------------------------------------------------------------------------
    def arm(self, timeout_s=30.0):
        """Re-arm from the station (retried while the boat's graph starts up)."""
        deadline = time.monotonic() + timeout_s
        message = ''
        while time.monotonic() < deadline:
            self.check_running()
            self.station.neutral()
            ok, message = self.station.rearm(timeout_s=2.0)
            if ok:
                return message
            time.sleep(0.2)
        raise TimeoutError(f'no re-arm within {timeout_s:.0f} s: {message}')

    def _drive_after_neutral(self, surge, start, attempts=4):
        """Drive ``surge`` once thrust_node has taken the neutral; the motion time, or None
        when the boat was killed meanwhile.

        thrust_node wants the neutral held for its neutral_hold_s (0.2 s) after the clear
        reached it, which this side cannot see: a starved boat may hear the clear later than
        the margin allows, and then the stick pushed too early moves nothing.  As an
        operator would, centre the stick again, longer each time, and push again.
        """
        for attempt in range(attempts):
            time.sleep(NEUTRAL_HOLD_MARGIN_S * (attempt + 1))
            self.station.drive(surge, 0.0)
            try:
                moving = self.wait(lambda: self.motion_since(start) or
                                   self.station.state().armed is False, 3.0, 'motion')
            except TimeoutError:
                self.station.neutral()
                continue
            return moving if self.station.state().armed is not False else None
        raise TimeoutError(f'motion after the re-arm not seen after {attempts} pushes of the '
                           'stick, each after a longer neutral')

    def arm_and_drive(self, surge=0.6, timeout_s=30.0):
        """Armed and both switches commanded ahead; returns the time motion was on the wire.

        A kill between the re-arm and the motion (a starved machine can stall a node past
        its watchdog) is recorded in ``self.kills_while_arming`` with its causes, and the
        boat is re-armed.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            self.arm(max(1.0, deadline - time.monotonic()))
            start = time.monotonic()
            self.station.neutral()
            # the neutral-first rule: drive once the boat has taken a neutral command
            # the boat's heartbeat says armed first (the snapshot may still hold the kill)
            snap = self.station.wait_for(lambda s: s.armed, 5.0)
            if snap is not None:
                snap = self.station.wait_for(
                    lambda s: s.armed is False or s.drive_gate == 'open', 10.0)
            if snap is not None and snap.armed:
                moving = self._drive_after_neutral(surge, start)
                if moving and self.station.state().armed is not False:
                    return moving
            causes = self.station.wait_for(lambda s: s.kill_causes, 4.0)
            self.kills_while_arming.append(
                list(causes.kill_causes) if causes else ['unknown (no cause heard)'])
            if time.monotonic() > deadline:
                raise TimeoutError(f'killed again after each re-arm: {self.kills_while_arming}')
