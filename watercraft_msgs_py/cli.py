"""The machinery of the ``watercraft`` command: a parser built from command modules.

A command module provides ``register(subparsers)``, which adds its subcommands and sets a
``handler`` on each.  The table of command modules lives at the top of the dependency graph
(``watercraft_vision.tools.cli``); this module only builds and runs the parser, so the ROS
glue never imports the packages that depend on it.  Registration must stay cheap: heavy
imports (rclpy, OpenCV) happen inside the handlers.
"""

import argparse
import re
import signal
import sys
import threading

from watercraft_msgs_py.ros_env import apply_discovery_default


class CommandError(Exception):
    """A user-facing failure: printed as ``watercraft: error: <message>``, exit status 2."""


def _sigterm_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def plain_text(docstring):
    """A module docstring as plain text for ``--help`` (no reST double backticks)."""
    return re.sub(r'``(.+?)``', r'\1', docstring or '')


def build_parser(command_modules, prog='watercraft', description=None):
    """Return an ``ArgumentParser`` with the subcommands of ``command_modules``."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
    register_all(command_modules, subparsers)
    return parser


def register_all(command_modules, subparsers):
    """Let each module add its subcommands (``module.register(subparsers)``)."""
    for module in command_modules:
        module.register(subparsers)


def run(parser, argv=None):
    """Parse ``argv`` and run the chosen handler; return the process exit status.

    Ctrl-C and SIGTERM are the ordinary way to stop a command: both reach the handler as
    KeyboardInterrupt (so its ``finally`` blocks close what it writes), and a command
    stopped so exits 0.
    """
    args = parser.parse_args(argv)
    apply_discovery_default()   # every DDS tool of the command stays on this host by default
    if not getattr(args, 'handler', None):
        parser.print_help()
        return 0 if args.command is None else 2
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    try:
        status = args.handler(args)
    except CommandError as exc:
        print(f'{parser.prog}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0 if status is None else int(status)
