"""safety_node: the latched kill state from the shore relay, the heartbeat and triggers.

Thin ROS glue around ``watercraft_control.core.safety.SafetyLatch`` (the logic) and
``watercraft_control.core.relay`` (the relay sense line).  Run: ``safety_node`` or
``watercraft run safety_node``.
"""

import threading

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Bool
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from watercraft_control.core.relay import check_pin
from watercraft_control.core.relay import open_relay_port
from watercraft_control.core.relay import RelayMonitor
from watercraft_control.core.relay import RelayTopicInput
from watercraft_control.core.safety import SafetyConfig
from watercraft_control.core.safety import SafetyLatch
from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ERROR
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import OK
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.diagnostics import WARN
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import heartbeat_qos
from watercraft_msgs_py.qos import LATCHED_QOS

# All read only: the latch, the subscriptions' QoS, the relay thread and the timers are
# built from them at start, and nothing on the network may loosen the kill switch.
PARAMETERS = NodeParameters('safety_node', (
    Param('heartbeat_timeout_s', 0.5, 'kill when no safety/heartbeat arrived for this long (s)',
          low=0.0, high=60.0, low_open=True, change=STARTUP),
    Param('heartbeat_qos_deadline', False, 'also request a DDS deadline of '
          'heartbeat_timeout_s on the heartbeat subscription (then the shore publisher must '
          'offer one no longer); false (default) accepts any reliable publisher: the '
          'steady-clock watchdog times the heartbeat either way', change=STARTUP),
    Param('relay_port', '', 'serial port whose modem-status pin senses the shore relay; '
          'empty = the relay state comes from safety/relay_input', change=STARTUP),
    Param('relay_pin', 'cts', 'modem-status pin of relay_port: cts, dsr or cd (asserted = '
          'relay closed)', check=check_pin, change=STARTUP),
    Param('relay_invert', False, 'true when the sense pin is asserted while the relay is open',
          change=STARTUP),
    Param('relay_poll_period_s', 0.01, 'polling period of the relay pin (s), in a thread of '
          'its own', low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('relay_reopen_period_s', 1.0, 'wait between attempts to reopen a lost relay port (s)',
          low=0.0, high=3600.0, low_open=True, change=STARTUP),
    Param('relay_input_timeout_s', 0.0, 'a safety/relay_input reading older than this counts '
          'as open (s); 0 = the last reading holds (latched topic)', low=0.0, high=3600.0,
          change=STARTUP),
    Param('relay_required', True, 'a re-arm needs the relay known closed; false for a boat '
          'without relay sensing (a reading that says open still kills)', change=STARTUP),
    Param('kill_on_thrust_failure', False, 'kill when the thrust node reports ERROR (or goes '
          'silent) on /diagnostics', change=STARTUP),
    Param('thrust_diagnostic_name', 'thrust_node', 'substring of the thrust node status name '
          'on /diagnostics', change=STARTUP),
    Param('thrust_diagnostic_timeout_s', 3.0, 'thrust diagnostics older than this count as a '
          'failure (s)', low=0.0, high=3600.0, low_open=True, change=STARTUP),
    Param('watchdog_period_s', 0.02, 'period of the heartbeat watchdog timer (s, steady clock)',
          low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('stall_kill_s', 0.5, 'kill when this node itself was stalled (its watchdog did not '
          'run) for longer than this (s): a hung and resumed safety node must not let the '
          'boat move again without a re-arm; keep it <= thrust_node kill_timeout_s',
          low=0.0, high=60.0, low_open=True, change=STARTUP),
    Param('rearm_holdoff_s', 0.3, 'a re-arm is refused until the kill is this old (s), so '
          'every node has heard the kill (republished) before it can be cleared',
          low=0.0, high=60.0, change=STARTUP),
    Param('kill_publish_period_s', 0.1, 'the kill state is republished this often (s) so the '
          'thrust node can tell a dead safety node (its kill_timeout_s)',
          low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('diagnostics_period_s', 1.0, 'period of the diagnostics on /diagnostics (s)',
          low=0.0, high=60.0, low_open=True, change=STARTUP),
))


class SafetyNode(Node):
    """The boat's kill switch: latched ``safety/kill`` from the relay, heartbeat and triggers.

    Subscribes
        ``safety/heartbeat`` (std_msgs/Header from the shore station; reliable, depth 1,
        timed by a steady-clock watchdog; with ``heartbeat_qos_deadline`` also a requested
        DDS deadline of ``heartbeat_timeout_s``);
        ``safety/relay_input`` (std_msgs/Bool, true = closed; LATCHED_QOS) when
        ``relay_port`` is empty; ``/diagnostics`` when ``kill_on_thrust_failure``.
    Senses
        the shore relay on ``relay_port``'s modem-status pin ``relay_pin`` (polled in a thread;
        a lost port reads as an open relay).
    Publishes
        ``safety/kill`` (std_msgs/Bool, true = killed; LATCHED_QOS: reliable, transient local)
        on every change at once and every ``kill_publish_period_s``;
        ``safety/relay`` (std_msgs/Bool, true = closed; LATCHED_QOS) on every change of the
        sensed relay (false -> true tells thrust_node the stepper controllers were
        power-cycled); ``/diagnostics`` at ~1 Hz (kill state, causes, last heartbeat, relay).
    Serves
        ``safety/trigger_kill`` (std_srvs/Trigger: kill now) and ``safety/rearm``
        (std_srvs/Trigger: clear the kill only when every source is clear; the refusal's
        message says why).  A re-arm never starts motion: the thrust node waits for a
        neutral command after it, then a new non-zero one.
    Parameters
        See ``PARAMETERS`` (all read-only): ``heartbeat_timeout_s`` (0.5),
        ``heartbeat_qos_deadline``, ``relay_port`` (''), ``relay_pin`` ('cts'),
        ``relay_invert``, ``relay_poll_period_s``, ``relay_reopen_period_s``,
        ``relay_input_timeout_s``, ``relay_required``, ``kill_on_thrust_failure``,
        ``thrust_diagnostic_name``, ``thrust_diagnostic_timeout_s``, ``watchdog_period_s``,
        ``stall_kill_s``, ``rearm_holdoff_s``, ``kill_publish_period_s``,
        ``diagnostics_period_s``.

    A stalled node (frozen process, starved CPU) that comes back after more than
    ``stall_kill_s`` latches a kill before it publishes anything: the thrust node stopped
    on its own meanwhile (kill_timeout_s) and must not restart without a re-arm.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self.errors = ErrorCounter()
        self._lock = threading.RLock()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.params = p = PARAMETERS.declare(self)

        self.latch = SafetyLatch(SafetyConfig(
            heartbeat_timeout_s=p['heartbeat_timeout_s'],
            relay_required=p['relay_required'],
            monitor_thrust=p['kill_on_thrust_failure'],
            rearm_holdoff_s=p['rearm_holdoff_s']))
        self.heartbeats = 0
        self.last_heartbeat_ros = None      # node-clock time of the last heartbeat (s)
        self.last_heartbeat_stamp = None    # its header stamp (s), as the shore sent it
        self.deadline_misses = 0
        self.relay_input_ignored = 0
        self.triggers = 0
        self.rearms_refused = 0
        self._published_kill = None
        self._published_relay = None
        self._thrust_seen_s = None
        self._alive_s = None                # last run of the watchdog (steady s)
        self.stalls = 0

        self.kill_pub = self.create_publisher(Bool, topics.SAFETY_KILL, LATCHED_QOS)
        self.relay_pub = self.create_publisher(Bool, topics.SAFETY_RELAY, LATCHED_QOS)
        from diagnostic_msgs.msg import DiagnosticArray
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)

        # Each input in a group of its own: under a multi-threaded executor a slow service
        # call cannot delay the relay or the watchdog (the latch is behind one lock).
        deadline = p['heartbeat_timeout_s'] if p['heartbeat_qos_deadline'] else None
        self.create_subscription(
            Header, topics.SAFETY_HEARTBEAT, self._heartbeat_callback, heartbeat_qos(deadline),
            callback_group=MutuallyExclusiveCallbackGroup(),
            event_callbacks=SubscriptionEventCallbacks(
                deadline=self._deadline_callback,
                incompatible_qos=self._incompatible_qos_callback))
        self.create_subscription(
            Bool, topics.SAFETY_RELAY_INPUT, self._relay_input_callback, LATCHED_QOS,
            callback_group=MutuallyExclusiveCallbackGroup(),
            event_callbacks=SubscriptionEventCallbacks(
                incompatible_qos=lambda info: self._incompatible_qos_callback(
                    info, topics.SAFETY_RELAY_INPUT)))
        if p['kill_on_thrust_failure']:
            self.create_subscription(
                DiagnosticArray, topics.DIAGNOSTICS, self._diagnostics_callback, 10,
                callback_group=MutuallyExclusiveCallbackGroup())
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, topics.SAFETY_TRIGGER_KILL, self._trigger_callback,
                            callback_group=services)
        self.create_service(Trigger, topics.SAFETY_REARM, self._rearm_callback,
                            callback_group=services)
        timers = MutuallyExclusiveCallbackGroup()
        self.create_timer(p['watchdog_period_s'], self._watchdog_callback,
                          callback_group=timers, clock=self._steady)
        self.create_timer(p['kill_publish_period_s'], self._republish_callback,
                          callback_group=timers, clock=self._steady)
        self.create_timer(p['diagnostics_period_s'], self._diagnostics_timer_callback,
                          callback_group=MutuallyExclusiveCallbackGroup(), clock=self._steady)

        self.relay_topic = RelayTopicInput(p['relay_input_timeout_s'])
        self.relay_monitor = None
        if p['relay_port']:
            port_name = p['relay_port']
            self.relay_monitor = RelayMonitor(
                lambda: open_relay_port(port_name), p['relay_pin'],
                on_change=self._relay_pin_changed, poll_period_s=p['relay_poll_period_s'],
                reopen_period_s=p['relay_reopen_period_s'], invert=p['relay_invert'])
            self.relay_monitor.start()
            source = f'{port_name} {p["relay_pin"]}'
        else:
            source = topics.SAFETY_RELAY_INPUT
        self.relay_source = source
        with self._lock:
            self._publish_kill(force=True)
        self.get_logger().info(
            f'killed at start-up; relay from {source}, heartbeat timeout '
            f'{p["heartbeat_timeout_s"]:.2f} s; call {topics.SAFETY_REARM} to arm')

    # -- time ----------------------------------------------------------------------------
    def _now(self):
        # The watchdog runs on the steady clock: a paused simulated clock must not stop it.
        return self._steady.now().nanoseconds * 1e-9

    # -- inputs --------------------------------------------------------------------------
    def _heartbeat_callback(self, msg):
        with self._lock:
            self.heartbeats += 1
            self.last_heartbeat_ros = self.get_clock().now().nanoseconds * 1e-9
            self.last_heartbeat_stamp = msg.stamp.sec + msg.stamp.nanosec * 1e-9
            self.latch.on_heartbeat(self._now())
            self._publish_kill()

    def _deadline_callback(self, info):
        with self._lock:
            self.deadline_misses += 1
            self.latch.update(self._now())
            self._publish_kill()

    def _incompatible_qos_callback(self, info, topic=topics.SAFETY_HEARTBEAT):
        if not self.errors.add('incompatible_qos'):
            return
        policy = getattr(info.last_policy_kind, 'name', info.last_policy_kind)
        if topic == topics.SAFETY_HEARTBEAT:
            fix = 'publish it reliable (e.g. --qos-reliability reliable)'
            if self.params['heartbeat_qos_deadline']:
                fix += (f' with an offered deadline of at most '
                        f'{self.params["heartbeat_timeout_s"]:.2f} s, or set '
                        'heartbeat_qos_deadline false on the boat')
        else:
            fix = 'publish it reliable and transient local (latched)'
        self.get_logger().error(
            f'a publisher of {topic} was not matched: incompatible QoS ({policy}); its '
            f'messages never arrive, so it can neither arm nor keep the boat armed. Fix: {fix}')

    def _relay_input_callback(self, msg):
        with self._lock:
            if self.relay_monitor is not None:
                self.relay_input_ignored += 1
                return
            now = self._now()
            self.relay_topic.on_message(now, msg.data)
            self._apply_relay(now, self.relay_topic.state(now))

    def _relay_pin_changed(self, closed, reason):
        # Called from the relay polling thread.
        with self._lock:
            if not closed:
                self.get_logger().warn(f'shore relay open ({reason})')
            self._apply_relay(self._now(), closed)

    def _apply_relay(self, now, closed):
        if closed is None:
            return
        self.latch.on_relay(now, closed)
        self._publish_kill()
        if closed != self._published_relay:
            self._published_relay = closed
            self.relay_pub.publish(Bool(data=bool(closed)))

    def _diagnostics_callback(self, msg):
        name = self.params['thrust_diagnostic_name']
        for status in msg.status:
            if name not in status.name:
                continue
            level = status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(
                status.level)
            with self._lock:
                self._thrust_seen_s = self._now()
                failed = level >= ERROR
                if failed and not self.latch.killed:
                    self.get_logger().error(f'thrust controller failed: {status.message}')
                self.latch.on_thrust_failed(self._thrust_seen_s, failed)
                self._publish_kill()

    # -- services ------------------------------------------------------------------------
    def _trigger_callback(self, request, response):
        with self._lock:
            self.triggers += 1
            was_killed = self.latch.killed
            self.latch.on_trigger(self._now(), f'{topics.SAFETY_TRIGGER_KILL} service')
            self._publish_kill()
        response.success = True
        response.message = 'killed' + (' (was already killed)' if was_killed else '')
        return response

    def _rearm_callback(self, request, response):
        with self._lock:
            self._check_stall(self._now())
            ok, reason = self.latch.rearm(self._now())
            self._publish_kill()
            if not ok:
                self.rearms_refused += 1
        if ok:
            self.get_logger().info(reason)
        else:
            self.get_logger().warn(reason)
        response.success = ok
        response.message = reason
        return response

    # -- timers --------------------------------------------------------------------------
    def _watchdog_callback(self):
        with self._lock:
            now = self._now()
            if self.relay_monitor is None and self.relay_topic.stale(now):
                self._apply_relay(now, False)
            if self.params['kill_on_thrust_failure'] and (
                    self._thrust_seen_s is not None
                    and now - self._thrust_seen_s > self.params['thrust_diagnostic_timeout_s']):
                self.latch.on_thrust_failed(now, True)
            self.latch.update(now)
            self._publish_kill()
            self._alive_s = now

    def _republish_callback(self):
        with self._lock:
            self._publish_kill(force=True)

    def _check_stall(self, now):
        # Every publication passes here: after a stall the first thing out is a kill.
        if self._alive_s is not None and now - self._alive_s > self.params['stall_kill_s']:
            gap = now - self._alive_s
            self._alive_s = now
            self.stalls += 1
            if self.errors.add('stalled') or not self.latch.killed:
                self.get_logger().error(f'safety_node was stalled for {gap:.2f} s: killed')
            self.latch.on_trigger(now, f'safety_node stalled for {gap:.2f} s')

    def _publish_kill(self, force=False):
        self._check_stall(self._now())
        killed = self.latch.killed
        if force or killed != self._published_kill:
            if killed and self._published_kill is False:
                # every path to a kill (watchdog, DDS deadline, relay, trigger) passes here
                self.get_logger().warn('killed: ' + '; '.join(self.latch.causes))
            self._published_kill = killed
            self.kill_pub.publish(Bool(data=killed))

    def health(self):
        """This node's HealthReport (kill state, causes, heartbeat, relay)."""
        with self._lock:
            now = self._now()
            age = self.latch.heartbeat_age(now)
            relay = self.latch.relay_closed
            report = HealthReport(name=f'watercraft: {self.get_name()}',
                                  hardware_id=self.relay_source)
            report.values = {
                'killed': self.latch.killed,
                'causes': '; '.join(self.latch.causes) or 'none',
                'rearm_blockers': '; '.join(self.latch.blockers(now).values()) or 'none',
                'last_heartbeat_time_s': ('never' if self.last_heartbeat_ros is None
                                          else f'{self.last_heartbeat_ros:.3f}'),
                'last_heartbeat_stamp_s': ('never' if self.last_heartbeat_stamp is None
                                           else f'{self.last_heartbeat_stamp:.3f}'),
                'heartbeat_age_s': 'never' if age is None else f'{age:.3f}',
                'heartbeat_timeout_s': self.params['heartbeat_timeout_s'],
                'heartbeats': self.heartbeats,
                'deadline_misses': self.deadline_misses,
                'relay': {True: 'closed', False: 'open', None: 'unknown'}[relay],
                'relay_source': self.relay_source,
                'kill_count': self.latch.kill_count,
                'triggers': self.triggers,
                'stalls': self.stalls,
                'rearms_refused': self.rearms_refused,
                'relay_input_ignored': self.relay_input_ignored,
            }
            if self.relay_monitor is not None:
                report.values['relay_port_open'] = self.relay_monitor.port_open
                report.values['relay_reason'] = self.relay_monitor.reason
                report.values['relay_port_errors'] = self.relay_monitor.errors
            report.values.update(self.errors.as_values())
            if self.latch.killed:
                report.escalate(WARN, 'killed: ' + ('; '.join(self.latch.causes) or '?'))
            else:
                report.escalate(OK, 'armed')
            if self.relay_monitor is not None and not self.relay_monitor.port_open:
                report.escalate(ERROR, f'relay sense port not open ({self.relay_monitor.reason})')
            if self.errors.counts.get('incompatible_qos'):
                report.escalate(ERROR, 'publisher with incompatible QoS')
            return report

    def _diagnostics_timer_callback(self):
        report = self.health()
        self.diag_pub.publish(to_diagnostic_array([report], self.get_clock().now().to_msg()))

    def on_shutdown(self):
        """Stop the relay thread; try to tell the graph the boat is killed.

        Best effort: under a signal, rclpy has usually shut the context down already, and
        then the thrust node stops on its own after its kill_timeout_s.
        """
        if self.relay_monitor is not None:
            self.relay_monitor.stop()
        with self._lock:
            self.latch.on_trigger(self._now(), 'safety_node shut down')
            try:
                self._publish_kill()
            except Exception:  # noqa: BLE001 - the context may already be shut down
                pass

    def destroy_node(self):
        if self.relay_monitor is not None:
            self.relay_monitor.stop()
        return super().destroy_node()


main = node_main_for(SafetyNode)
