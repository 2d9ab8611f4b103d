"""An executor spun on a background thread that ends quietly when it is shut down.

``executor.shutdown()`` can return (its timeout passed on a loaded machine) while the
thread is still inside ``spin``; the executor's guard conditions are then gone under it and
``spin`` raises (``AttributeError``, ``InvalidHandle``, ``ExternalShutdownException``).
That is the end of the spin, not an error; anything raised while the context is still up
is one, and is printed.
"""

import sys
import threading


def spin_quietly(executor, context=None, name='spin'):
    """``executor.spin()`` until it is shut down (see the module docstring)."""
    try:
        executor.spin()
    except KeyboardInterrupt:
        pass
    except Exception as exc:  # noqa: BLE001 - the shutdown race ends the spin
        if context is not None and context.ok() and not _is_shutdown(exc):
            print(f'{name}: executor stopped: {exc}', file=sys.stderr)


def _is_shutdown(exc):
    from rclpy.executors import ExternalShutdownException
    return isinstance(exc, ExternalShutdownException)


def start_spin_thread(executor, context=None, name='spin'):
    """A started daemon thread running :func:`spin_quietly` on ``executor``."""
    thread = threading.Thread(target=spin_quietly, args=(executor, context, name),
                              name=name, daemon=True)
    thread.start()
    return thread
