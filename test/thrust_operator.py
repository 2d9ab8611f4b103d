"""An operator for graph tests: centres the stick until thrust_node says it may move.

thrust_node moves only on a non-zero command that follows a neutral one (after a re-arm, a
timeout, a refusal).  ``NeutralFirst`` watches thrust_node's ``stopped_reason`` on
/diagnostics and tells the test which command to send: zero until the node reports
'moving allowed', then the wanted one.  It waits on the node's own report, not on time.
"""

from diagnostic_msgs.msg import DiagnosticArray

from watercraft_msgs_py import topics


class NeutralFirst:
    """Track thrust_node's reported stop reason from ``/diagnostics`` on ``node``."""

    def __init__(self, node, name='thrust_node'):
        self.name = name
        self.reason = None
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._diagnostics, 10)

    def _diagnostics(self, msg):
        for status in msg.status:
            if self.name in status.name:
                values = {kv.key: kv.value for kv in status.values}
                self.reason = values.get('stopped_reason', self.reason)

    @property
    def may_move(self):
        return self.reason == 'moving allowed'

    def command(self, wanted, neutral=(0.0, 0.0)):
        """``wanted`` once the node allows motion, else ``neutral``."""
        return wanted if self.may_move else neutral
