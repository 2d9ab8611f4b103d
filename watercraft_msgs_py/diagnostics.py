"""Diagnostics helpers: every node reports its own health on /diagnostics.

``HealthReport`` is pure (no rclpy): a node fills it with a level, a message and key/values;
``to_diagnostic_array`` turns a list of reports into a diagnostic_msgs/DiagnosticArray.
"""

from dataclasses import dataclass
from dataclasses import field

OK = 0
WARN = 1
ERROR = 2
STALE = 3

LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


@dataclass
class HealthReport:
    """One component's health: ``name`` like ``'watercraft: heading_node'``."""

    name: str
    hardware_id: str = ''
    level: int = OK
    message: str = 'ok'
    values: dict = field(default_factory=dict)

    def escalate(self, level, message):
        """Raise the level to ``level`` (never lower it) and keep the worst message."""
        if level > self.level:
            self.level = level
            self.message = message
        elif level == self.level and level != OK and message not in self.message:
            self.message = f'{self.message}; {message}'


def report_input_health(report, errors, now_s, last_input_s, started_s, stale_after_s,
                        what):
    """The checks every stream-processing node makes: stale input, inputs skipped.

    Adds the error counts to ``report.values`` and escalates to WARN when no ``what`` (e.g.
    ``'camera frame'``) arrived for ``stale_after_s`` (counting from ``started_s`` before
    the first one) or when ``errors`` (an ErrorCounter) counted any bad input.
    """
    report.values.update(errors.as_values())
    last = last_input_s if last_input_s is not None else started_s
    if now_s - last > stale_after_s:
        report.escalate(WARN, f'no {what} for {now_s - last:.1f} s')
    if errors.total:
        report.escalate(WARN, f'{errors.total} bad frame(s) skipped')
    return report


def to_diagnostic_array(reports, stamp):
    """Build a DiagnosticArray from HealthReports, stamped with ``stamp`` (a Time msg)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from diagnostic_msgs.msg import DiagnosticStatus
    from diagnostic_msgs.msg import KeyValue

    array = DiagnosticArray()
    array.header.stamp = stamp
    for report in reports:
        status = DiagnosticStatus()
        status.level = bytes([int(report.level)])
        status.name = report.name
        status.message = report.message
        status.hardware_id = report.hardware_id
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in report.values.items()]
        array.status.append(status)
    return array


class ErrorCounter:
    """Counts errors by kind and says whether a kind is new (to log each kind once)."""

    def __init__(self):
        self.counts = {}

    def add(self, kind):
        """Count one error of ``kind``; return True the first time this kind is seen."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        return self.counts[kind] == 1

    @property
    def total(self):
        return sum(self.counts.values())

    def as_values(self, prefix='errors.'):
        return {prefix + kind: count for kind, count in sorted(self.counts.items())}
