"""The whole boat on one machine: simulated devices for ``watercraft run --sim``.

``SimWorld`` starts, in this process:
- a fluxgate compass on a pty (NMEA HDG at 10 Hz, 4800 baud, a slow steady turn),
- the two stepper controllers and their spring-loaded switches on a pty (57600 baud),
- the shore station (``ShoreStation``: signed MAVLink 2 over UDP on 127.0.0.1 to the
  link node, heartbeat at 10 Hz, relay closed), with a key file of the run's own,
- the camera: the camera topics of a bag, looped, on their own rclpy context,
and writes a params file that points heading_node and thrust_node at the ptys (and
thrust_node at the simulator's true calibration, as a measured calibration would be) and
link_node at the key and a free UDP port on 127.0.0.1.
"""

import os
from pathlib import Path
import shutil
import socket
import tempfile
import threading

import yaml

from watercraft_msgs_py import topics as T


def default_sample_bag():
    from watercraft_msgs_py.paths import find_share_file
    for name in ('turn_crossing', 'calm_obstacles'):
        try:
            return str(find_share_file('bags', name))
        except FileNotFoundError:
            continue
    raise FileNotFoundError('no sample bag found (bags/turn_crossing); give --bag')


def free_udp_port(host='127.0.0.1', exclude=()):
    """A UDP port free on ``host`` now (the link node binds it a moment later), not one of
    ``exclude`` (ports handed out but not bound yet, which the kernel may offer again)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind((host, 0))
            port = sock.getsockname()[1]
        if port not in exclude:
            return port


def free_tcp_port(host='127.0.0.1'):
    """A TCP port free on ``host`` now (the view stream node binds it a moment later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


class SimWorld:
    """Simulated compass, stepper controllers, shore station and camera; a context manager.

    Parameters
    ----------
    bag : str, optional
        Camera bag to loop (default: the bundled sample).  Only its camera topics are played:
        the heading comes from heading_node reading the simulated compass.
    rate : float
        Bag play rate.
    namespace : str
        Namespace of the boat's graph.
    heading_deg, turn_rate_deg_s : float
        The simulated compass's profile: a steady turn from ``heading_deg``.
    camera, shore : bool
        Play the camera bag; run the shore station (heartbeat, relay closed).
    shore_drives : bool
        The shore station sends MANUAL_CONTROL (False: it only heartbeats, arms and kills,
        for a test that commands cmd_vel itself).
    compass_profile : callable, optional
        ``profile(t_s) -> heading_deg`` for the compass instead of the steady turn (e.g. a
        ``RecordedProfile`` of a bag's headings).
    """

    def __init__(self, bag=None, rate=1.0, namespace=T.DEFAULT_NAMESPACE, heading_deg=40.0,
                 turn_rate_deg_s=1.0, camera=True, shore=True, compass_profile=None,
                 shore_drives=True):
        self.bag = bag
        self.rate = rate
        self.namespace = namespace
        self.heading_deg = heading_deg
        self.turn_rate_deg_s = turn_rate_deg_s
        self.camera = camera
        self.with_shore = shore
        self.shore_drives = shore_drives
        self.compass_profile = compass_profile
        self.dir = Path(tempfile.mkdtemp(prefix='watercraft_sim_'))
        self.compass = self.steppers = self.shore = None
        self.params_file = str(self.dir / 'sim_params.yaml')
        self.key_file = self.dir / 'shore_link.key'
        self.link_port = free_udp_port()
        self.view_port = free_tcp_port()
        self._player = None
        self._player_context = None
        self._player_thread = None

    def __enter__(self):
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        from watercraft_control.core.calibration import dump_calibration
        from watercraft_control.core.link.keys import write_key_file
        from watercraft_control.shore.station import ShoreStation
        from watercraft_control.sim.compass_sim import CompassSimulator
        from watercraft_control.sim.compass_sim import SteadyTurn
        from watercraft_control.sim.stepper_sim import StepperSimulator

        self.compass = CompassSimulator(
            link=str(self.dir / 'compass'), baud=4800, rate_hz=10.0,
            profile=self.compass_profile or SteadyTurn(self.heading_deg,
                                                       self.turn_rate_deg_s)).start()
        self.steppers = StepperSimulator(link=str(self.dir / 'steppers'), baud=57600).start()
        calibration_file = self.dir / 'sim_rotary_switches.yaml'
        calibration_file.write_text(dump_calibration(
            self.steppers.truth, header="the stepper simulator's true calibration"))
        params = {
            '/**/heading_node': {'ros__parameters': {
                'port': self.compass.port, 'baud': 4800}},
            '/**/thrust_node': {'ros__parameters': {
                'port': self.steppers.port, 'baud': 57600,
                'calibration_file': str(calibration_file)}},
            '/**/link_node': {'ros__parameters': {
                'key_file': str(self.key_file), 'bind_address': '127.0.0.1',
                'port': self.link_port}},
            '/**/view_stream_node': {'ros__parameters': {
                'key_file': str(self.key_file), 'bind_address': '127.0.0.1',
                'port': self.view_port}},
        }
        key = write_key_file(self.key_file)
        Path(self.params_file).write_text(yaml.safe_dump(params, sort_keys=False))
        if self.with_shore:
            self.shore = ShoreStation(('127.0.0.1', self.link_port), key,
                                      # not port 0: the kernel could hand the shore
                                      # the link port, free until link_node binds it
                                      bind=('127.0.0.1', free_udp_port(
                                          exclude={self.link_port})), relay_closed=True,
                                      drives=self.shore_drives).start()
        if self.camera:
            self._start_camera()
        return self

    def _start_camera(self):
        import rclpy
        from rclpy.context import Context

        from watercraft_msgs_py.bag import bag_info
        from watercraft_msgs_py.bag.play import BagPlayer

        bag = self.bag or default_sample_bag()
        info = bag_info(bag)
        wanted = [t.name for t in info.topics
                  if t.name.endswith('/' + T.CAMERA_IMAGE) or t.name.endswith('/' + T.CAMERA_INFO)]
        remap = {}
        for name in wanted:
            suffix = T.CAMERA_IMAGE if name.endswith(T.CAMERA_IMAGE) else T.CAMERA_INFO
            remap[name] = '/' + '/'.join(p for p in (self.namespace.strip('/'), suffix) if p)
        self._player_context = Context()
        rclpy.init(context=self._player_context)
        self._player = BagPlayer(self._player_context, bag, rate=self.rate, topics=wanted,
                                 loop=True, remap=remap, start_delay_s=1.0)
        self._player_thread = threading.Thread(target=self._play, name='sim-camera',
                                               daemon=True)
        self._player_thread.start()
        self.bag = bag

    def _play(self):
        try:
            self._player.play()
        except Exception as exc:  # noqa: BLE001 - the camera failing must not stop the boat
            print(f'sim camera stopped: {exc}', flush=True)

    def describe(self):
        lines = ['watercraft run --sim: the whole boat on this machine',
                 f'  compass (NMEA HDG, 4800 baud): {self.compass.port}',
                 f'  stepper controllers (KTA-290, 57600 baud): {self.steppers.port}',
                 (f'  shore station: signed MAVLink 2 to link_node on udp 127.0.0.1:'
                  f'{self.link_port}, heartbeat 10 Hz, relay closed' if self.shore else
                  f'  shore station: none (run your own): watercraft shore --boat '
                  f'127.0.0.1:{self.link_port} --key-file {self.key_file} --view-port '
                  f'{self.view_port} [--console]'),
                 f'  camera: {self.bag or "off"} (looped)']
        if self.shore:
            lines.append('  the boat starts KILLED: re-arm it with key r here, then drive it '
                         'with w/s/a/d (space = neutral, k = kill, q = quit)')
        else:
            # no shore keys in this terminal: the banner must not offer them
            lines.append('  the boat starts KILLED: re-arm it from your shore station (its '
                         'key r), then drive it from there')
        return '\n'.join(lines)

    def start_keys(self, stream=None, on_quit=None):
        """Shore-station keys from a terminal (``watercraft shore``'s keys, q quits).

        Runs in a daemon thread; ``on_quit`` is called after q (e.g. to stop the process).
        """
        from watercraft_control.shore.cli import run_operator

        if self.shore is None:
            return None

        def keys():
            if run_operator(self.shore, stream=stream) == 'quit' and on_quit is not None:
                on_quit()

        thread = threading.Thread(target=keys, name='sim-shore-keys', daemon=True)
        thread.start()
        return thread

    def stop(self):
        import rclpy

        if self._player is not None:
            self._player.stop()
            if self._player_thread is not None:
                # close the bag only once its reader is done with it
                self._player_thread.join(5.0)
                self._player_thread = None
            self._player.close()
            self._player = None
        if self._player_context is not None:
            rclpy.try_shutdown(context=self._player_context)
            self._player_context = None
        for device in (self.shore, self.steppers, self.compass):
            if device is not None:
                try:
                    device.stop()
                except Exception as exc:  # noqa: BLE001 - stop the rest regardless
                    print(f'sim: stopping {type(device).__name__} failed: {exc}')
        self.shore = self.steppers = self.compass = None
        if self.dir.exists() and os.environ.get('WATERCRAFT_KEEP_SIM') != '1':
            shutil.rmtree(self.dir, ignore_errors=True)
