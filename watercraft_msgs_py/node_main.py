"""Process entry points for the nodes: one node per process, or several in one.

Every node's console script is ``main = node_main_for(NodeClass)``; the table of nodes
(names, classes, groups) is ``watercraft_vision.tools.node_table``.  On shutdown
SIGINT and SIGTERM end the spin cleanly (so Fast DDS removes its shared-memory
files) and ``rclpy.try_shutdown()`` is always called.

A bad start-up parameter (wrong type, out of range, a missing or malformed params file)
ends the process before anything moves, with one line on stderr naming the file or the
override, the node, the parameter and what it expects, and exit status 2 (``params.py``).
"""

import os
import signal
import sys
import time

from watercraft_msgs_py.params import check_arguments
from watercraft_msgs_py.params import ParameterError
from watercraft_msgs_py.ros_env import apply_discovery_default
from watercraft_msgs_py.topics import DEFAULT_NAMESPACE

START_UP_REFUSED = 2    # exit status of a process that refused its parameters


# How often the spin looks at a stop request, s (at most this late; timers wake it sooner).
STOP_POLL_S = 0.1


class _StopRequest:
    """SIGINT and SIGTERM as a flag the spin loop reads.

    Not an exception raised from the handler: Python runs a handler wherever the main
    thread is, also inside rclpy's C++ taking a message, where pybind11 turns the
    exception into "RuntimeError: Unable to convert call argument" and the process ends
    with status 1 instead of running the nodes' shutdown hooks.
    """

    def __init__(self):
        self.requested = False

    def __call__(self, signum, frame):
        self.requested = True


def _refuse(prog, message):
    print(f'{prog}: error: {message}', file=sys.stderr, flush=True)
    return START_UP_REFUSED


def _rcl_error_line(exc):
    # rcl's message ends in a chain of ", at /path/file.c:123" source locations
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text.split(', at /')[0]


def spin_nodes(node_classes, args=None, namespace=None, multithreaded=True):
    """Create the given node classes in one process and spin them until interrupted.

    Parameters
    ----------
    node_classes : sequence of type
        rclpy Node subclasses whose ``__init__`` accepts ``**kwargs`` for ``Node``.
    args : list of str, optional
        Command-line arguments for ``rclpy.init`` (``--ros-args`` and the rest).
    namespace : str, optional
        Namespace for every node; default ``/watercraft``.  A
        ``--ros-args -r __ns:=/boat1`` remap in ``args`` overrides it, as ROS does.

    Returns
    -------
    int
        Process exit status: 0 on a clean shutdown, ``START_UP_REFUSED`` when a parameter
        or a params file was refused (one line on stderr, no node left running).
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.signals import SignalHandlerOptions

    namespace = namespace or DEFAULT_NAMESPACE
    argv = list(args or [])
    prog = os.path.basename(argv[0]) if argv else 'watercraft'
    # The params files and overrides are checked before rclpy.init, which would otherwise
    # fail a malformed file with a multi-line rcl error and leave type errors to each node.
    tables = [cls.PARAMETERS for cls in node_classes if hasattr(cls, 'PARAMETERS')]
    try:
        check_arguments(argv, tables, namespace)
    except ParameterError as exc:
        return _refuse(prog, exc)
    # Our own handlers, not rclpy's: rclpy's shuts the context down inside the signal, so
    # the nodes' shutdown hooks (the safety node's last "killed", thrust off) could not
    # publish any more.  Both signals set a flag that ends the spin at its next wake-up
    # (within STOP_POLL_S), and the hooks run.
    stop = _StopRequest()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    # before the middleware reads it: DDS stays on this host by default
    apply_discovery_default()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_implementation.RCLError as exc:
        return _refuse(prog, _rcl_error_line(exc))
    nodes = []
    executor = MultiThreadedExecutor() if multithreaded else SingleThreadedExecutor()
    status = 0
    try:
        for cls in node_classes:
            node = cls(namespace=namespace)
            nodes.append(node)
            executor.add_node(node)
        while not stop.requested and rclpy.ok():
            executor.spin_once(timeout_sec=STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, ParameterException) as exc:
        # what the checks before rclpy.init could not see (rclpy's own parameters)
        status = _refuse(prog, exc)
    finally:
        # nothing spins any more; the callbacks already handed to worker threads end first
        _finish_running_callbacks(executor)
        for node in nodes:
            shutdown_hook = getattr(node, 'on_shutdown', None)
            if shutdown_hook is not None:
                try:
                    shutdown_hook()
                except Exception as exc:  # noqa: BLE001 - shutdown must go on
                    print(f'{node.get_name()}: shutdown hook failed: {exc}', file=sys.stderr)
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return status


def _finish_running_callbacks(executor, timeout_s=2.0):
    """Let the callbacks a MultiThreadedExecutor still runs end while their nodes exist.

    The interrupt leaves the spin in the main thread while worker threads may still be in a
    callback; destroying the nodes under them makes those callbacks fail ("cannot use
    Destroyable") and rclpy prints each unretrieved failure at exit.  rclpy keeps the
    running tasks in ``_futures`` and has no public way to wait for them (its
    ``shutdown`` does not wait either).
    """
    deadline = time.monotonic() + timeout_s
    for task in list(getattr(executor, '_futures', ())):
        while not task.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        if task.done() and task.exception() is not None:
            print(f'callback failed while stopping: {task.exception()}', file=sys.stderr)


def node_main_for(node_class):
    """Return a console-script ``main`` that runs ``node_class`` alone in its process."""

    def main(args=None):
        argv = sys.argv if args is None else args
        # One node alone gains nothing from threads here (each node's callbacks share one
        # group, and serial I/O has threads of its own), and rclpy's MultiThreadedExecutor
        # was measured to stall a lone safety_node for 0.5 to 4 s at times (kill_bench);
        # the single-threaded executor never did.
        return spin_nodes([node_class], args=argv, multithreaded=False)

    main.__doc__ = f'Run {node_class.__name__} until SIGINT or SIGTERM.'
    return main
