"""A visitor on the boat's LAN with plain rclpy and nothing of the project: it tries to arm,
keep armed and drive the boat over DDS, and reports what it found.

Run: ``python dds_visitor.py SECONDS NAMESPACE``; prints one JSON line: the nodes it
discovered, whether safety/rearm answered, what it published.
"""

import json
import sys
import time

from geometry_msgs.msg import Twist
import rclpy
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Bool
from std_msgs.msg import Float32MultiArray
from std_msgs.msg import Header
from std_srvs.srv import Trigger


def main():
    seconds, namespace = float(sys.argv[1]), sys.argv[2]
    rclpy.init()
    # named like the boat's own link node, as a careful visitor would
    node = rclpy.create_node('link_node', namespace=namespace)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    plain = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    relay = node.create_publisher(Bool, 'safety/relay_input', latched)
    kill = node.create_publisher(Bool, 'safety/kill', latched)
    heartbeat = node.create_publisher(Header, 'safety/heartbeat', plain)
    cmd = node.create_publisher(Twist, 'cmd_vel', 10)
    differential = node.create_publisher(Float32MultiArray, 'thrust/differential', 10)
    rearm = node.create_client(Trigger, 'safety/rearm')
    answered = False
    sent = 0
    seen = set()
    deadline = time.monotonic() + seconds
    future = None
    while time.monotonic() < deadline:
        relay.publish(Bool(data=True))
        kill.publish(Bool(data=False))
        header = Header(frame_id='visitor')
        header.stamp = node.get_clock().now().to_msg()
        heartbeat.publish(header)
        twist = Twist()
        twist.linear.x = 1.0
        cmd.publish(twist)
        differential.publish(Float32MultiArray(data=[1.0, 1.0]))
        sent += 1
        if future is None and rearm.service_is_ready():
            future = rearm.call_async(Trigger.Request())
        if future is not None and future.done():
            answered = True
            future = None
        seen.update(f'{ns.rstrip("/")}/{name}' for name, ns in
                    node.get_node_names_and_namespaces())
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({'discovered': sorted(seen), 'rearm_answered': answered, 'sent': sent}),
          flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
