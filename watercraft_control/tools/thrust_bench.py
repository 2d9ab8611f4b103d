"""Kill latency of thrust_node: from a kill to both switches commanded off on the wire.

``ThrustRig`` puts a ``ThrustNode`` on an rclpy executor against a ``StepperSimulator`` on a
pty (the simulator time-stamps every line it receives).  ``measure_kill_latency`` repeats:
re-arm, drive both switches ahead, kill, and measures the time until the simulator has
received ``AMOV`` to the off target on both axes (as on the wire, count offset included).
The kill benchmark across safety_node and thrust_node (``kill_bench``) passes its own
``trigger`` and ``rearm`` callables.

Run: ``python -m watercraft_control.tools.thrust_bench --trials 20``.
"""

import os
import statistics
import tempfile
import time

from watercraft_control.core.calibration import dump_calibration
from watercraft_control.core.switch_drive import DEFAULT_COUNT_OFFSET_STEPS
from watercraft_control.core.switch_drive import off_counts_on_wire
from watercraft_control.sim.stepper_sim import StepperSimulator


class ThrustRig:
    """A simulator, its calibration file and a ThrustNode on ``executor``.

    Parameters
    ----------
    context : rclpy.context.Context
    executor : rclpy executor on that context (the node is added to it)
    parameters : dict
        Extra thrust_node parameters (e.g. ``cmd_timeout_s``).
    """

    def __init__(self, context, executor, seed=0, **parameters):
        import rclpy
        from rclpy.parameter import Parameter
        from std_msgs.msg import Bool
        from std_msgs.msg import Float32MultiArray

        from watercraft_control.nodes.thrust_node import ThrustNode
        from watercraft_msgs_py import topics
        from watercraft_msgs_py.qos import COMMAND_QOS
        from watercraft_msgs_py.qos import LATCHED_QOS

        self.sim = StepperSimulator(seed=seed).start()
        self._tmp = tempfile.TemporaryDirectory(prefix='thrust_rig_')
        path = os.path.join(self._tmp.name, 'rotary_switches.yaml')
        with open(path, 'w') as handle:
            handle.write(dump_calibration(self.sim.truth, header='simulator truth'))
        params = {'port': self.sim.port, 'calibration_file': path, **parameters}
        self.node = ThrustNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.peer = rclpy.create_node('thrust_rig_peer', context=context)
        self.kill_pub = self.peer.create_publisher(Bool, topics.SAFETY_KILL, LATCHED_QOS)
        self.cmd_pub = self.peer.create_publisher(Float32MultiArray, topics.THRUST_DIFFERENTIAL,
                                                  COMMAND_QOS)
        self._bool = Bool
        self._float_array = Float32MultiArray
        self.executor = executor
        executor.add_node(self.node)
        executor.add_node(self.peer)
        # as on the wire: the drive's count offset added
        drive = self.node.drive
        offset = drive.count_offset_steps if drive is not None else DEFAULT_COUNT_OFFSET_STEPS
        self.off_targets = off_counts_on_wire(self.sim.truth, offset)

    def spin_until(self, predicate, timeout_s, description='condition'):
        from watercraft_msgs_py.testing import spin_until
        return spin_until(self.executor, predicate, timeout_s, description)

    def publish_kill(self, killed):
        self.kill_pub.publish(self._bool(data=bool(killed)))

    def publish_thrust(self, port, starboard):
        self.cmd_pub.publish(self._float_array(data=[float(port), float(starboard)]))

    def move_ahead(self, thrust=0.6, timeout_s=5.0):
        """Command ``thrust`` on both until both switches are commanded off-off no more."""
        def moving():
            # neutral first after the re-arm, as the node requires, then the command
            neutral = self.node.controller.needs_neutral
            self.publish_thrust(0.0 if neutral else thrust, 0.0 if neutral else thrust)
            return all(d > 0 for d in self.node.controller.detents)
        self.spin_until(moving, timeout_s, 'both switches commanded ahead')

    def off_on_wire_after(self, t0):
        """Monotonic time both off AMOVs reached the simulator after ``t0``, or None."""
        return self.sim.time_both_commanded(self.off_targets, t0)

    def close(self):
        for node in (self.node, self.peer):
            self.executor.remove_node(node)
            node.destroy_node()
        self.sim.stop()
        self._tmp.cleanup()


def measure_kill_latency(trials=10, trigger=None, rearm=None, context=None, timeout_s=5.0):
    """Time from a kill to both switches commanded off on the wire, over ``trials``.

    Parameters
    ----------
    trials : int
    trigger : callable, optional
        ``trigger(rig)`` causes the kill; default publishes ``safety/kill`` true.
    rearm : callable, optional
        ``rearm(rig)`` clears the kill; default publishes ``safety/kill`` false and waits
        until the node has heard it.
    context : rclpy Context, optional
        An initialised context; a private one is made (and shut down) when None.

    Returns
    -------
    dict
        ``latencies_ms`` (list), ``median_ms``, ``max_ms``, ``trials``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    own = context is None
    if own:
        context = Context()
        rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    rig = ThrustRig(context, executor, cmd_timeout_s=2.0, detent_interval_s=0.02)
    latencies = []
    try:
        rig.spin_until(lambda: rig.node.drive.ready, timeout_s, 'stepper controller ready')
        for _ in range(int(trials)):
            if rearm is None:
                rig.publish_kill(False)
                rig.spin_until(lambda: not rig.node.controller.killed, timeout_s, 're-arm')
            else:
                rearm(rig)
            rig.move_ahead(timeout_s=timeout_s)
            t0 = time.monotonic()
            if trigger is None:
                rig.publish_kill(True)
            else:
                trigger(rig)
            rig.spin_until(lambda: rig.off_on_wire_after(t0) is not None, timeout_s,
                           'both switches commanded off')
            latencies.append((rig.off_on_wire_after(t0) - t0) * 1000.0)
    finally:
        rig.close()
        executor.shutdown()
        if own:
            rclpy.try_shutdown(context=context)
    return {'trials': len(latencies), 'latencies_ms': latencies,
            'median_ms': statistics.median(latencies), 'max_ms': max(latencies)}


def main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--trials', type=int, default=10)
    args = parser.parse_args(argv)
    from watercraft_msgs_py.ros_env import apply_isolated_ros_env
    apply_isolated_ros_env()
    result = measure_kill_latency(args.trials)
    print(f'kill -> both switches commanded off on the wire: median {result["median_ms"]:.1f} '
          f'ms, max {result["max_ms"]:.1f} ms over {result["trials"]} trials')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
