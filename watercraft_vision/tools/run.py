"""``watercraft run``: any set of nodes in one process, without ``ros2 launch``.

    watercraft run                          # the six nodes of the boat (and the overlay)
    watercraft run psi_node horizon_node    # just these
    watercraft run --params-file my.yaml --namespace /boat1
    watercraft run --sim                    # the whole boat on one machine (simulated devices)

With ``--sim``, safety_node, thrust_node and link_node run in processes of their own (as on
the boat): the vision nodes, the simulated devices and the camera bag share this process's
interpreter, and a stall there (a 0.5 s GIL or CPU starvation on a 2-core machine) must not
trip the safety node's stall watchdog or delay a kill.
"""

import argparse
import os
import signal
import sys

from watercraft_msgs_py.cli import plain_text
from watercraft_msgs_py.topics import DEFAULT_NAMESPACE
from watercraft_vision.tools.node_table import CONTROL_NODES
from watercraft_vision.tools.node_table import load_node_class
from watercraft_vision.tools.node_table import NODES
from watercraft_vision.tools.node_table import VISION_NODES

DEFAULT_NODES = VISION_NODES + CONTROL_NODES
# With --sim these run as child processes (their console scripts), never beside the rest.
OWN_PROCESS_NODES = ('safety_node', 'thrust_node', 'link_node')


def register(subparsers):
    parser = subparsers.add_parser(
        'run', help='run a set of nodes in one process (MultiThreadedExecutor)',
        description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('nodes', nargs='*', metavar='NODE',
                        help=f'nodes to run (default: all). Known: {", ".join(NODES)}')
    parser.add_argument('--params-file', help='ROS 2 parameters YAML (default: the installed '
                        'config/watercraft.yaml)')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                        help='namespace of every node (default: %(default)s)')
    parser.add_argument('--sim', action='store_true',
                        help='simulated compass, stepper controllers and shore station on '
                        'pseudo-terminals, the camera from a bag: the whole boat on one machine')
    parser.add_argument('--bag', help='with --sim: the camera bag to loop (default: the '
                        'bundled sample)')
    parser.add_argument('--rate', type=float, default=1.0, help='with --sim: bag play rate')
    parser.add_argument('--no-shore', action='store_true', help='with --sim: no built-in shore '
                        'station (run `watercraft shore [--console]` yourself)')
    # An option with REMAINDER, not a positional: a positional REMAINDER after the NODE list
    # never sees arguments that start with '--' (argparse takes them for unknown options).
    parser.add_argument('--ros-args', dest='ros_args', nargs=argparse.REMAINDER, default=[],
                        metavar='ARG', help='the rest is passed to rclpy as is (e.g. '
                        '--ros-args --params-file mine.yaml, read after the shipped one)')
    parser.set_defaults(handler=run_command)


def _params_file(path):
    from watercraft_msgs_py.paths import find_share_file
    if path:
        return path
    try:
        return str(find_share_file('config', 'watercraft.yaml'))
    except FileNotFoundError:
        return None


def run_command(args):
    from watercraft_msgs_py.cli import CommandError
    from watercraft_msgs_py.node_main import spin_nodes
    from watercraft_msgs_py.params import check_arguments
    from watercraft_msgs_py.params import ParameterError

    names = list(args.nodes) or list(DEFAULT_NODES)
    try:
        classes = [load_node_class(name) for name in names]
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    ros_args = ['watercraft']
    params = _params_file(args.params_file)
    extra = list(args.ros_args or [])
    ros_args += ['--ros-args']
    if params:
        ros_args += ['--params-file', params]
    try:
        # before any simulator starts: a refused parameter must leave nothing running
        check_arguments(ros_args + extra, [cls.PARAMETERS for cls in classes], args.namespace)
    except ParameterError as exc:
        raise CommandError(str(exc)) from None
    if args.sim:
        from watercraft_control.sim.world import SimWorld
        with SimWorld(bag=args.bag, rate=args.rate, namespace=args.namespace,
                      shore=not args.no_shore) as world:
            ros_args += ['--params-file', world.params_file]
            print(world.describe(), flush=True)
            if sys.stdin is not None and sys.stdin.isatty():
                # shore-station keys in this terminal; q stops the whole run
                world.start_keys(on_quit=lambda: os.kill(os.getpid(), signal.SIGINT))
            own = [name for name in names if name in OWN_PROCESS_NODES]
            rest = [cls for name, cls in zip(names, classes) if name not in OWN_PROCESS_NODES]
            with NodeProcesses(own, ros_args[2:] + extra, args.namespace, world.dir):
                if rest:
                    return spin_nodes(rest, args=ros_args + extra, namespace=args.namespace)
                return _wait_for_interrupt()
    return spin_nodes(classes, args=ros_args + extra, namespace=args.namespace)


class NodeProcesses:
    """Context manager: each named node's console script as a child process, stopped by PID.

    The children log to this terminal; they share this process's ROS domain.
    """

    def __init__(self, names, ros_args, namespace, log_dir):
        self.names = names
        self.ros_args = ros_args
        self.namespace = namespace
        self.log_dir = log_dir
        self.procs = []

    def __enter__(self):
        from watercraft_msgs_py.procs import NodeProcess

        env = {'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID') or '0'}
        try:
            for name in self.names:
                command = [name, '--ros-args', '-r', f'__ns:={self.namespace}'] + self.ros_args
                self.procs.append(NodeProcess(command, env=env, name=name,
                                              log_dir=self.log_dir,
                                              inherit_output=True).start())
        except BaseException:
            self.__exit__()
            raise
        return self.procs

    def __exit__(self, *exc):
        # the thrust node first: it puts the switches at off while the kill state still flows
        for proc in sorted(self.procs, key=lambda p: p.name != 'thrust_node'):
            try:
                proc.stop()
            except Exception as error:  # noqa: BLE001 - stop the others regardless
                print(f'{proc.name}: {error}', file=sys.stderr)
        return False


def _wait_for_interrupt():
    import threading

    stopped = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopped.set())
    while not stopped.wait(0.5):
        pass
    return 0
