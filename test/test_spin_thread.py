"""The background spin: quiet at the shutdown race, loud on a real error."""

from watercraft_msgs_py.spin_thread import spin_quietly
from watercraft_msgs_py.spin_thread import start_spin_thread


class Context:
    def __init__(self, ok):
        self._ok = ok

    def ok(self):
        return self._ok


class Executor:
    def __init__(self, exc):
        self.exc = exc
        self.spun = False

    def spin(self):
        self.spun = True
        raise self.exc


def test_the_shutdown_race_ends_the_spin_quietly(capsys):
    # what rclpy raised in a spin thread once the executor's guard condition was gone
    executor = Executor(AttributeError("'NoneType' object has no attribute 'handle'"))
    thread = start_spin_thread(executor, Context(ok=False), 'probe')
    thread.join(2.0)
    assert executor.spun and not thread.is_alive()
    assert capsys.readouterr().err == ''


def test_an_error_while_the_context_is_up_is_printed(capsys):
    spin_quietly(Executor(ValueError('callback failed')), Context(ok=True), 'probe')
    assert 'probe: executor stopped: callback failed' in capsys.readouterr().err


def test_an_external_shutdown_is_quiet(capsys):
    from rclpy.executors import ExternalShutdownException
    spin_quietly(Executor(ExternalShutdownException()), Context(ok=True), 'probe')
    assert capsys.readouterr().err == ''
