"""Process entry points for the nodes: one node per process, or several in one.

Every node's console script is ``main = node_main_for(NodeClass)``; the table of nodes
(names, classes, groups) is ``watercraft_vision.tools.node_table``.  Shutdown follows
platform.md: SIGINT and SIGTERM end the spin cleanly (so Fast DDS removes its shared-memory
files) and ``rclpy.try_shutdown()`` is always called.
"""

import signal
import sys

from watercraft_msgs_py.topics import DEFAULT_NAMESPACE

def _sigterm_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def spin_nodes(node_classes, args=None, namespace=None, multithreaded=True):
    """Create the given node classes in one process and spin them until interrupted.

    Parameters
    ----------
    node_classes : sequence of type
        rclpy Node subclasses whose ``__init__`` accepts ``**kwargs`` for ``Node``.
    args : list of str, optional
        Command-line arguments for ``rclpy.init`` (``--ros-args`` and the rest).
    namespace : str, optional
        Namespace for every node; default ``/watercraft`` (interfaces.md).  A
        ``--ros-args -r __ns:=/boat1`` remap in ``args`` overrides it, as ROS does.

    Returns
    -------
    int
        Process exit status (0 on a clean shutdown).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.executors import SingleThreadedExecutor

    from rclpy.signals import SignalHandlerOptions

    # Our own handlers, not rclpy's: rclpy's shuts the context down inside the signal, so
    # the nodes' shutdown hooks (the safety node's last "killed", thrust off) could not
    # publish any more.  Both signals become KeyboardInterrupt in the main thread, which
    # leaves the spin at its next wake-up (every node has timers) and runs the hooks.
    signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    signal.signal(signal.SIGINT, _sigterm_as_interrupt)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    executor = MultiThreadedExecutor() if multithreaded else SingleThreadedExecutor()
    try:
        for cls in node_classes:
            node = cls(namespace=namespace or DEFAULT_NAMESPACE)
            nodes.append(node)
            executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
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
    return 0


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
