"""A ``cmd_vel`` flood for the kill benchmark: republish the current command at a high rate.

``python -m watercraft_control.tools.cmd_flood --rate 5000`` follows
``thrust/differential`` (the benchmark's own commander, 20 Hz) and publishes the same
command as ``cmd_vel`` at ``--rate`` Hz (``linear.x = port * --max-surge-speed``; both
sides equal), so the flood never contradicts the commander (neutral after a re-arm
included) and only adds load.  It runs as a process of its own so that its publishing does
not share an interpreter with the benchmark's wire time-stamping.  It prints the rate it
reached at SIGINT.
"""

import argparse
import signal
import sys
import threading
import time

from watercraft_msgs_py.spin_thread import start_spin_thread


def main(argv=None):
    parser = argparse.ArgumentParser(prog='python -m watercraft_control.tools.cmd_flood',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, default=5000.0, help='cmd_vel per second')
    parser.add_argument('--max-surge-speed', type=float, default=1.5,
                        help="thrust_node's max_surge_speed (m/s)")
    args, ros_args = parser.parse_known_args(argv)
    if not args.rate > 0:
        parser.error('--rate must be > 0')

    from geometry_msgs.msg import Twist
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float32MultiArray

    from watercraft_msgs_py import topics
    from watercraft_msgs_py.qos import COMMAND_QOS

    stopping = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stopping.set())
    signal.signal(signal.SIGTERM, lambda *_: stopping.set())
    rclpy.init(args=['cmd_flood'] + ros_args,
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('cmd_flood', namespace=topics.DEFAULT_NAMESPACE)
    publisher = node.create_publisher(Twist, topics.CMD_VEL, COMMAND_QOS)
    latest = {'port': None}

    def follow(msg):
        if len(msg.data) == 2:
            latest['port'] = float(msg.data[0])

    node.create_subscription(Float32MultiArray, topics.THRUST_DIFFERENTIAL, follow,
                             COMMAND_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start_spin_thread(executor, name='cmd_flood')
    sent = 0
    start = time.monotonic()
    msg = Twist()
    try:
        while not stopping.is_set():
            port = latest['port']
            if port is None:
                stopping.wait(0.01)
                start, sent = time.monotonic(), 0
                continue
            msg.linear.x = port * args.max_surge_speed
            publisher.publish(msg)
            sent += 1
            ahead = start + sent / args.rate - time.monotonic()
            if ahead > 0.001:
                time.sleep(ahead)
    finally:
        elapsed = max(1e-9, time.monotonic() - start)
        print(f'cmd_flood: {sent} cmd_vel in {elapsed:.1f} s = {sent / elapsed:.0f} Hz',
              flush=True)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
